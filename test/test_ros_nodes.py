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

"""ROS tests with real rclpy nodes, topics, parameter services and processes (no mocks)."""

import math
import os

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from conftest import ROOT
from dcmotor_observer.nodes.conversions import SENSOR_QOS, stamp_ns
from dcmotor_observer.nodes.observer_node import ObserverNode, StartupError
from dcmotor_observer.nodes.simulator_node import SimulatorNode
from ros_helpers import call, driver, NodeProcess, overrides, spin_for, spin_until, \
    wait_for_service

pytestmark = pytest.mark.ros


class Listener(Node):
    """Collect the truth, the estimates and the diagnostics by stamp."""

    def __init__(self):
        """Subscribe to what the nodes publish."""
        super().__init__('test_listener')
        self.truth, self.estimate, self.diags = {}, {}, []
        self.create_subscription(JointState, 'true_state',
                                 lambda m: self.truth.__setitem__(stamp_ns(m.header.stamp),
                                                                  m.velocity[0]), SENSOR_QOS)
        self.create_subscription(JointState, 'estimate', self._est, SENSOR_QOS)
        self.create_subscription(DiagnosticArray, '/diagnostics',
                                 lambda m: self.diags.extend(m.status), 10)
        self.estimate_msgs = []

    def _est(self, m):
        self.estimate[stamp_ns(m.header.stamp)] = m.velocity[0]
        self.estimate_msgs.append(m)

    def matched_error(self):
        keys = sorted(set(self.truth) & set(self.estimate))
        return (np.array(keys), np.array([self.estimate[k] - self.truth[k] for k in keys]))

    def last_diag(self):
        return next(d for d in reversed(self.diags) if 'velocity observer' in d.name)


def _diag_values(st):
    return {kv.key: kv.value for kv in st.values}


def test_in_process_estimate_converges_to_the_truth(ros):
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    lis = Listener()
    for n in (sim, obs, lis):
        ros.add_node(n)
    assert spin_until(ros, lambda: len(lis.estimate) > 2500, 30.0)
    keys, err = lis.matched_error()
    t = (keys - keys[0]) * 1e-9
    assert abs(err[0]) > 0.5  # the observer started wrong (the motor spun at 1 rad/s)
    assert np.sqrt(np.mean(err[t > 1.0] ** 2)) < 0.01
    assert np.all(np.isfinite(err))
    # nothing lost in one process: every truth sample after the first has its estimate
    assert len(keys) >= len(lis.truth) - 3
    for n in (sim, obs, lis):
        n.destroy_node()


def _replica_truth(cfg_path: str, rate: float, n: int) -> np.ndarray:
    """The simulator node's true velocity at samples 0..n-1, recomputed in the core.

    The node steps PlantSimulator.step at k / rate; the same calls here give the
    same numbers, so a test does not depend on receiving every true_state message.
    """
    from dcmotor_observer.params.config import load_config
    from dcmotor_observer.sim.simulation import PlantSimulator
    cfg = load_config(cfg_path)
    sc = cfg.scenario()
    sim = PlantSimulator(sc.plant, sc.x0, sc.inputs, sc.load, drive=sc.drive)
    xs = [sim.x.copy()] + [sim.step(k / rate) for k in range(1, n)]
    return np.array([x[-1] for x in xs])


def test_separate_processes_with_the_same_params_file(ros):
    executor = 'single'
    cfg = os.path.join(ROOT, 'config', 'series_chiasson_mehta.yaml')
    lis = Listener()
    ros.add_node(lis)
    obs = NodeProcess('observer_node', '--params-file', cfg, args=('--executor', executor))
    sim = None
    try:
        assert spin_until(ros, lambda: lis.count_publishers('estimate') > 0, 30.0)
        # 250 Hz: this test is about processes and one params file, not throughput; at
        # 1 kHz the in-test listener can fall behind on a loaded 2-core machine
        # and for this listener's true_state subscription: without it, a listener that
        # discovered the simulator late (a loaded machine) could get no truth at all
        sim = NodeProcess('simulator_node', '--params-file', cfg, '-p',
                          'simulator.duration:=3.0', '-p', 'simulator.rate:=250.0',
                          '-p', 'simulator.wait_for_truth_subscriber:=true')
        assert spin_until(ros, lambda: len(lis.estimate) > 600, 40.0)
        spin_for(ros, 1.5)
    finally:
        out = obs.stop() + (sim.stop() if sim else '')
    # The truth: the true_state messages that arrived, checked against the simulator's
    # own computation replayed here, which then gives the truth at every estimate's
    # stamp. Now and then (about 1 run in 10 here) this listener gets only 0.44-0.49 s
    # worth of the run's true_state (112-124 of 751), while the observer gets every
    # sample and all 751 estimates arrive: a DDS delivery problem between the simulator
    # and the test process (cause not found), not the observer's.
    first = min(lis.truth)  # sample k = j of the run: the first true_state received
    replica = _replica_truth(cfg, 250.0, 800)
    got = {round((ns - first) / 4e6): w for ns, w in lis.truth.items()}
    assert len(got) > 50, (len(got), out)
    offsets = np.array([round((ns - first) / 4e6) for ns in sorted(lis.estimate)])
    # the simulator waits for the observer, so its first estimate is sample 0 (or 1, if
    # DDS dropped the very first); the received truth must then match the replica
    j0 = -int(offsets.min())
    j = next((j for j in range(j0, j0 + 3)
              if max(abs(replica[k + j] - w) for k, w in got.items()) < 1e-9), None)
    assert j is not None, 'the replica does not reproduce the simulator node'
    ks = offsets + j
    w_hat = np.array([lis.estimate[ns] for ns in sorted(lis.estimate)])
    assert len(ks) > 700 and ks.min() >= 0 and ks.max() < len(replica), (len(ks), out)
    t = ks / 250.0
    err = w_hat - replica[ks]
    assert np.sum(t > 1.5) > 300, (executor, len(ks), len(lis.truth), out)
    assert np.sqrt(np.mean(err[t > 1.5] ** 2)) < 0.5, out
    st = lis.last_diag()
    assert 'certificate.contracting' in _diag_values(st)


def test_events_executor_process_estimates_every_sample_and_stops_on_sigint(ros):
    """--executor events: the node runs its callbacks (rclpy 7.1.x's spin() did not)."""
    cfg = os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml')
    lis = Listener()
    ros.add_node(lis)
    obs = NodeProcess('observer_node', '--params-file', cfg, args=('--executor', 'events'))
    try:
        pubs = driver(ros, {'joint_states': JointState, 'armature_current': Float64,
                            'armature_voltage': Float64})
        # our publishers see the node's subscriptions; let the node see our publishers
        # too (a best-effort reader drops data of a writer it has not matched yet)
        spin_for(ros, 1.0)
        for k in range(300):
            pubs['armature_voltage'].publish(Float64(data=1.0))
            pubs['armature_current'].publish(Float64(data=0.1))
            msg = JointState(name=['motor_joint'], position=[0.001 * k])
            msg.header.stamp.sec, msg.header.stamp.nanosec = 1 + k // 1000, (k % 1000) * 10**6
            pubs['joint_states'].publish(msg)
            spin_for(ros, 0.003)
        assert spin_until(ros, lambda: len(lis.estimate) >= 300, 20.0), len(lis.estimate)

        def accepted():
            diags = [d for d in lis.diags if 'velocity observer' in d.name]
            return diags and _diag_values(diags[-1])['samples.accepted']
        assert spin_until(ros, lambda: accepted() == '300', 5.0), accepted()
    finally:
        out = obs.stop()
    assert obs.proc.returncode == 0, out
    assert 'Traceback' not in out, out


def test_optional_outputs_follow_their_parameters_at_runtime(ros):
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    obs = ObserverNode(parameter_overrides=overrides(
        'ctms_pm_motor.yaml', io__publish_velocity=False, io__publish_signal_estimates=False))
    lis = Listener()
    got = {'velocity': 0, 'estimate/armature_current': 0}
    for topic in got:
        lis.create_subscription(Float64, topic,
                                lambda m, t=topic: got.__setitem__(t, got[t] + 1), SENSOR_QOS)
    for n in (sim, obs, lis):
        ros.add_node(n)
    assert spin_until(ros, lambda: len(lis.estimate) > 500, 30.0)
    assert got == {'velocity': 0, 'estimate/armature_current': 0}  # off: the estimate only
    result = obs.set_parameters([Parameter('io.publish_velocity', value=True),
                                 Parameter('io.publish_signal_estimates', value=True)])
    assert all(r.successful for r in result)
    assert spin_until(ros, lambda: min(got.values()) > 200, 30.0), got
    for n in (sim, obs, lis):
        n.destroy_node()


def _param_clients(node):
    return (node.create_client(SetParameters, '/observer/set_parameters'),
            node.create_client(SetParametersAtomically, '/observer/set_parameters_atomically'))


def _msg(name, value):
    return Parameter(name, value=value).to_parameter_msg()


def test_parameter_changes_through_the_real_services(ros):
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    lis = Listener()
    client = Node('test_param_client')
    for n in (obs, sim, lis, client):
        ros.add_node(n)
    set_one, set_atomic = _param_clients(client)
    assert wait_for_service(set_one, ros) and wait_for_service(set_atomic, ros)
    assert spin_until(ros, lambda: len(lis.estimate) > 300, 20.0)

    # gains alone while tuning is 'paper': accepted but ignored (the paper's gains stay)
    r = call(set_one, SetParameters.Request(parameters=[_msg('observer.gains', [-5.0, 0.0])]),
             ros)
    assert r.results[0].successful, r.results[0].reason
    assert obs.estimator.design.gains == (1000.0, 0.0)
    # tuning alone to manual: accepted, and it keeps the gains in use (written back)
    call(set_one, SetParameters.Request(parameters=[_msg('observer.gains', [])]), ros)
    r = call(set_one, SetParameters.Request(parameters=[_msg('observer.tuning', 'manual')]),
             ros)
    assert r.results[0].successful, r.results[0].reason
    assert obs.estimator.design.gains == (1000.0, 0.0)
    assert spin_until(ros, lambda: list(obs.get_parameter('observer.gains').value) ==
                      [1000.0, 0.0], 5.0)
    # and back to paper alone, with those manual gains still set: accepted
    r = call(set_one, SetParameters.Request(parameters=[_msg('observer.tuning', 'paper')]),
             ros)
    assert r.results[0].successful, r.results[0].reason
    # tuning and gains together, atomically, but gains that do not contract: rejected,
    # saying which condition failed and by how much; the node keeps its old values
    r = call(set_atomic, SetParametersAtomically.Request(parameters=[
        _msg('observer.tuning', 'manual'), _msg('observer.gains', [-5.0, 0.0])]), ros)
    assert not r.result.successful
    assert 'would not contract' in r.result.reason and 'g11 > 0 (off by 5)' in r.result.reason
    assert obs.get_parameter('observer.tuning').value == 'paper'
    # moving both together through the invalid intermediate point: accepted
    n_before = len(lis.estimate_msgs)
    r = call(set_atomic, SetParametersAtomically.Request(parameters=[
        _msg('observer.tuning', 'manual'), _msg('observer.gains', [300.0, 5.0])]), ros)
    assert r.result.successful, r.result.reason
    assert obs.estimator.design.gains == (300.0, 5.0)
    assert spin_until(ros, lambda: len(lis.estimate_msgs) > n_before + 100, 20.0)
    # no jump in the estimate across the change: per sample period, from the stamps (on a
    # loaded machine the listener may miss messages, best effort). A silence of the input
    # longer than limits.max_gap (an observer stalled by the load, its queue overflowing)
    # re-initialises the estimate by design: such steps are left out, and each must be a
    # counted re-initialisation.
    msgs = lis.estimate_msgs[n_before - 20:n_before + 20]
    v = np.array([m.velocity[0] for m in msgs])
    ns = np.array([stamp_ns(m.header.stamp) for m in msgs])
    steps = np.diff(ns)
    periods = np.maximum(np.round(steps / 1e6), 1.0)  # 1 ms samples
    within = (steps > 0) & (steps <= obs.estimator.limits.max_gap * 1e9)
    events = dict(obs.estimator.events)
    assert np.count_nonzero(~within) <= events.get('gap_reinit', 0), (steps.tolist(), events)
    assert np.count_nonzero(within) >= 30, (steps.tolist(), events)
    jumps = np.abs(np.diff(v))[within] / periods[within]
    assert np.max(jumps) < 0.05, (steps.tolist(), np.diff(v).tolist(), events)
    # a motor parameter that breaks physics: rejected by the core's rule
    r = call(set_one, SetParameters.Request(parameters=[_msg('motor.inertia', 0.0)]), ros)
    assert not r.results[0].successful
    assert 'motor.inertia: 0.0 must be > 0' in r.results[0].reason
    # the wrong type: rejected by ROS itself
    r = call(set_one, SetParameters.Request(parameters=[_msg('motor.inertia', 1)]), ros)
    assert not r.results[0].successful
    # read-only after start
    r = call(set_one, SetParameters.Request(parameters=[_msg('io.joint_name', 'x')]), ros)
    assert not r.results[0].successful
    for n in (obs, sim, lis, client):
        n.destroy_node()


def test_a_runtime_retune_never_stops_the_estimate(ros):
    """A new torque noise on the auto-tuned servo (the tuner runs, tens of ms): the old
    gains estimate every sample until the certified new ones swap in; no gap in the
    estimate's stamps; the tuned gains are written back (at start too). A retune the tuner
    refuses is undone, with the reason."""
    obs = ObserverNode(parameter_overrides=overrides('small_servo.yaml'))
    # a quarter of real time: three nodes on one executor need ~1.5 ms a sample here, and
    # a simulator 1000 samples ahead would overflow the observer's queue (samples lost
    # before the observer, which is not what this test is about)
    sim = SimulatorNode(parameter_overrides=overrides('small_servo.yaml',
                                                      simulator__speed=0.25))
    lis = Listener()
    client = Node('test_param_client')
    for n in (obs, sim, lis, client):
        ros.add_node(n)
    _, set_atomic = _param_clients(client)
    assert wait_for_service(set_atomic, ros)
    assert spin_until(ros, lambda: len(lis.estimate) > 300, 20.0)
    start_gains = obs.estimator.design.G.copy()
    started = obs.get_parameter('observer.tuned_fingerprint').value
    assert started and np.allclose(obs.get_parameter('observer.tuned_gains').value,
                                   start_gains.ravel())
    noise = obs.get_parameter('model_noise.torque_noise').value
    n_before = len(lis.estimate_msgs)
    r = call(set_atomic, SetParametersAtomically.Request(parameters=[
        _msg('model_noise.torque_noise', 4 * noise)]), ros)
    assert r.result.successful, r.result.reason
    assert spin_until(ros, lambda: obs.last_retune is not None, 20.0)
    done = obs.last_retune
    assert done.outcome.startswith('applied'), done.outcome
    assert done.samples >= 1  # estimated with the old gains while the tuner ran
    assert not np.allclose(obs.estimator.design.G, start_gains)
    assert spin_until(ros, lambda: len(lis.estimate_msgs) > n_before + done.samples + 50, 20.0)
    ns = np.array([stamp_ns(m.header.stamp) for m in lis.estimate_msgs[n_before - 5:]])
    assert np.max(np.diff(ns)) <= 2 * 1e6, np.diff(ns).max()  # 1 ms samples
    # the tuned gains go back into the parameters: a dump starts without tuning
    assert spin_until(ros, lambda: obs.get_parameter('observer.tuned_fingerprint').value not in
                      (started, ''), 5.0)
    assert np.allclose(obs.get_parameter('observer.tuned_gains').value,
                       obs.estimator.design.G.ravel())
    # a rate no sampled observer reaches: accepted as a value, refused by the tuner, undone
    G = obs.estimator.design.G.copy()
    r = call(set_atomic, SetParametersAtomically.Request(parameters=[
        _msg('observer.min_rate', 1e6)]), ros)
    assert r.result.successful, r.result.reason
    assert spin_until(ros, lambda: obs.last_retune is not done, 20.0)
    assert obs.last_retune.outcome.startswith('rejected'), obs.last_retune.outcome
    assert 'observer.min_rate: 1000000.0 cannot be certified' in obs.last_retune.outcome
    assert spin_until(ros, lambda: obs.get_parameter('observer.min_rate').value != 1e6, 5.0)
    assert np.array_equal(obs.estimator.design.G, G)
    obs.publish_diagnostics()
    assert spin_until(ros, lambda: any(_diag_values(d).get('retune.last', '').startswith(
        'rejected') for d in lis.diags), 5.0)
    for n in (obs, sim, lis, client):
        n.destroy_node()


def test_the_diagnostics_say_when_the_predicted_error_is_too_low(ros):
    """The servo's drive with 5 x the unmodelled torque the observer's file declares: the
    node's diagnostics go to WARN, saying the predicted velocity error is too low, by how
    much, and to identify this joint; the whole-run residual ratios are in the values.
    With the torque as declared, over as many samples, no such word."""
    def said(lis):
        return [d for d in lis.diags if 'velocity observer' in d.name and
                'too low' in d.message]

    def start(**simulator):
        nodes = (ObserverNode(parameter_overrides=overrides('small_servo.yaml')),
                 SimulatorNode(parameter_overrides=overrides(
                     'small_servo.yaml', simulator__speed=0.5, **simulator)),
                 Listener())
        for n in nodes:
            ros.add_node(n)
        return nodes
    obs, sim, lis = start()
    assert spin_until(ros, lambda: obs.estimator.accepted > 2500, 30.0)
    obs.publish_diagnostics()
    spin_for(ros, 0.2)
    assert lis.diags and not said(lis), [d.message for d in lis.diags]
    for n in (obs, sim, lis):
        ros.remove_node(n)
        n.destroy_node()

    obs, sim, lis = start(simulator__disturbance_std=0.035)
    assert spin_until(ros, lambda: said(lis), 30.0), [d.message for d in lis.diags[-3:]]
    assert obs.estimator.accepted <= 2500 + 1000  # found within about as many samples
    st = said(lis)[0]
    assert st.level == DiagnosticStatus.WARN
    assert 'noise model is too optimistic' in st.message and 'run identify' in st.message
    values = _diag_values(st)
    assert float(values['monitor.run_ratio.motor_accel']) > 1.5
    for n in (obs, sim, lis):
        n.destroy_node()


def test_diagnostics_certificate_rates_and_stale(ros):
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml',
                                                      simulator__duration=2.0))
    lis = Listener()
    for n in (obs, sim, lis):
        ros.add_node(n)
    assert spin_until(ros, lambda: any(d.level == DiagnosticStatus.OK and 'velocity observer'
                                       in d.name for d in lis.diags), 20.0)
    ok = [d for d in lis.diags if d.level == DiagnosticStatus.OK]
    v = _diag_values(ok[0])
    assert v['certificate.contracting'] == 'True'
    assert float(v['certificate.log_norm [1/s]']) == pytest.approx(-2.0)
    assert float(v['certificate.peak_factor']) == 1.0
    eig = [float(x) for x in v['certificate.eigenvalues [1/s]'].split(',')]
    assert eig == pytest.approx([-1000.0, -10.0, -2.0], rel=1e-3)
    # the rates are counts per period: summed over every period they account for every
    # joint_states message the node received (no timing assumption)
    assert spin_until(ros, lambda: lis.last_diag().level == DiagnosticStatus.STALE, 20.0)
    spin_for(ros, 1.2)
    statuses = [d for d in lis.diags if 'velocity observer' in d.name]
    received = sum(float(_diag_values(d)['rate.joint_states [Hz]']) for d in statuses) * \
        obs._diag_period
    assert received == pytest.approx(obs.estimator.accepted + sum(obs.stream.counts.values()),
                                     abs=0.5)
    assert max(float(_diag_values(d)['rate.joint_states [Hz]']) for d in statuses) > 0
    # the simulation stops at 2 s: the observer must go STALE, naming the silent topic
    assert spin_until(ros, lambda: lis.last_diag().level == DiagnosticStatus.STALE, 20.0)
    assert 'no joint_states for' in lis.last_diag().message
    for n in (obs, sim, lis):
        n.destroy_node()


def test_reset_service_reinitialises_from_the_latest_measurement(ros):
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    lis = Listener()
    client = Node('test_reset_client')
    for n in (obs, sim, lis, client):
        ros.add_node(n)
    cli = client.create_client(Trigger, '/observer/reset')
    assert wait_for_service(cli, ros)
    r = call(cli, Trigger.Request(), ros)
    assert r.success and 'no measurement yet' in r.message
    assert spin_until(ros, lambda: len(lis.estimate) > 1500, 20.0)
    assert abs(obs.estimator.observer.x[2]) > 0.01  # the motor turns: the estimate knows it
    r = call(cli, Trigger.Request(), ros)
    assert r.success and 're-initialised from the measurement' in r.message
    assert obs.estimator.events['reset'] == 2
    # re-initialised: the velocity estimate restarts from observer.initial_velocity = 0 at
    # the measurement it names; that estimate is published with the measurement's stamp
    sec, frac = r.message.split('t = ')[1].split(' s')[0].split('.')
    ns = int(sec) * 10 ** 9 + int(frac)
    assert spin_until(ros, lambda: lis.estimate.get(ns) == 0.0, 5.0)
    for n in (obs, sim, lis, client):
        n.destroy_node()


def test_use_sim_time_with_clock(ros):
    sim = SimulatorNode(parameter_overrides=overrides(
        'ctms_pm_motor.yaml', simulator__publish_clock=True, simulator__speed=2.0))
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml') +
                       [Parameter('use_sim_time', value=True)])
    lis = Listener()
    for n in (sim, obs, lis):
        ros.add_node(n)
    assert spin_until(ros, lambda: len(lis.estimate) > 1000, 60.0), \
        (len(lis.estimate), dict(obs.stream.counts), obs.estimator.accepted)
    # stamps are simulated time, from 0, not wall-clock epoch time
    assert max(lis.estimate) < 100 * 10 ** 9
    assert obs.get_clock().now().nanoseconds < 100 * 10 ** 9
    # an unstamped JointState takes the node clock, which is /clock: stop the simulator,
    # set /clock ourselves, and the sample must carry exactly that time
    from rosgraph_msgs.msg import Clock
    pub = lis.create_publisher(JointState, 'joint_states', SENSOR_QOS)
    clock = lis.create_publisher(Clock, '/clock', 10)
    sim._timer.cancel()
    n = -1
    while n != obs.estimator.accepted:  # the simulator's last messages drained
        n = obs.estimator.accepted
        spin_for(ros, 0.2)
    last = obs.stream.last_sample['stamp_ns']
    t_set = last + 200_000_000  # 0.2 s on: within the held current's stale timeout
    clock.publish(Clock(clock=Time(sec=t_set // 10 ** 9, nanosec=t_set % 10 ** 9)))
    assert spin_until(ros, lambda: obs.get_clock().now().nanoseconds == t_set, 5.0)
    before = obs.estimator.accepted
    pub.publish(JointState(name=['motor_joint'], position=[0.0]))
    assert spin_until(ros, lambda: obs.estimator.accepted == before + 1, 5.0), \
        obs.stream.counts
    assert obs.stream.last_sample['stamp_ns'] == t_set
    for n in (sim, obs, lis):
        n.destroy_node()


def test_non_contracting_gains_stop_the_node_unless_allowed(ros):
    bad = overrides('ctms_pm_motor.yaml', observer__tuning='manual',
                    observer__gains=[-1.0, 0.0])
    with pytest.raises(StartupError, match=r'do not contract.*g11 > 0 \(off by 1\)'):
        ObserverNode(parameter_overrides=bad)
    obs = ObserverNode(parameter_overrides=bad + [
        Parameter('observer.allow_non_contracting', value=True)])
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    lis = Listener()
    for n in (obs, sim, lis):
        ros.add_node(n)
    assert spin_until(ros, lambda: len(lis.estimate) > 1200 and any(
        'velocity observer' in d.name for d in lis.diags), 20.0)
    st = lis.last_diag()
    assert st.level == DiagnosticStatus.WARN and 'gains do not contract' in st.message
    for n in (obs, sim, lis):
        n.destroy_node()


def test_startup_refusal_as_a_process_exits_1_with_the_reason(ros):
    p = NodeProcess('observer_node', '--params-file',
                    os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'), '-p',
                    'motor.armature_resistance:=-2.0')
    p.proc.wait(timeout=30)
    out = p.stop()
    assert p.proc.returncode == 1
    assert 'motor.armature_resistance: -2.0 must be >= 0' in out


def test_bad_messages_are_skipped_diagnosed_and_survived(ros):
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    lis = Listener()
    for n in (obs, lis):
        ros.add_node(n)
    pubs = driver(ros, {'joint_states': JointState, 'armature_current': Float64,
                        'armature_voltage': Float64})
    js, cur, vol = pubs['joint_states'], pubs['armature_current'], pubs['armature_voltage']

    def send(k, position=0.0, current=0.1, name='motor_joint'):
        vol.publish(Float64(data=1.0))
        cur.publish(Float64(data=current))
        spin_for(ros, 0.005)
        m = JointState(name=[name], position=[position] if position is not None else [])
        m.header.stamp.sec, m.header.stamp.nanosec = 100, k * 1_000_000
        js.publish(m)
        spin_for(ros, 0.01)

    for k in range(1, 6):
        send(k)
    send(6, current=math.nan)
    send(7, name='other_joint')
    send(8, position=None)
    send(9, position=math.inf)
    send(9)  # the first usable sample at this stamp: used
    for k in range(10, 15):
        send(k)
    send(14)  # a duplicate stamp
    assert spin_until(ros, lambda: obs.published >= 10, 5.0)
    skipped = obs.stream.counts
    assert skipped['nonfinite:armature_current'] == 1
    assert skipped['missing_joint:motor_joint'] == 1
    assert skipped['short_position_array'] == 1
    assert skipped['nonfinite:position'] == 1
    assert skipped['duplicate_stamp'] == 1
    assert obs.published == 11  # 5 + 1 (k = 9, the first with that stamp) + 5
    assert all(math.isfinite(m.velocity[0]) for m in lis.estimate_msgs)
    obs.publish_diagnostics()
    assert spin_until(ros, lambda: any('skipped.duplicate_stamp' in _diag_values(d)
                                       for d in lis.diags), 5.0)
    for n in (obs, lis):
        n.destroy_node()


def test_offline_replay_equals_the_live_node_fed_by_the_player(ros, tmp_path):
    from dcmotor_observer.commands.record import record
    from dcmotor_observer.commands.replay import replay
    from dcmotor_observer.nodes.player_node import PlayerNode
    cfg = os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml')
    bag = str(tmp_path / 'bag')
    record(cfg, 1.0, bag, start_ns=1_700_000_000_000_000_000)
    offline = replay(bag, str(tmp_path / 'out'), cfg, plots=False, progress=False)
    import csv
    with open(tmp_path / 'out' / 'replay.csv') as f:  # stamps as exact integers
        off = {int(r['stamp_ns']): float(r['omega_hat']) for r in csv.DictReader(f)}
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    lis = Listener()
    # played at half speed, so every sample is taken before the next arrives
    player = PlayerNode(parameter_overrides=[Parameter('player.bag', value=bag),
                                             Parameter('player.rate', value=0.5)])
    for n in (obs, lis, player):
        ros.add_node(n)
    assert spin_until(ros, lambda: player.done, 30.0)
    spin_for(ros, 0.3)
    live = lis.estimate
    assert offline['samples_estimated'] == 1001
    assert len(live) == 1001, obs.stream.counts
    assert live.keys() == off.keys()
    diff = max(abs(live[k] - off[k]) for k in off)
    print(f'max |live - offline| = {diff:.3g} rad/s')
    assert diff < 1e-9
    for n in (obs, lis, player):
        n.destroy_node()


def test_a_looping_player_resets_the_observer(ros, tmp_path):
    from dcmotor_observer.commands.record import record
    from dcmotor_observer.nodes.player_node import PlayerNode
    bag = str(tmp_path / 'bag')
    record(os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'), 0.3, bag)
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml',
                                                     limits__backward_reset=0.2))
    player = PlayerNode(parameter_overrides=[Parameter('player.bag', value=bag),
                                             Parameter('player.rate', value=2.0),
                                             Parameter('player.loop', value=True)])
    for n in (obs, player):
        ros.add_node(n)
    assert spin_until(ros, lambda: player.loops >= 2, 20.0)
    spin_for(ros, 0.2)
    assert obs.estimator.events['time_jump_reset'] >= 1
    assert obs.published > 300
    for n in (obs, player):
        n.destroy_node()


def test_a_sample_period_beyond_the_holds_reach_is_a_warning_live(ros):
    """The series motor sampled every 0.2 s, beyond a quarter of its Lt/Rt = 0.127 s: the
    diagnostics WARN and name the spacing."""
    slow = dict(observer__sample_period=0.2, limits__max_gap=1.0, simulator__rate=5.0)
    sim = SimulatorNode(parameter_overrides=overrides('series_chiasson_mehta.yaml', **slow))
    obs = ObserverNode(parameter_overrides=overrides('series_chiasson_mehta.yaml', **slow))
    lis = Listener()
    for n in (sim, obs, lis):
        ros.add_node(n)
    assert spin_until(ros, lambda: obs.estimator.accepted >= 4, 30.0)
    obs.publish_diagnostics()
    assert spin_until(ros, lambda: any('velocity observer' in d.name for d in lis.diags), 10.0)
    said = [d for d in lis.diags if 'velocity observer' in d.name and
            'observer.sample_period: 0.2 s is longer than 0.0318 s' in d.message]
    assert said and said[-1].level == DiagnosticStatus.WARN, [d.message for d in lis.diags]
    for n in (sim, obs, lis):
        n.destroy_node()


def test_a_wrong_model_is_reported_live(ros):
    """CTMS, simulator and observer in one executor: nominal, the diagnostics report no
    inconsistency; the simulated motor's inertia doubled at runtime (the observer's file
    unchanged), the velocity error grows far beyond the prediction and the diagnostics
    go to WARN saying the model does not fit the measurements."""
    # a third of real time: three nodes in one executor keep up on a loaded machine (the
    # Float64 voltage has no stamp: a drive overloaded enough to lose messages pairs a
    # JointState with another sample's voltage, which the monitor rightly reports)
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml',
                                                      simulator__speed=0.3))
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    lis = Listener()
    for n in (sim, obs, lis):
        ros.add_node(n)

    def found():
        return [d for d in lis.diags if 'velocity observer' in d.name and
                'does not fit the measurements' in d.message]
    assert spin_until(ros, lambda: obs.estimator.accepted > 3000, 30.0)
    obs.publish_diagnostics()
    spin_for(ros, 0.2)
    predicted = obs.channels[obs.joints[0]].cfg.prediction.velocity_std
    _, err = lis.matched_error()
    assert np.sqrt(np.mean(err[-1000:] ** 2)) < 10 * predicted
    assert lis.diags and not found(), [d.message for d in lis.diags]
    assert not any("quarter of the motor's time constant" in d.message for d in lis.diags)
    inertia = sim.get_parameter('motor.inertia').value
    assert sim.set_parameters([Parameter('motor.inertia', value=2 * inertia)])[0].successful
    start = obs.estimator.accepted
    assert spin_until(ros, lambda: obs.estimator.accepted > start + 3000, 30.0)
    obs.publish_diagnostics()
    spin_for(ros, 0.2)
    _, err = lis.matched_error()
    assert np.sqrt(np.mean(err[-1000:] ** 2)) > 10 * predicted
    assert found(), [d.message for d in lis.diags[-3:]]
    assert found()[-1].level == DiagnosticStatus.WARN
    for n in (sim, obs, lis):
        n.destroy_node()
