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

"""Bags: rosbag2-compatible writing (cross-checked with rosbags), replay, damaged bags."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import config_path, ROOT
from dcmotor_observer.commands.record import record
from dcmotor_observer.commands.replay import replay
from dcmotor_observer.io.bag import BagReader, BagWriter, joint_state
from dcmotor_observer.params.config import load_config
from dcmotor_observer.sim.simulation import run_plant

CTMS = config_path('ctms_pm_motor.yaml')
START = 1_700_000_000_000_000_000


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    """A 1.5 s recording of the CTMS simulator."""
    out = str(tmp_path_factory.mktemp('bags') / 'ctms')
    record(CTMS, 1.5, out, start_ns=START)
    return out


def _replay_csv(out):
    import csv
    with open(os.path.join(out, 'replay.csv')) as f:  # stamps as exact integers
        return {int(r['stamp_ns']): float(r['omega_hat']) for r in csv.DictReader(f)}


def test_recorded_bag_reads_back_identically_with_rosbags(bag):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import get_typestore, Stores
    cfg = load_config(CTMS, 'simulator')
    run = run_plant(cfg.scenario(), 1.5, 1e-3)
    from pathlib import Path
    got = {}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
        qos = {c.topic: c.ext.offered_qos_profiles for c in r.connections}
        for c, t, raw in r.messages():
            m = r.deserialize(raw, c.msgtype)
            got.setdefault(c.topic, []).append((t, m))
    assert all(q and q[0].depth == 1000 for q in qos.values())
    stamps = [m.header.stamp.sec * 10 ** 9 + m.header.stamp.nanosec
              for _, m in got['/joint_states']]
    assert stamps == [START + int(round(tk * 1e9)) for tk in run.t]
    assert [t for t, _ in got['/joint_states']] == stamps  # log time = stamp
    assert np.array_equal([m.position[0] for _, m in got['/joint_states']],
                          run.measured['position'])
    assert np.array_equal([m.data for _, m in got['/armature_current']],
                          run.measured['armature_current'])
    assert np.array_equal([m.velocity[0] for _, m in got['/true_state']],
                          run.true['velocity'])
    meta = open(os.path.join(bag, 'metadata.yaml')).read()
    assert 'offered_qos_profiles' in meta and 'version: 9' in meta and '&id' not in meta


def test_replay_of_a_bag_written_by_rosbags_equals_our_own(bag, tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    Float64 = ts.types['std_msgs/msg/Float64']
    JointState = ts.types['sensor_msgs/msg/JointState']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    ours = BagReader(bag)
    other = tmp_path / 'by_rosbags'
    with Writer(other, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}
        for m in ours.messages(['/armature_voltage', '/armature_current', '/joint_states']):
            if m.topic not in conns:
                conns[m.topic] = w.add_connection(m.topic, m.msgtype, typestore=ts)
            d = m.decode()
            if m.msgtype.endswith('Float64'):
                msg = Float64(data=d.data)
            else:
                msg = JointState(header=Header(stamp=Time(sec=d.header.stamp.sec,
                                                          nanosec=d.header.stamp.nanosec),
                                               frame_id=''),
                                 name=list(d.name), position=np.array(d.position),
                                 velocity=np.array([], dtype=float),
                                 effort=np.array([], dtype=float))
            w.write(conns[m.topic], m.log_time, ts.serialize_cdr(msg, m.msgtype))
    a = replay(bag, str(tmp_path / 'a'), CTMS, plots=False, progress=False)
    b = replay(str(other), str(tmp_path / 'b'), CTMS, plots=False, progress=False)
    assert a['samples_estimated'] == b['samples_estimated'] == 1501
    ea, eb = _replay_csv(str(tmp_path / 'a')), _replay_csv(str(tmp_path / 'b'))
    assert ea.keys() == eb.keys()
    assert max(abs(ea[k] - eb[k]) for k in ea) == 0.0
    assert b['velocity_rmse_vs_truth [rad/s]'] is None  # that bag has no truth
    assert b['rms_difference_vs_finite_difference [rad/s]'] > 0


def test_replay_of_a_lone_mcap_and_its_outputs(bag, tmp_path):
    mcap = next(p for p in os.listdir(bag) if p.endswith('.mcap'))
    lone = tmp_path / 'lone.mcap'
    shutil.copy(os.path.join(bag, mcap), lone)
    s = replay(str(lone), str(tmp_path / 'out'), None, plots=True, progress=False)
    assert s['config'] == 'the parameter file stored in the bag'
    assert s['samples_estimated'] == 1501
    assert s['velocity_rmse_vs_truth [rad/s]'] < 0.2
    assert (tmp_path / 'out' / 'replay.png').read_bytes()[:4] == b'\x89PNG'
    est = BagReader(str(tmp_path / 'out' / 'estimates'))
    msgs = list(est.messages(['/estimate']))
    assert len(msgs) == 1501 and est.report.types['/estimate'] == 'sensor_msgs/msg/JointState'
    assert len(msgs[-1].decode().velocity) == 1


def _damage(bag, tmp_path, how):
    dst = tmp_path / how
    shutil.copytree(bag, dst)
    f = next(dst.glob('*.mcap'))
    data = bytearray(f.read_bytes())
    if how == 'truncated':
        data = data[:int(len(data) * 0.3)]
    else:
        mid = int(len(data) * 0.3)
        data[mid:mid + 4000] = os.urandom(4000)
    f.write_bytes(bytes(data))
    return str(dst)


@pytest.mark.parametrize('how', ['truncated', 'corrupt'])
def test_damaged_bags_give_a_warning_and_what_was_readable(bag, tmp_path, how):
    s = replay(_damage(bag, tmp_path, how), str(tmp_path / 'out'), CTMS, plots=False,
               progress=False)
    assert s['warnings'] and ('damaged' in s['warnings'][0] or
                              'unreadable' in s['warnings'][0])
    assert 0 < s['samples_estimated'] < 1501


def _cli(*args):
    return subprocess.run([sys.executable, '-m', 'dcmotor_observer', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


def test_missing_topic_and_wrong_type_are_clear_errors(tmp_path):
    no_current = tmp_path / 'no_current'
    with BagWriter(str(no_current)) as w:
        for k in range(10):
            w.write('/joint_states', 'sensor_msgs/msg/JointState',
                    joint_state(START + k * 10 ** 6, 'motor_joint', [0.0]), START + k * 10 ** 6)
            w.write('/armature_voltage', 'std_msgs/msg/Float64', {'data': 1.0},
                    START + k * 10 ** 6)
    r = _cli('replay', str(no_current), '--config', CTMS, '--out', str(tmp_path / 'o'))
    assert r.returncode == 2 and "no topic 'armature_current'" in r.stderr
    assert 'Traceback' not in r.stderr
    wrong = tmp_path / 'wrong'
    with BagWriter(str(wrong)) as w:
        w.write('/joint_states', 'sensor_msgs/msg/JointState',
                joint_state(START, 'motor_joint', [0.0]), START)
        w.write('/armature_current', 'sensor_msgs/msg/JointState',
                joint_state(START, 'x', [0.0]), START)
        w.write('/armature_voltage', 'std_msgs/msg/Float64', {'data': 1.0}, START)
    r = _cli('replay', str(wrong), '--config', CTMS, '--out', str(tmp_path / 'o2'))
    assert r.returncode == 2
    assert 'topic /armature_current is sensor_msgs/msg/JointState, expected ' \
           'std_msgs/msg/Float64' in r.stderr
    r = _cli('replay', str(tmp_path / 'nothing'), '--out', str(tmp_path / 'o3'))
    assert r.returncode == 2 and 'neither a bag folder nor an .mcap file' in r.stderr


def test_unsorted_messages_are_replayed_in_log_time_order(tmp_path):
    """Real rosbag2 files are not in log-time order: replay sorts (bounded memory)."""
    path = tmp_path / 'unsorted'
    order = [0, 1, 2, 4, 3, 5, 6, 7, 8, 9]
    with BagWriter(str(path)) as w:
        for k in order:
            ns = START + k * 10 ** 6
            w.write('/armature_voltage', 'std_msgs/msg/Float64', {'data': 1.0}, ns)
            w.write('/armature_current', 'std_msgs/msg/Float64', {'data': 0.1}, ns)
            w.write('/joint_states', 'sensor_msgs/msg/JointState',
                    joint_state(ns, 'motor_joint', [0.0]), ns)
    s = replay(str(path), str(tmp_path / 'out'), CTMS, plots=False, progress=False)
    assert any('before the previous one' in w for w in s['warnings'])
    assert s['skipped'] == {}
    assert s['samples_estimated'] == 10


def test_a_sqlite3_bag_replays_as_its_mcap_twin(bag, tmp_path):
    """The recorded bag's messages (bytes, log times, the stored parameter file) written
    into a sqlite3 rosbag2 bag by rosbags: replay reads it, without --config, and gives
    the same estimates as from the MCAP bag; the report says how it was read."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    from dcmotor_observer.io.bag import CONFIG_KEY
    ts = get_typestore(Stores.ROS2_JAZZY)
    ours = BagReader(bag)
    other = tmp_path / 'as_sqlite3'
    with Writer(other, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        w.set_custom_data(CONFIG_KEY, ours.report.custom_data[CONFIG_KEY])
        conns = {}
        for m in ours.messages():
            if m.topic not in conns:
                conns[m.topic] = w.add_connection(m.topic, m.msgtype, typestore=ts)
            w.write(conns[m.topic], m.log_time, bytes(m.data))
    assert list(other.glob('*.db3'))
    reader = BagReader(str(other))
    assert reader.report.storage.startswith('sqlite3:')
    a = replay(bag, str(tmp_path / 'a'), plots=False, progress=False)
    b = replay(str(other), str(tmp_path / 'b'), plots=False, progress=False)
    assert b['config'] == 'the parameter file stored in the bag'
    assert a['samples_estimated'] == b['samples_estimated'] > 1000
    ea, eb = _replay_csv(str(tmp_path / 'a')), _replay_csv(str(tmp_path / 'b'))
    assert ea.keys() == eb.keys() and max(abs(ea[k] - eb[k]) for k in ea) == 0.0
