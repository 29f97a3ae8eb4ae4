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

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from conftest import CONFIG
from dcmotor_observer.paths import config_file
from dcmotor_observer.sim.profiles import Profile

NS = 1_000_000_000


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


_NAME = st.text(st.characters(min_codepoint=1, max_codepoint=0x2FFF), max_size=9)


@settings(max_examples=150, deadline=None)
@given(names=st.lists(_NAME, max_size=3), frame=_NAME, data=st.data(),
       stamp=st.integers(-2 ** 31 * NS, 2 ** 31 * NS - 1))
def test_single_joint_states_read_and_write_as_rclpy_serializes(names, frame, data, stamp):
    """The live node's CDR codec: rclpy's bytes in (garbage padding and all), rclpy's out."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from dcmotor_observer.io.cdr import JointStateReader, JointStateWriter
    n = len(names)
    arrays = [data.draw(st.sampled_from([[], st.lists(st.floats(), min_size=n, max_size=n)]))
              for _ in range(3)]
    arrays = [a if isinstance(a, list) else data.draw(a) for a in arrays]
    m = JointState(name=names, position=arrays[0], velocity=arrays[1], effort=arrays[2])
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, NS)
    reader = JointStateReader()
    for _ in range(2):  # learning the layout, then reusing it
        got = reader.read(serialize_message(m))
        assert got is not None
        ns, got_names, *got_arrays = got
        assert ns == stamp and list(got_names) == names
        for a, b in zip(got_arrays, arrays):
            assert np.array_equal(a, b, equal_nan=True) and len(a) == len(b)
    out = JointStateWriter(names, *map(len, arrays), frame_id=frame).write(stamp, *arrays)
    back = deserialize_message(out, JointState)
    assert list(back.name) == names and back.header.frame_id == frame
    assert back.header.stamp.sec * NS + back.header.stamp.nanosec == stamp
    for a, b in zip((back.position, back.velocity, back.effort), arrays):
        assert np.array_equal(a, b, equal_nan=True) and len(a) == len(b)


def test_the_reader_relearns_another_layout_and_declines_big_endian():
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    from dcmotor_observer.io.cdr import float64_message, float64_value, JointStateReader
    from ros_helpers import big_endian_joint_state
    reader = JointStateReader()
    a = JointState(name=['a'], position=[1.0])
    b = JointState(name=['b', 'c'], position=[2.0, 3.0], effort=[4.0, 5.0])
    assert reader.read(serialize_message(a))[1:3] == (('a',), (1.0,))
    assert reader.read(serialize_message(b))[1:] == (('b', 'c'), (2.0, 3.0), (), (4.0, 5.0))
    assert reader.read(serialize_message(a))[1] == ('a',)
    big = big_endian_joint_state(7_000_000_123, ['a'], [1.5], [-2.0])
    assert reader.read(big) is None  # CDR_BE: left to rclpy's deserializer (the node does)
    m = deserialize_message(big, JointState)
    assert (m.header.stamp.sec, m.header.stamp.nanosec) == (7, 123)
    assert list(m.name) == ['a'] and list(m.position) == [1.5] and list(m.effort) == [-2.0]
    assert float64_value(b'\x00\x00\x00\x00' + bytes(8)) is None
    assert float64_value(serialize_message(Float64(data=-2.5))) == -2.5
    assert deserialize_message(float64_message(0.25), Float64).data == 0.25


def test_diagnostic_values_are_strings_with_six_digits():
    from dcmotor_observer.nodes.conversions import certificate_values, kv
    assert kv('a', 1.0 / 3).value == '0.333333' and kv('b', math.inf).value == 'inf'
    from dcmotor_observer.params.config import load_config
    keys = {v.key for v in certificate_values(
        load_config(os.path.join(CONFIG, 'ctms_pm_motor.yaml')).design.certificate())}
    assert {'certificate.contracting', 'certificate.rate [1/s]',
            'certificate.eigenvalues [1/s]', 'certificate.reason'} <= keys


def test_descriptors_carry_the_rule_the_unit_and_whether_runtime():
    from rcl_interfaces.msg import ParameterType
    from dcmotor_observer.nodes.params import descriptor
    from dcmotor_observer.params.schema import SCHEMA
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
    from dcmotor_observer.params.schema import NODES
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
