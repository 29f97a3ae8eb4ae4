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

"""Many joints in one parameter file: per-joint sections over shared values (no ROS)."""

import glob
import os

import pytest

from conftest import ROOT
from dcmotor_observer.params import paramfile
from dcmotor_observer.params.config import build_joints, load_config, load_joints
from dcmotor_observer.params.joints import check_joint_names, joint_values

TWO = '''
/**:
  ros__parameters:
    io:
      joint_names: [left_wheel, right_wheel]
      current_source: effort
    motor:
      inertia: 1.0e-4
      torque_constant: 0.039
      viscous_friction: 6.0e-5
    right_wheel:
      motor:
        inertia: 1.1e-4
      observer:
        tuning: manual
        gains: [500.0, 0.0]
'''


def _write(tmp_path, text, name='p.yaml'):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def test_each_joint_is_the_shared_values_with_its_own_section_over_them(tmp_path):
    configs = load_joints(_write(tmp_path, TWO))
    assert list(configs) == ['left_wheel', 'right_wheel']
    left, right = configs['left_wheel'], configs['right_wheel']
    assert left.motor.J == 1.0e-4 and right.motor.J == 1.1e-4
    assert left['observer.tuning'] == 'paper' and right['observer.tuning'] == 'manual'
    assert right.design.gains == (500.0, 0.0)
    for j, cfg in configs.items():  # each is an ordinary single-joint configuration
        assert cfg['io.joint_name'] == j and cfg['io.joint_names'] == []
        assert cfg['io.current_source'] == 'effort' and cfg.motor.K == 0.039
    assert load_config(_write(tmp_path, TWO), joint='right_wheel').motor.J == 1.1e-4


def test_a_single_joint_file_is_one_joint():
    configs = load_joints(os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'))
    assert list(configs) == ['motor_joint']


@pytest.mark.parametrize('path', sorted(glob.glob(os.path.join(ROOT, 'config', '*.yaml'))))
def test_every_shipped_file_loads_for_each_of_its_joints(path):
    configs = load_joints(path)
    assert configs
    for joint, cfg in configs.items():
        assert cfg['io.joint_name'] == joint
        assert cfg.design.certificate().contracting, (path, joint)
        assert cfg.warnings == () or all('unknown' not in w for w in cfg.warnings)


@pytest.mark.parametrize('names, message', [
    (['a', 'a'], "'a' is listed twice"),
    (['a', 'left-wheel'], "'left-wheel' is not a valid joint name"),
    (['motor'], "'motor' cannot be a joint name"),
    (['3rd'], "'3rd' is not a valid joint name"),
])
def test_bad_joint_names_are_refused_with_the_rule(names, message):
    with pytest.raises(ValueError, match=message):
        check_joint_names(names)
    with pytest.raises(ValueError, match='io.joint_names: ' + message):
        paramfile.validate({'io.joint_names': names})


@pytest.mark.parametrize('params, message', [
    ({'a.simulator.rate': 10.0}, 'a.simulator.rate: simulator.rate cannot differ between'),
    ({'a.motor.inertia': -1.0}, r'a.motor.inertia: -1.0 must be > 0'),
    ({'a.motor.inertia': 1}, 'a.motor.inertia: 1 is an integer'),
    ({'a.motor.inertai': 1.0}, 'a.motor.inertai: unknown parameter of joint a'),
])
def test_a_bad_joint_setting_names_the_joint_the_field_and_the_rule(params, message):
    with pytest.raises(ValueError, match=message):
        paramfile.validate({'io.joint_names': ['a', 'b'], **params})


def test_a_setting_of_an_unlisted_joint_says_to_list_it():
    with pytest.raises(ValueError, match='a setting of joint c.*io.joint_names'):
        paramfile.validate({'io.joint_names': ['a'], 'c.motor.inertia': 1.0})
    _, warnings = paramfile.validate({'c.motor.inertia': 1.0}, strict=False)
    assert 'list it in io.joint_names' in warnings[0]


def test_a_physics_error_of_one_joint_names_the_joint():
    with pytest.raises(ValueError, match=r'joint b: motor.mutual_inductance: 0.0 must be > 0 '
                                         r'\(series motor\)'):
        build_joints({'io.joint_names': ['a', 'b'], 'b.motor.type': 'series'})


def test_a_many_joint_file_needs_a_joint_to_give_one_config(tmp_path):
    with pytest.raises(ValueError, match='choose one'):
        load_config(_write(tmp_path, TWO))
    with pytest.raises(ValueError, match="'wheel' is not a joint of this file"):
        load_config(_write(tmp_path, TWO), joint='wheel')


def test_the_dump_of_a_many_joint_file_reads_back_the_same():
    values, _ = paramfile.validate(paramfile.load_text(TWO))
    text = paramfile.dump_values({k: v for k, v in values.items()
                                  if k.startswith(('io.', 'motor.', 'right_wheel.'))})
    again, _ = paramfile.validate(paramfile.load_text(text))
    for j in ('left_wheel', 'right_wheel'):
        assert joint_values(again, j) == joint_values(values, j)
