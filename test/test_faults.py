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

"""Faults on a live node: silent inputs, bursts, a restarted simulator, a switch to sim time."""

import os

from diagnostic_msgs.msg import DiagnosticStatus
import pytest
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from conftest import ROOT
from dcmotor_observer.nodes.observer_node import ObserverNode
from dcmotor_observer.nodes.simulator_node import SimulatorNode
from ros_helpers import big_endian_joint_state, driver, NodeProcess, overrides, spin_for, \
    spin_until

pytestmark = pytest.mark.ros
NS = 1_000_000_000


def _js(k, position=0.0):
    m = JointState(name=['motor_joint'], position=[position])
    m.header.stamp.sec, m.header.stamp.nanosec = 50 + k // 1000, (k % 1000) * 1_000_000
    return m


def test_a_missing_input_topic_is_named_in_diagnostics(ros):
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    ros.add_node(obs)
    pubs = driver(ros, {'joint_states': JointState, 'armature_voltage': Float64})
    js, volt = pubs['joint_states'], pubs['armature_voltage']
    for k in range(50):  # positions and voltages, but the current never comes
        volt.publish(Float64(data=1.0))
        js.publish(_js(k))
        spin_for(ros, 0.002)
    st = obs.diagnostic_status()
    assert st.level == DiagnosticStatus.ERROR
    assert 'waiting_for:armature_current' in st.message
    assert 'silent inputs: armature_current' in st.message
    assert obs.published == 0
    obs.destroy_node()


def test_a_burst_of_samples_is_taken_whole(ros):
    """500 samples published at once, before the node runs: none may be lost."""
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    ros.add_node(obs)
    pubs = driver(ros, {'joint_states': JointState, 'armature_current': Float64,
                        'armature_voltage': Float64})
    js, cur, volt = pubs['joint_states'], pubs['armature_current'], pubs['armature_voltage']
    spin_for(ros, 0.5)
    for k in range(500):
        volt.publish(Float64(data=1.0))
        cur.publish(Float64(data=0.1))
        js.publish(_js(k, 0.001 * k))
    assert spin_until(ros, lambda: obs.published == 500, 20.0), dict(obs.stream.counts)
    obs.destroy_node()


def test_any_encoding_of_joint_states_is_estimated_and_garbage_is_counted(ros):
    """The node takes joint_states serialized: little-endian CDR by its own decoder,
    big-endian by rclpy's, every good sample estimated in order; bytes nobody can decode
    are skipped, counted, and the node goes on."""
    from rclpy.node import Node
    from dcmotor_observer.nodes.conversions import SENSOR_QOS
    obs = ObserverNode(parameter_overrides=overrides('small_servo.yaml',
                                                     io__current_source='effort'))
    ros.add_node(obs)
    got = []
    sink = Node('test_sink')
    ros.add_node(sink)
    sink.create_subscription(JointState, 'estimate',
                             lambda m: got.append(m.header.stamp.sec * NS +
                                                  m.header.stamp.nanosec), SENSOR_QOS)
    js = driver(ros, {'joint_states': JointState})['joint_states']
    sent = []
    for k in range(60):
        ns = 50 * NS + k * 1_000_000
        if k % 3 == 1:
            js.publish(big_endian_joint_state(ns, ['motor_joint'], [1e-3 * k], [0.5]))
        else:
            m = JointState(name=['motor_joint'], position=[1e-3 * k], effort=[0.5])
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, NS)
            js.publish(m)
        sent.append(ns)
        if k % 20 == 7:
            js.publish(b'\x00\x01\x00\x00\x01')  # cut short
        spin_for(ros, 0.002)
    assert spin_until(ros, lambda: len(got) == len(sent), 20.0), (len(got), obs.stream.counts)
    assert got == sent
    assert obs.stream.counts['undecodable_message'] == 3
    assert 'undecodable_message' in obs.diagnostic_status().message
    obs.destroy_node()
    sink.destroy_node()


def test_simulator_killed_and_restarted_the_observer_recovers(ros):
    cfg = os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml')
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml',
                                                     limits__max_gap=0.3))
    ros.add_node(obs)
    sim = NodeProcess('simulator_node', '--params-file', cfg)
    try:
        assert spin_until(ros, lambda: obs.published > 500, 30.0)
        sim.stop()  # killed (SIGINT) mid-run
        spin_for(ros, 1.0)
        assert obs.diagnostic_status().level == DiagnosticStatus.STALE
        before = obs.published
        sim = NodeProcess('simulator_node', '--params-file', cfg)
        assert spin_until(ros, lambda: obs.published > before + 500, 30.0)
    finally:
        sim.stop()
    # the restarted simulator's time began anew: a jump the observer re-initialised on
    ev = obs.estimator.events
    assert ev['gap_reinit'] + ev['time_jump_reset'] >= 1
    assert obs.diagnostic_status().level != DiagnosticStatus.ERROR
    obs.destroy_node()


def test_clock_switching_to_sim_time(ros):
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    wall = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    for n in (obs, wall):
        ros.add_node(n)
    assert spin_until(ros, lambda: obs.published > 300, 20.0)
    ros.remove_node(wall)
    wall.destroy_node()
    # now a simulator on sim time (/clock from 0) and the observer told to follow it
    obs.set_parameters([rclpy.parameter.Parameter('use_sim_time', value=True)])
    simt = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml',
                                                       simulator__publish_clock=True))
    ros.add_node(simt)
    # on a loaded machine the observer may still be working through the wall simulator's
    # queued samples (epoch stamps): wait until it takes the sim-time ones (~0 s)
    assert spin_until(ros, lambda: obs.stream.last_sample['stamp_ns'] < 10 ** 12, 30.0)
    assert obs.estimator.events['time_jump_reset'] >= 1  # stamps went from epoch to ~0
    before = obs.published
    assert spin_until(ros, lambda: obs.published > before + 300, 20.0)
    assert obs.estimator.events['time_jump_reset'] == 1  # once, at the switch
    assert obs.get_clock().now().nanoseconds < 100 * 10 ** 9  # the node clock is /clock
    for n in (obs, simt):
        n.destroy_node()
