# Copyright 2026 The dcmotor_observer authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""The configuration: schema as data, parameter files read as rcl reads them, building."""

import glob
import math
import os

from hypothesis import given, settings, strategies as st
import pytest

from conftest import CONFIG, config_path, ROOT
from dcmotor_observer.params import paramfile
from dcmotor_observer.params.config import build, load_config, load_joints, manual_gains_of
from dcmotor_observer.params.schema import ALIASES, markdown_table, NODES, PARAMETER_OF, SCHEMA


@pytest.mark.parametrize('path', sorted(glob.glob(os.path.join(CONFIG, '*.yaml'))))
def test_every_shipped_config_builds_contracts_and_has_no_warning(path):
    """Every joint of every file (a single-joint file is one joint)."""
    for cfg in load_joints(path).values():
        assert cfg.design.certificate().contracting
        assert cfg.motor.kind in ('armature', 'series', 'field')
        assert cfg.warnings == ()
        assert cfg.prediction.finite


def test_node_section_overrides_everyone_section(tmp_path):
    p = tmp_path / 'c.yaml'
    p.write_text('/**:\n  ros__parameters:\n    motor:\n      inertia: 0.02\n'
                 'observer:\n  ros__parameters:\n    motor:\n      inertia: 0.03\n'
                 '/**/simulator:\n  ros__parameters:\n    motor:\n      inertia: 0.04\n')
    assert paramfile.load(str(p))['motor.inertia'] == 0.02
    assert paramfile.load(str(p), 'observer')['motor.inertia'] == 0.03
    assert paramfile.load(str(p), 'simulator')['motor.inertia'] == 0.04


@pytest.mark.parametrize('text,value', [
    ('1e-3', 1e-3), ('1.0e300', 1e300), ('1.5', 1.5), ('.5', 0.5), ('2.', 2.0),
    ('10', 10), ('0x1f', 31), ('010', 8), ('-7', -7), ('true', True), ('Off', False),
    ('yes', True), ('abc', 'abc'), ("'1e-3'", '1e-3'), ('"10"', '10'), ('1e', '1e')])
def test_scalars_are_typed_as_rcl_types_them(tmp_path, text, value):
    """One file means the same to the CLI and to a node: rcl's strtol/strtod rules."""
    got = paramfile.load_text(f'/**:\n  ros__parameters:\n    x: {text}\n')['x']
    assert got == value and type(got) is type(value)


def test_yaml_floats_such_as_1e_3_load_as_doubles_in_the_cli(tmp_path):
    p = tmp_path / 'f.yaml'
    p.write_text('/**:\n  ros__parameters:\n    motor:\n      viscous_friction: 1e-3\n'
                 '      inertia: 2.5e2\n')
    cfg = load_config(str(p), observer=False)
    assert cfg.motor.Bv == 1e-3 and cfg.motor.J == 250.0


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_property_dumped_floats_read_back_the_same_here_and_in_pyyaml(x):
    import sys
    import yaml
    if x and abs(x) < sys.float_info.min:  # a subnormal: rcl reads no spelling of it
        with pytest.raises(ValueError, match='below the smallest normal double'):
            paramfile.ros_float(x)
        assert paramfile.rcl_scalar(repr(x), False) == repr(x)  # a string, as in rcl
        return
    text = paramfile.ros_float(x)
    assert paramfile.rcl_scalar(text, False) == x
    assert yaml.safe_load(f'a: {text}')['a'] == x


def test_dump_values_round_trips(tmp_path):
    cfg = load_config(config_path('small_servo.yaml'))
    values = {k: v for k, v in cfg.values.items() if not SCHEMA[k].alias_of}
    text = paramfile.dump_values(values)
    again = paramfile.load_text(text)
    assert again == values


@pytest.mark.parametrize('params,message', [
    ({'motor.inertia': 1}, 'motor.inertia: 1 is an integer; ROS 2 declares motor.inertia as '
                           'a double: write 1.0'),
    ({'observer.sample_period': 1e300}, 'observer.sample_period: 1e+300 must be below '
                                        'limits.max_gap = 0.5 s'),
    ({'motor.inertia': True}, 'motor.inertia: True is a boolean (YAML reads true, yes, on as '
                              'one); ROS 2 declares motor.inertia as a double'),
    ({'observer.gains': [1000, 0.0]}, 'has an integer 1000'),
    ({'motor.armature_resistance': -1.0}, 'motor.armature_resistance: -1.0 must be >= 0'),
    ({'motor.inertia': 0.0}, 'motor.inertia: 0.0 must be > 0'),
    ({'observer.tuning': 'magic'}, "observer.tuning: 'magic' must be one of paper, manual"),
    ({'motor.inertai': 1.0}, 'motor.inertai: unknown parameter; did you mean motor.inertia?'),
    ({'motor.viscous_fricton': 1.0},
     'motor.viscous_fricton: unknown parameter; did you mean motor.viscous_friction?'),
    ({'observer.tuning': 'manual', 'observer.gains': [1.0]},
     r'observer.gains: [1.0] has 1 values; the armature structure eq. (26) takes 2'),
    ({'observer.tuning': 'manual', 'observer.gain_matrix': [1.0, 2.0]},
     'observer.gain_matrix: [1.0, 2.0] has 2 values; 3 x 2 = 6 needed'),
    ({'observer.certificate_norm': 'weighted', 'observer.norm_weights': [1.0]},
     'observer.norm_weights: [1.0] must be 3 numbers > 0'),
    ({'limits.max_gap': -1.0}, 'limits.max_gap: -1.0 must be > 0'),
    ({'observer.estimate_load': 'yes'}, "observer.estimate_load: 'yes' must be true or false"),
    ({'motor.viscous_friction': float('inf')}, 'motor.viscous_friction: inf must be finite'),
    ({'motor.armature_resistance': 1e300}, 'motor.armature_resistance: 1e+300 is outside'),
    ({'motor.inertia': 1e-300}, 'motor.inertia: 1e-300 is outside'),
    ({'observer.tuning': 'manual', 'observer.gains': [1e154, 0.0]},
     'observer.gain_matrix'),
    ({'observer.tuning': 'manual'}, 'observer.gains: [] is empty; tuning manual needs'),
    ({'simulator.drive': 'velocity', 'motor.type': 'series', 'motor.mutual_inductance': 0.1},
     None),
])
def test_bad_values_name_field_value_and_rule(params, message):
    if message is None:  # accepted by build: the drive is checked when a plant is made
        build(params)
        return
    with pytest.raises(ValueError) as e:
        build(params)
    assert message in str(e.value)


def test_a_tuning_other_than_manual_ignores_stale_gains_with_a_warning():
    cfg = build({'observer.gains': [1.0, 2.0]})
    assert cfg.design.gains == (1000.0, 0.0)
    assert any('observer.gains is ignored' in w for w in cfg.warnings)


def test_manual_gains_of_a_design_rebuild_the_same_gain_matrix():
    for name in ('ctms_pm_motor.yaml', 'small_servo.yaml'):
        cfg = load_config(config_path(name))
        values = dict(cfg.values, **manual_gains_of(cfg.design))
        values['observer.tuning'] = 'manual'
        again = build(values)
        assert (again.design.G == cfg.design.G).all()


def test_old_parameter_names_still_load_with_a_warning(tmp_path):
    """Files written before the sensors section (simulator.encoder_counts_per_rev)."""
    p = tmp_path / 'old.yaml'
    p.write_text('/**:\n  ros__parameters:\n    simulator:\n      encoder_counts_per_rev: 1000\n'
                 '      current_noise_std: 0.002\n')
    cfg = load_config(str(p))
    assert cfg.sensors.encoder_counts_per_rev == 1000
    assert cfg.sensors.current_noise_std == 0.002
    assert any('old name' in w for w in cfg.warnings)
    assert set(ALIASES) == {'simulator.encoder_counts_per_rev', 'simulator.current_noise_std'}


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
    p.write_text('/**:\n  ros__parameters:\n    - a\n    - b\n')
    with pytest.raises(ValueError, match='ros__parameters must map names to values, not list'):
        load_config(str(p))
    p.write_text('/**:\n  ros__parameters:\n    motor:\n      inertia:\n')
    with pytest.raises(ValueError, match='motor.inertia: has no value'):
        load_config(str(p))


def test_every_parameter_has_a_unit_or_is_unitless_by_kind_and_a_description():
    unitless = ('max_peak', 'speed', 'player.rate', 'residual_ratio', 'outlier_threshold',
                'outlier_probability', 'correlation', 'consistency_ratio')
    for spec in SCHEMA.values():
        assert spec.description
        if spec.type is float and not spec.name.endswith(unitless):
            assert spec.unit, spec.name


def test_every_core_field_maps_to_a_parameter_of_the_schema():
    for field, name in PARAMETER_OF.items():
        assert name in SCHEMA, (field, name)


def test_every_node_takes_at_runtime_only_what_it_declares():
    for node in NODES.values():
        for name in SCHEMA:
            if node.takes_at_runtime(name):
                assert node.declares(name)
    assert not NODES['simulator'].takes_at_runtime('simulator.rate')
    assert NODES['simulator'].takes_at_runtime('motor.inertia')
    assert not NODES['observer'].takes_at_runtime('motor.type')


def test_the_same_file_means_the_same_for_simulator_and_observer():
    a = load_config(config_path('field_modelica.yaml'), 'observer')
    b = load_config(config_path('field_modelica.yaml'), 'simulator')
    assert a.values == b.values


def test_readme_parameter_table_is_the_schema():
    readme = open(os.path.join(ROOT, 'README.md'), encoding='utf-8').read()
    begin, end = '<!-- parameter table: begin -->\n', '<!-- parameter table: end -->'
    table = readme[readme.index(begin) + len(begin):readme.index(end)]
    assert table == markdown_table()


def test_the_prediction_is_finite_and_positive_for_noisy_configs():
    cfg = load_config(config_path('small_servo.yaml'))
    assert 0 < cfg.prediction.velocity_std < 1.0
    assert all(math.isfinite(x) and x > 0 for x in cfg.prediction.residual_std)
