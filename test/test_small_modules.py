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

"""Unit tests of the small modules: profiles, paths, ROS conversions and parameters."""

import math
import os

import numpy as np
import pytest

from conftest import CONFIG
from dcmotor_observer.paths import config_file
from dcmotor_observer.profiles import Profile


@pytest.mark.parametrize('kind,t,value', [
    ('constant', [0.0, 5.0], [2.0, 2.0]),
    ('step', [0.99, 1.0, 3.0], [2.0, 5.0, 5.0]),
    ('square', [0.5, 1.0, 1.24, 1.26, 1.6], [2.0, 5.0, 5.0, -1.0, 5.0]),
    ('sine', [1.0, 1.125], [2.0, 5.0]),
    ('smooth_square', [1.0, 1.125], [2.0, 5.0])])
def test_profiles_are_offset_plus_amplitude_times_their_shape(kind, t, value):
    p = Profile(kind, offset=2.0, amplitude=3.0, frequency=2.0, step_time=1.0)
    assert np.allclose(p(np.array(t)), value, atol=1e-12)


def test_profile_breakpoints_are_its_jumps():
    assert Profile('step', 0, 1, 1, 2.5).breakpoints(0, 10) == [2.5]
    sq = Profile('square', 0, 1, 1.0, 0.0).breakpoints(0.1, 2.1)
    assert sq == pytest.approx([0.5, 1.0, 1.5, 2.0])
    assert Profile('constant', 1.0).breakpoints(0, 10) == []


def test_profile_errors_name_the_field():
    with pytest.raises(ValueError, match="'zigzag' is not one of"):
        Profile('zigzag')
    with pytest.raises(ValueError, match='must be > 0 for a sine'):
        Profile('sine', frequency=0.0)
    with pytest.raises(ValueError, match='must be a finite number'):
        Profile('step', offset=math.nan)


def test_config_file_finds_shipped_names_and_keeps_real_paths(tmp_path):
    assert config_file('small_servo') == os.path.join(CONFIG, 'small_servo.yaml') or \
        os.path.samefile(config_file('small_servo'), os.path.join(CONFIG, 'small_servo.yaml'))
    own = tmp_path / 'mine.yaml'
    own.write_text('x')
    assert config_file(str(own)) == str(own)
    with pytest.raises(ValueError, match="'nope' is neither a file nor one of the shipped"):
        config_file('nope')


def test_stamps_round_trip_through_builtin_time():
    from dcmotor_observer.nodes.conversions import stamp_ns, to_stamp
    for ns in (0, 1, 999_999_999, 1_700_000_000_123_456_789):
        assert stamp_ns(to_stamp(ns)) == ns


def test_the_estimate_message_carries_what_the_model_estimates():
    from dcmotor_observer.nodes.conversions import estimate_joint_state
    m = estimate_joint_state(1_500_000_000, 'j', {'velocity': 2.0, 'position': 1.0,
                                                  'load_torque': 0.5})
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (1, 500_000_000)
    assert list(m.position) == [1.0] and list(m.velocity) == [2.0]
    assert list(m.effort) == [0.5] and list(m.name) == ['j']
    m = estimate_joint_state(5, 'j', {'velocity': 2.0})
    assert list(m.position) == [] and list(m.effort) == []


def test_diagnostic_values_are_strings_with_six_digits():
    from dcmotor_observer.nodes.conversions import certificate_values, kv
    assert kv('a', 1.0 / 3).value == '0.333333' and kv('b', math.inf).value == 'inf'
    from dcmotor_observer.config import load_config
    keys = {v.key for v in certificate_values(
        load_config(os.path.join(CONFIG, 'ctms_pm_motor.yaml')).design.certificate())}
    assert {'certificate.contracting', 'certificate.rate [1/s]',
            'certificate.eigenvalues [1/s]', 'certificate.reason'} <= keys


def test_descriptors_carry_the_rule_the_unit_and_whether_runtime():
    from rcl_interfaces.msg import ParameterType
    from dcmotor_observer.nodes.params import descriptor
    from dcmotor_observer.schema import SCHEMA
    d = descriptor(SCHEMA['motor.inertia'], runtime=True)
    assert d.type == ParameterType.PARAMETER_DOUBLE and '[kg*m^2]' in d.description
    assert 'must be > 0' in d.additional_constraints and not d.read_only
    assert d.floating_point_range[0].from_value == 0.0
    d = descriptor(SCHEMA['motor.type'], runtime=False)
    assert d.read_only and 'read-only after start' in d.additional_constraints
    assert descriptor(SCHEMA['observer.gains'], True).dynamic_typing


@pytest.mark.ros
def test_a_node_reads_its_parameters_and_names_unknown_ones(ros):
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from dcmotor_observer.nodes import params
    from dcmotor_observer.schema import NODES
    node = Node('pnode', parameter_overrides=[
        Parameter('motor.inertia', value=0.5), Parameter('motor.inerta', value=1.0),
        Parameter('simulator.encoder_counts_per_rev', value=1000),
        Parameter('simulator.rate', value=200.0)])
    cfg = params.load(node, NODES['observer'])
    assert cfg.motor.J == 0.5 and cfg.sensors.encoder_counts_per_rev == 1000
    assert params.unknown_names(node, NODES['observer']) == [
        'motor.inerta: unknown parameter, ignored; did you mean motor.inertia?']
    assert node.get_parameter('observer.gains').value == []
    node.destroy_node()
