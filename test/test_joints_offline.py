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

"""record, replay and identify on a many-joint bag: one JointState, current as effort."""

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from conftest import ROOT
from dcmotor_observer.commands import cli
from dcmotor_observer.commands.record import record
from dcmotor_observer.params.config import load_joints

DIFF = os.path.join(ROOT, 'config', 'diff_drive.yaml')
JOINTS = ('left_wheel_joint', 'right_wheel_joint')


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    out = str(tmp_path_factory.mktemp('joints') / 'base')
    s = record(DIFF, 6.0, out, start_ns=10 ** 18)
    assert s['joints'] == list(JOINTS)
    return out


def _csv(path):
    with open(path, newline='') as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def test_record_writes_one_joint_state_with_every_joint_and_effort(bag):
    with AnyReader([Path(bag)]) as r:
        topics = {c.topic for c in r.connections}
        assert '/joint_states' in topics and '/true_state' in topics
        assert not any(t.endswith('/armature_current') and 'true' not in t for t in topics)
        conn = [c for c in r.connections if c.topic == '/joint_states']
        msgs = [r.deserialize(raw, c.msgtype) for c, _, raw in r.messages(connections=conn)]
    assert len(msgs) == 6001
    assert all(list(m.name) == list(JOINTS) for m in msgs)
    assert all(len(m.position) == 2 and len(m.effort) == 2 for m in msgs)
    effort = np.array([m.effort for m in msgs])
    assert 0.2 < np.std(effort[:, 0]) < 5.0  # a current [A], noisy
    assert not np.array_equal(effort[:, 0], effort[:, 1])  # each joint its own noise


def test_replay_runs_every_joint_into_its_folder_against_its_own_truth(bag, tmp_path, capsys):
    out = str(tmp_path / 'all')
    assert cli.main(['replay', bag, '--out', out, '--no-plots', '--no-progress']) == 0
    table = capsys.readouterr().out
    assert '2 of 2 replays' in table
    for joint in JOINTS:
        s = json.load(open(os.path.join(out, joint, 'summary.json')))
        assert s['status'] == 'ok' and s['joint'] == joint
        assert s['samples_estimated'] == 6001 and sum(s['skipped'].values()) == 0
        rmse, predicted = s['velocity_rmse_vs_truth [rad/s]'], \
            s['predicted_velocity_noise_std [rad/s]']
        assert rmse < 2.0 * predicted, (joint, rmse, predicted)
    # the truth is each joint's own: the right wheel runs 5 rad/s faster on average
    left = _csv(os.path.join(out, 'left_wheel_joint', 'replay.csv'))
    right = _csv(os.path.join(out, 'right_wheel_joint', 'replay.csv'))
    assert abs(np.mean(right['omega_true']) - np.mean(left['omega_true']) - 5.0) < 0.5
    # one joint alone gives the same file, byte for byte
    one = str(tmp_path / 'one')
    assert cli.main(['replay', bag, '--out', one, '--joint', 'right_wheel_joint',
                     '--no-plots', '--no-progress']) == 0
    assert open(os.path.join(one, 'replay.csv'), 'rb').read() == \
        open(os.path.join(out, 'right_wheel_joint', 'replay.csv'), 'rb').read()


def test_replay_names_a_joint_the_file_does_not_have(bag, tmp_path, capsys):
    code = cli.main(['replay', bag, '--out', str(tmp_path / 'x'), '--joint', 'wheel_3',
                     '--no-plots', '--no-progress'])
    err = capsys.readouterr()
    assert code == 2
    assert "'wheel_3' is not a joint of this file" in err.out + err.err
    assert 'left_wheel_joint, right_wheel_joint' in err.out + err.err


def test_identify_writes_a_many_joint_file_the_node_loads(bag, tmp_path, capsys):
    out = str(tmp_path / 'base.yaml')
    assert cli.main(['identify', bag, '--out', out]) == 0
    text = capsys.readouterr().out
    assert 'left_wheel_joint: K/J' in text and 'right_wheel_joint: K/J' in text
    cfgs = load_joints(out)
    assert list(cfgs) == list(JOINTS)
    true_kj = {'left_wheel_joint': 0.039 / 1.0e-4, 'right_wheel_joint': 0.039 / 1.1e-4}
    for joint, cfg in cfgs.items():
        assert cfg.design.certificate().contracting
        assert cfg['observer.tuning'] == 'auto' and cfg['observer.estimate_load']
        m = cfg.motor
        kj = m.K / m.J
        assert abs(kj / true_kj[joint] - 1.0) < 0.3, (joint, kj)
        assert 0.5 < m.Fc_pos / 0.035 < 3.0  # + the load it sees
    assert cfgs['left_wheel_joint'].motor.J != cfgs['right_wheel_joint'].motor.J
    # the written file has per-joint sections and replays the bag
    assert 'left_wheel_joint:' in open(out).read()
    rep = str(tmp_path / 'rep')
    assert cli.main(['replay', bag, '--config', out, '--out', rep, '--no-plots',
                     '--no-progress']) == 0
    for joint in JOINTS:
        s = json.load(open(os.path.join(rep, joint, 'summary.json')))
        assert s['status'] == 'ok' and s['samples_estimated'] == 6001
