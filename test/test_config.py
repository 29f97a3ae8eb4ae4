"""The one config schema: every shipped file builds; bad values are named with their rule."""

import glob
import os

import pytest

from conftest import CONFIG, config_path
from dcmotor_observer.config import build, load_config, load_params_file, SCHEMA


@pytest.mark.parametrize('path', sorted(glob.glob(os.path.join(CONFIG, '*.yaml'))))
def test_every_shipped_config_builds_and_contracts(path):
    cfg = load_config(path)
    assert cfg.design.certificate().contracting
    assert cfg.motor.kind in ('armature', 'series', 'field')


def test_node_section_overrides_everyone_section(tmp_path):
    p = tmp_path / 'c.yaml'
    p.write_text('/**:\n  ros__parameters:\n    motor:\n      inertia: 0.02\n'
                 'observer:\n  ros__parameters:\n    motor:\n      inertia: 0.03\n')
    assert load_params_file(str(p))['motor.inertia'] == 0.02
    assert load_params_file(str(p), 'observer')['motor.inertia'] == 0.03


@pytest.mark.parametrize('params,message', [
    ({'motor.inertia': 1}, 'motor.inertia: 1 is an integer; ROS 2 declares motor.inertia as '
                           'a double: write 1.0'),
    ({'observer.gains': [1000, 0.0]}, 'has an integer 1000'),
    ({'motor.armature_resistance': -1.0}, 'motor.armature_resistance: -1.0 must be >= 0'),
    ({'motor.inertia': 0.0}, 'motor.inertia: 0.0 must be > 0'),
    ({'observer.tuning': 'magic'}, "observer.tuning: 'magic' must be one of paper, manual"),
    ({'motor.inertai': 1.0}, 'motor.inertai: unknown parameter'),
    ({'observer.tuning': 'manual', 'observer.gains': [1.0]},
     r'observer.gains: [1.0] has 1 values; the armature structure eq. (26) takes 2'),
    ({'observer.gains': [1.0, 2.0]}, "observer.tuning is 'paper'"),
    ({'observer.tuning': 'manual', 'observer.gain_matrix': [1.0, 2.0]},
     'observer.gain_matrix: [1.0, 2.0] has 2 values; 3 x 2 = 6 needed'),
    ({'observer.certificate_norm': 'weighted', 'observer.norm_weights': [1.0]},
     'observer.norm_weights: [1.0] must be 3 numbers > 0'),
    ({'limits.max_gap': -1.0}, 'limits.max_gap: -1.0 must be > 0'),
    ({'observer.estimate_load': 'yes'}, "observer.estimate_load: 'yes' must be true or false"),
    ({'motor.viscous_friction': float('inf')}, 'motor.viscous_friction: inf must be finite'),
])
def test_bad_values_name_field_value_and_rule(params, message):
    with pytest.raises(ValueError) as e:
        build(params)
    assert message in str(e.value)


def test_file_errors_name_the_file(tmp_path):
    p = tmp_path / 'bad.yaml'
    p.write_text('/**:\n  ros__parameters:\n    motor:\n      inertia: 1\n')
    with pytest.raises(ValueError, match='bad.yaml: motor.inertia: 1 is an integer'):
        load_config(str(p))
    with pytest.raises(ValueError, match='cannot read'):
        load_config(str(tmp_path / 'missing.yaml'))
    p.write_text('just text')
    with pytest.raises(ValueError, match='must map node names'):
        load_config(str(p))


def test_every_parameter_has_a_unit_or_is_unitless_by_kind_and_a_description():
    for spec in SCHEMA.values():
        assert spec.description
        if spec.type is float and not spec.name.endswith(('max_peak', 'speed', 'player.rate')):
            assert spec.unit, spec.name


def test_the_same_file_means_the_same_for_simulator_and_observer():
    a = load_config(config_path('field_modelica.yaml'), 'observer')
    b = load_config(config_path('field_modelica.yaml'), 'simulator')
    assert a.values == b.values


def test_readme_parameter_table_is_the_schema():
    from dcmotor_observer.config import markdown_table
    readme = open(os.path.join(os.path.dirname(CONFIG), 'README.md'), encoding='utf-8').read()
    begin, end = '<!-- parameter table: begin -->\n', '<!-- parameter table: end -->'
    table = readme[readme.index(begin) + len(begin):readme.index(end)]
    assert table == markdown_table()
