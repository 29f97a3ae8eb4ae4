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

"""Reliability of the nodes as users run them: stops under load, parameters, topics.

Each test here failed before its fix (issue "Reliability"): Ctrl-C crashing the nodes on
a busy machine, parameters without a value (``ros2 param dump`` printed ``{}``),
runtime motor parameters the simulator accepted and ignored, misspelt parameters that
started silently, estimate topics advertised for models that never publish them, a
player that never exited.
"""

import os
import random
import signal
import time

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from conftest import config_path, ROOT
from dcmotor_observer.nodes.conversions import SENSOR_QOS, stamp_ns
from dcmotor_observer.nodes.observer_node import ObserverNode
from dcmotor_observer.nodes.simulator_node import SimulatorNode
from dcmotor_observer.params import paramfile
from ros_helpers import Busy, call, NodeProcess, overrides, spin_until, wait_for_service

pytestmark = pytest.mark.ros
CTMS = os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml')


@pytest.mark.parametrize('module', ['simulator_node', 'observer_node'])
def test_sigint_at_any_moment_under_load_exits_0_without_a_traceback(ros, module):
    """One or two SIGINTs, at random moments, on a busy machine: exit 0, no traceback."""
    rng = random.Random(7)
    with Busy(2):
        for k in range(4):
            p = NodeProcess(module, '--params-file', CTMS,
                            '-p', 'simulator.wait_for_subscriber:=false')
            assert p.wait_for_line('[INFO]', 60.0), 'the node did not start'
            time.sleep(rng.uniform(0.0, 1.0))  # mid-run: the simulator publishes at 1 kHz
            p.proc.send_signal(signal.SIGINT)
            if k % 2:
                time.sleep(rng.uniform(0.0, 0.05))
                if p.proc.poll() is None:
                    p.proc.send_signal(signal.SIGINT)  # impatient users press twice
            out = p.stop()
            assert p.proc.returncode == 0, out
            assert 'Traceback' not in out and 'RCLError' not in out, out


def test_sigterm_as_launch_sends_it_also_exits_0(ros):
    p = NodeProcess('observer_node', '--params-file', CTMS)
    time.sleep(2.0)
    p.proc.send_signal(signal.SIGTERM)
    out = p.stop()
    assert p.proc.returncode == 0 and 'Traceback' not in out, out


def _all_parameters(client_node, target, ros):
    lst = client_node.create_client(ListParameters, f'/{target}/list_parameters')
    get = client_node.create_client(GetParameters, f'/{target}/get_parameters')
    assert wait_for_service(lst, ros) and wait_for_service(get, ros)
    names = list(call(lst, ListParameters.Request(), ros).result.names)
    values = call(get, GetParameters.Request(names=names), ros).values
    return names, values


def test_every_listed_parameter_has_a_value_and_a_dump_loads_back(ros, tmp_path):
    """As ros2 param dump does: list, get all at once; write the file; a fresh node
    started from it has the same parameters, and its dump is the same file."""
    from rclpy.parameter import parameter_value_to_python
    obs = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    client = Node('test_dump_client')
    for n in (obs, client):
        ros.add_node(n)
    names, values = _all_parameters(client, 'observer', ros)
    assert len(values) == len(names)  # an unset parameter made the whole answer empty
    got = dict(zip(names, (parameter_value_to_python(v) for v in values)))
    for name in ('observer.gains', 'observer.gain_matrix', 'observer.norm_weights'):
        assert name in got and list(got[name]) == []
    dumped = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in got.items()
              if k in paramfile.SCHEMA}
    path = tmp_path / 'dump.yaml'
    path.write_text(paramfile.dump_values(dumped, section='/observer'))
    lists = {n: v.type for n, v in zip(names, values) if n in paramfile.SCHEMA and
             isinstance(got[n], (list, tuple))}
    assert lists['observer.gains'] == ParameterType.PARAMETER_DOUBLE_ARRAY  # not a byte array
    assert lists['io.joint_names'] == ParameterType.PARAMETER_STRING_ARRAY
    ros.remove_node(obs)
    obs.destroy_node()  # only the fresh node answers now
    fresh = NodeProcess('observer_node', '--params-file', str(path))
    try:
        time.sleep(0.5)
        names2, values2 = _all_parameters(client, 'observer', ros)
    finally:
        out = fresh.stop()
    got2 = dict(zip(names2, (parameter_value_to_python(v) for v in values2)))
    for k, v in dumped.items():  # the empty lists of the file stay empty lists
        assert (list(got2[k]) if isinstance(got2[k], (list, tuple)) else got2[k]) == v, k
    again = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in got2.items()
             if k in paramfile.SCHEMA}
    assert paramfile.dump_values(again, section='/observer') == path.read_text()  # twice
    assert {n: v.type for n, v in zip(names2, values2) if n in lists} == lists
    assert 'Traceback' not in out
    client.destroy_node()


def test_loading_a_nodes_own_dump_changes_nothing_and_rebuilds_nothing(ros):
    """As ros2 param load does with a dump: every parameter in one SetParameters request,
    which rclpy checks one parameter at a time. The six-joint node takes every runtime one
    (rclpy itself refuses the read-only ones), and no joint rebuilds or retunes (the
    certificates are the same objects). A changed value is still applied."""
    from rcl_interfaces.srv import SetParameters
    obs = ObserverNode(parameter_overrides=overrides('six_joint_arm.yaml'))
    client = Node('test_load_client')
    for n in (obs, client):
        ros.add_node(n)
    names, values = _all_parameters(client, 'observer', ros)
    certs = {j: ch.cert for j, ch in obs.channels.items()}
    setter = client.create_client(SetParameters, '/observer/set_parameters')
    assert wait_for_service(setter, ros)
    from rcl_interfaces.msg import Parameter as ParameterMsg
    request = SetParameters.Request(parameters=[
        ParameterMsg(name=n, value=v) for n, v in zip(names, values) if n != 'use_sim_time'])
    results = call(setter, request, ros).results
    assert len(results) == len(request.parameters)
    refused = [r.reason for r in results if not r.successful]
    # rclpy refuses read-only parameters before any node code runs (as for every node)
    assert all(r.startswith('Trying to set a read-only parameter') for r in refused), refused
    assert sum(r.successful for r in results) > 100  # the runtime ones of six joints
    assert all(ch.cert is certs[j] for j, ch in obs.channels.items())
    name = 'elbow_joint.observer.disturbance_torque'
    old = obs.get_parameter(name).value
    assert obs.set_parameters([Parameter(name, value=2 * old)])[0].successful
    assert obs.get_parameter(name).value == 2 * old
    client.destroy_node()
    obs.destroy_node()


def test_the_simulator_applies_motor_changes_at_runtime_and_refuses_read_only_ones(ros):
    """A rotor 100 x heavier accelerates 100 x more slowly: true_state shows the change
    (against the same simulation in the core without it)."""
    from dcmotor_observer.params.config import build
    from dcmotor_observer.sim.simulation import PlantSimulator
    changes = dict(simulator__voltage__profile='constant', simulator__voltage__offset=12.0,
                   simulator__initial_velocity=0.0, simulator__wait_for_subscriber=False,
                   simulator__wait_for_truth_subscriber=True)
    sim = SimulatorNode(parameter_overrides=overrides('ctms_pm_motor.yaml', **changes))
    truth = {}  # sample index (from the stamp) -> true velocity
    lis = Node('test_truth')

    def on_truth(m):
        # 1 ms samples
        truth[round((stamp_ns(m.header.stamp) - sim._origin_ns) / 1e6)] = m.velocity[0]
    lis.create_subscription(JointState, 'true_state', on_truth, SENSOR_QOS)
    for n in (sim, lis):
        ros.add_node(n)
    assert spin_until(ros, lambda: len(truth) > 100, 20.0)
    r = sim.set_parameters([Parameter('motor.inertia', value=1.0)])[0]
    assert r.successful, r.reason
    # the plant changes at the simulator's next sample; on a loaded machine the listener
    # is behind it, so the change is found by the stamps, not by how many arrived
    k0 = sim._k
    assert spin_until(ros, lambda: max(truth) > k0 + 200, 20.0)
    cfg = build(paramfile.load(CTMS) | {k.replace('__', '.'): v for k, v in changes.items()},
                observer=False)
    sc = cfg.scenario()
    rep = PlantSimulator(sc.plant, sc.x0, sc.inputs, sc.load, drive=sc.drive)
    same = [rep.x[-1]] + [rep.step(k / 1000.0)[-1] for k in range(1, k0 + 200)]
    before = [k for k in sorted(truth) if k < k0]
    assert len(before) > 100
    assert np.allclose([truth[k] for k in before], [same[k] for k in before], rtol=1e-9,
                       atol=1e-12)
    pairs = [k for k in range(k0 + 1, k0 + 199) if k in truth and k - 1 in truth]
    assert len(pairs) > 100, len(pairs)  # the listener is best effort: most arrive
    slow = np.array([abs(truth[k] - truth[k - 1]) for k in pairs])
    fast = np.array([abs(same[k] - same[k - 1]) for k in pairs])
    assert np.max(slow / fast) < 0.05  # J: 0.01 -> 1 kg*m^2
    r = sim.set_parameters([Parameter('simulator.rate', value=10.0)])[0]
    assert not r.successful and 'read-only' in r.reason
    r = sim.set_parameters([Parameter('motor.inertia', value=-1.0)])[0]
    assert not r.successful and 'motor.inertia' in r.reason
    for n in (sim, lis):
        n.destroy_node()


def test_a_misspelt_parameter_in_the_file_is_warned_with_the_closest_name(ros, tmp_path):
    path = tmp_path / 'typo.yaml'
    path.write_text(open(CTMS).read().replace('viscous_friction', 'viscous_fricton'))
    p = NodeProcess('observer_node', '--params-file', str(path))
    time.sleep(3.0)
    out = p.stop()
    assert 'motor.viscous_fricton: unknown parameter, ignored; did you mean ' \
           'motor.viscous_friction?' in out, out


def test_only_the_estimates_a_model_has_are_advertised(ros):
    ctms = ObserverNode(parameter_overrides=overrides('ctms_pm_motor.yaml'))
    topics = {name for name, _ in ctms.get_publisher_names_and_types_by_node(
        'observer', '/')}
    ros.add_node(ctms)
    spin_until(ros, lambda: False, 0.5)
    topics = {name for name, _ in ctms.get_publisher_names_and_types_by_node('observer', '/')}
    assert '/estimate/armature_current' in topics
    assert '/estimate/field_current' not in topics and '/estimate/load_torque' not in topics
    ctms.destroy_node()


def test_the_player_exits_0_once_the_bag_is_played(ros, tmp_path):
    from dcmotor_observer.commands.record import record
    bag = str(tmp_path / 'bag')
    record(CTMS, 0.3, bag)
    p = NodeProcess('player_node', '-p', f'player.bag:={bag}',
                    '-p', 'player.wait_for_subscriber:=false')
    try:
        p.proc.wait(timeout=30)
    finally:
        out = p.stop()
    assert p.proc.returncode == 0 and 'played' in out and 'Traceback' not in out, out


def test_a_player_waiting_for_a_subscriber_says_so(ros, tmp_path):
    from dcmotor_observer.commands.record import record
    bag = str(tmp_path / 'bag')
    record(CTMS, 0.2, bag)
    p = NodeProcess('player_node', '-p', f'player.bag:={bag}')
    time.sleep(3.0)
    out = p.stop()
    assert 'waiting for a subscriber' in out and p.proc.returncode == 0, out


def test_the_demo_of_the_sensorless_field_motor_matches_every_estimate(ros, tmp_path):
    """It failed always: its Float64 trigger was stamped by the node clock. Now the
    armature current comes stamped in the JointState's effort. --out from the caller."""
    import subprocess
    import sys
    old = tmp_path / 'out' / 'demo.png'
    old.parent.mkdir()
    old.write_bytes(b'stale')
    p = subprocess.run([sys.executable, '-m', 'dcmotor_observer.entry', 'demo', '--config',
                        'field_modelica', '--duration', '1.0', '--out', 'out'],
                       cwd=tmp_path, capture_output=True, text=True, timeout=240,
                       env=dict(os.environ))
    assert p.returncode == 0, p.stdout + p.stderr
    lines = dict((k.strip(), v) for k, v in (ln.split(': ', 1) for ln in p.stdout.splitlines()
                                             if ': ' in ln))
    assert int(lines['samples_estimated'].strip()) >= 990
    assert (tmp_path / 'out' / 'demo.png').read_bytes()[:4] == b'\x89PNG'


def test_replay_without_a_config_says_which_it_used_and_warns_when_it_does_not_fit(
        tmp_path):
    """A CTMS bag without a stored parameter file: replay without --config refuses, saying
    why and what to give; replayed with the series motor's file, the summary names the
    file and the monitor says the model does not fit."""
    from dcmotor_observer.commands.record import record
    from dcmotor_observer.commands.replay import replay
    from dcmotor_observer.io.bag import BagReader, BagWriter
    bag = str(tmp_path / 'ctms')
    record(CTMS, 2.0, bag)
    bare = str(tmp_path / 'bare')  # the same messages, no parameter file stored
    with BagWriter(bare) as w:
        for m in BagReader(bag).messages():
            w.write_raw(m.topic, m.msgtype, m.data, m.log_time)
    with pytest.raises(ValueError, match='the bag stores no parameter file .* --config'):
        replay(bare, str(tmp_path / 'o1'), plots=False, progress=False)
    s = replay(bare, str(tmp_path / 'o2'), config_path('series_chiasson_mehta.yaml'),
               plots=False, progress=False)
    assert s['config'].endswith('series_chiasson_mehta.yaml')
    assert any('does not fit the measurements' in w for w in s['warnings']), s['warnings']


def test_a_replay_that_skipped_or_missed_many_samples_warns(tmp_path):
    """Half the joint_states stamped back (skipped as backwards_stamp) and one in ten of the
    rest lost: the summary counts both and warns; the clean bag warns of neither."""
    from dcmotor_observer.commands.record import record
    from dcmotor_observer.commands.replay import replay
    from dcmotor_observer.io.bag import BagReader, BagWriter
    from dcmotor_observer.io.cdr import JointStateReader, JointStateWriter
    bag = str(tmp_path / 'servo')
    record(config_path('small_servo.yaml'), 2.0, bag)
    clean = replay(bag, str(tmp_path / 'o1'), plots=False, progress=False)
    assert not [w for w in clean['warnings'] if 'skipped' in w or 'missing by' in w], \
        clean['warnings']
    assert clean['samples_missing_by_stamps'] == 0
    hostile = str(tmp_path / 'hostile')
    reader, k = JointStateReader(), 0
    with BagWriter(hostile, BagReader(bag).report.custom_data) as w:
        for m in BagReader(bag).messages():
            if m.topic.endswith('joint_states'):
                k += 1
                ns, names, *arrays = reader.read(m.data)
                if k % 2:
                    data = JointStateWriter(names, *map(len, arrays)).write(ns - 2_000_000,
                                                                            *arrays)
                    w.write_raw(m.topic, m.msgtype, data, m.log_time)
                elif k % 20:  # one in ten of the others never arrives
                    w.write_raw(m.topic, m.msgtype, m.data, m.log_time)
                continue
            w.write_raw(m.topic, m.msgtype, m.data, m.log_time)
    s = replay(hostile, str(tmp_path / 'o2'), plots=False, progress=False)
    assert s['skipped'].get('backwards_stamp', 0) > 0.3 * k
    assert s['samples_missing_by_stamps'] > 0.03 * k
    text = ' '.join(s['warnings'])
    assert 'of the samples were skipped (backwards_stamp' in text, s['warnings']
    assert 'missing by the stamps' in text, s['warnings']
