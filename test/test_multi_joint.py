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

"""Many joints in one node: one JointState in, one out, each joint on its own (real ROS)."""

import math
import os

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dcmotor_observer.nodes.conversions import SENSOR_QOS, stamp_ns
from dcmotor_observer.nodes.observer_node import ObserverNode, StartupError
from ros_helpers import call, driver, NodeProcess, spin_for, spin_until, wait_for_service

pytestmark = pytest.mark.ros

JOINTS = ('j1', 'j2', 'j3')
# three CTMS motors on current drives, the current as the JointState's effort; j2 and j3
# differ in inertia (and j3 in its gain, j2 in its voltage)
THREE = '''
/**:
  ros__parameters:
    io:
      joint_names: [j1, j2, j3]
      current_source: effort
    motor:
      type: armature
      armature_resistance: 1.0
      armature_inductance: 0.5
      torque_constant: 0.01
      inertia: 0.01
      viscous_friction: 0.1
    observer:
      model: current_fed
      tuning: manual
      gains: [1000.0]
      sample_period: 0.004
    sensors:
      typical_current: 6.0
      encoder_counts_per_rev: 4096
      current_noise_std: 0.001
    simulator:
      rate: 250.0
      initial_velocity: 1.0
      voltage:
        profile: square
        amplitude: 12.0
        frequency: 0.5
    j2:
      motor:
        inertia: 0.012
      simulator:
        voltage:
          amplitude: 6.0
    j3:
      motor:
        inertia: 0.008
      observer:
        gains: [600.0]
'''


class Listener(Node):
    """Collect the estimates and the truth of every joint by stamp, and the diagnostics."""

    def __init__(self):
        """Subscribe to the estimate, the truth and /diagnostics."""
        super().__init__('test_listener')
        self.truth = {j: {} for j in JOINTS}
        self.estimate = {j: {} for j in JOINTS}
        self.messages = []
        self.diags = []
        self.create_subscription(JointState, 'true_state', self._truth, SENSOR_QOS)
        self.create_subscription(JointState, 'estimate', self._estimate, SENSOR_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diags.append(m), 10)

    def _truth(self, m):
        for name, w in zip(m.name, m.velocity):
            self.truth[name][stamp_ns(m.header.stamp)] = w

    def _estimate(self, m):
        self.messages.append(m)
        for name, w in zip(m.name, m.velocity):
            self.estimate[name][stamp_ns(m.header.stamp)] = w


def _values(st):
    return {kv.key: kv.value for kv in st.values}


def _status(diags, joint):
    return next(st for arr in reversed(diags) for st in arr.status if st.hardware_id == joint)


def _set(node, name, value):
    p = ParameterMsg(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY,
                                                     double_array_value=value))
    return SetParameters.Request(parameters=[p])


def test_three_joints_in_two_processes_each_estimated_rejected_and_reset_on_its_own(
        ros, tmp_path):
    path = tmp_path / 'three.yaml'
    path.write_text(THREE)
    lis = Listener()
    ros.add_node(lis)
    client = lis.create_client(SetParameters, '/observer/set_parameters')
    reset_j2 = lis.create_client(Trigger, '/observer/j2/reset')
    obs = NodeProcess('observer_node', '--params-file', str(path))
    sim = None
    try:
        assert spin_until(ros, lambda: lis.count_publishers('estimate') > 0, 30.0)
        sim = NodeProcess('simulator_node', '--params-file', str(path), '-p',
                          'simulator.duration:=6.0')
        assert spin_until(ros, lambda: len(lis.messages) > 500, 40.0)
        assert wait_for_service(client, ros) and wait_for_service(reset_j2, ros)
        # a gain that breaks j2's certificate: refused for j2, the others run on
        r = call(client, _set(lis, 'j2.observer.gains', [-5.0]), ros).results[0]
        assert not r.successful and r.reason.startswith('rejected: joint j2: the observer '
                                                        'would not contract'), r.reason
        r = call(client, _set(lis, 'j1.observer.gains', [800.0]), ros).results[0]
        assert r.successful, r.reason
        r = call(reset_j2, Trigger.Request(), ros)
        assert r.success and r.message.startswith('j2: re-initialised from the measurement')
        sec, nsec = r.message.split('t = ')[1].rstrip(' s').split('.')
        reset_ns = int(sec) * 1_000_000_000 + int(nsec)
        assert spin_until(ros, lambda: len(lis.messages) > 1300, 40.0)
        spin_for(ros, 1.5)
    finally:
        out = obs.stop() + (sim.stop() if sim else '')
    assert 'Traceback' not in out, out
    # one estimate message carries every joint, stamped with the measurement
    full = [m for m in lis.messages if list(m.name) == list(JOINTS)]
    assert len(full) >= len(lis.messages) - 3, out  # j2's reset publishes j2 alone
    for j in JOINTS:
        keys = sorted(set(lis.truth[j]) & set(lis.estimate[j]))
        assert len(keys) > 300, (j, len(keys), out)
        t = (np.array(keys) - keys[0]) * 1e-9
        err = np.array([lis.estimate[j][k] - lis.truth[j][k] for k in keys])
        late = t > 1.0
        if j == 'j2':  # the reset starts it again from 0 rad/s: settled a second later
            late &= np.array(keys) > reset_ns + 1_000_000_000
        assert np.sum(late) > 200, (j, np.sum(late))
        assert np.sqrt(np.mean(err[late] ** 2)) < 0.05, (j, out)
    statuses = {j: _status(lis.diags, j) for j in JOINTS}
    assert {st.name for st in statuses.values()} == {
        f'observer: velocity observer {j}' for j in JOINTS}
    assert _values(statuses['j2']).get('events.reset') == '1'
    assert 'events.reset' not in _values(statuses['j1'])
    assert 'the observer would not contract' not in _values(statuses['j1'])['certificate.reason']


def _node(ros, **extra):
    from dcmotor_observer.params.paramfile import load_text
    vals = load_text(THREE)
    vals.update(extra)
    node = ObserverNode(parameter_overrides=[Parameter(k, value=v) for k, v in vals.items()])
    ros.add_node(node)
    return node


def test_bad_input_on_one_joint_never_touches_the_others(ros):
    obs = _node(ros, **{'io.joint_names': ['j1', 'j2', 'j3', 'j4']})
    pubs = driver(ros, {'joint_states': JointState})
    got = []
    lis = Node('test_listener')
    ros.add_node(lis)
    lis.create_subscription(JointState, 'estimate', got.append, SENSOR_QOS)
    spin_for(ros, 0.3)

    def send(k, names=('j1', 'j2', 'j3'), position=(0.0, 0.1, 0.2), effort=(0.5, 0.6, 0.7)):
        m = JointState(name=list(names), position=list(position), effort=list(effort))
        m.header.stamp.sec, m.header.stamp.nanosec = 100, k * 4_000_000
        pubs['joint_states'].publish(m)
        spin_for(ros, 0.01)

    for k in range(1, 6):
        send(k)
    send(6, effort=(0.5, math.nan, 0.7))            # NaN in j2's effort
    send(7, effort=(0.5, 0.6))                      # effort shorter than position: j3
    send(8, effort=())                              # no effort at all
    send(9, names=('j3', 'j1', 'j2'), position=(0.2, 0.0, 0.1), effort=(0.7, 0.5, 0.6))
    send(10, names=('j1', 'j3'), position=(0.0, 0.2), effort=(0.5, 0.7))  # j2 disappears
    assert spin_until(ros, lambda: len(got) >= 9, 5.0), len(got)
    by = {j: obs.channels[j].stream.counts for j in ('j1', 'j2', 'j3', 'j4')}
    assert by['j2']['nonfinite:armature_current'] == 1
    assert by['j3']['short_effort_array'] == 2 and by['j1']['short_effort_array'] == 1
    assert by['j2']['missing_joint:j2'] == 1
    assert by['j4']['missing_joint:j4'] == 10  # listed, never there
    assert obs.channels['j1'].stream.estimator.accepted == 9
    assert obs.channels['j2'].stream.estimator.accepted == 7
    assert obs.channels['j3'].stream.estimator.accepted == 8
    for m in got:
        assert all(math.isfinite(v) for v in m.velocity)
        assert len(m.position) == len(m.name) == len(m.velocity)
    # reordered names are read by name
    assert [list(m.name) for m in got][-2:] == [['j1', 'j2', 'j3'], ['j1', 'j3']]
    st = {j: obs.diagnostic_status(j) for j in ('j1', 'j2', 'j3', 'j4')}
    assert st['j4'].level == DiagnosticStatus.STALE, st['j4'].message
    assert 'arrive without joint j4' in st['j4'].message
    assert st['j1'].level == DiagnosticStatus.WARN  # its own skips (short effort)
    obs.destroy_node()
    lis.destroy_node()


def test_a_joint_listed_twice_refuses_to_start_with_the_reason(ros):
    with pytest.raises(StartupError, match="io.joint_names: 'j1' is listed twice"):
        _node(ros, **{'io.joint_names': ['j1', 'j2', 'j1']})


def test_a_bad_joint_setting_refuses_to_start_naming_the_joint(ros):
    with pytest.raises(StartupError, match='j2.motor.inertia: -1.0 must be > 0'):
        _node(ros, **{'j2.motor.inertia': -1.0})


def test_shared_per_joint_values_are_read_only_and_say_where_to_set(ros):
    obs = _node(ros)
    r = obs.set_parameters([Parameter('motor.inertia', value=0.02)])[0]
    assert not r.successful and 'read-only' in r.reason, r.reason
    d = obs.describe_parameter('motor.inertia')
    assert 'set <joint>.motor.inertia to change a joint' in d.additional_constraints
    assert obs.get_parameter('j2.motor.inertia').value == 0.012
    assert obs.get_parameter('j1.motor.inertia').value == 0.01
    r = obs.set_parameters([Parameter('j3.motor.inertia', value=0.009)])[0]
    assert r.successful, r.reason
    assert obs.channels['j3'].cfg.motor.J == 0.009 and obs.channels['j1'].cfg.motor.J == 0.01
    obs.destroy_node()


def test_the_shipped_robot_files_start_every_joint(ros):
    from conftest import ROOT
    from ros_helpers import overrides
    for name, joints in (('diff_drive.yaml', 2), ('six_joint_arm.yaml', 6)):
        assert os.path.exists(os.path.join(ROOT, 'config', name))
        obs = ObserverNode(parameter_overrides=overrides(name))
        assert len(obs.channels) == joints
        assert all(ch.cert.contracting for ch in obs.channels.values())
        obs.destroy_node()
