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

"""Hostile recordings through every verb that reads a bag: replay and identify.

A short servo bag is damaged as real recordings are (NaNs, lost samples and a silence,
stamps that jitter beyond the period, positions wrapped at +-pi, a current of the
reverse sign, a dead current sensor, a file that is not MCAP, an empty one, one cut
short). Every verb either succeeds with a sane result or fails with ``error:`` and exit
status 2: never a traceback, never an absurd value written with exit 0.
"""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
import yaml

from conftest import config_path, ROOT
from dcmotor_observer.io.bag import BagReader, BagWriter
from dcmotor_observer.io.cdr import float64_message, float64_value, JointStateReader, \
    JointStateWriter

SECONDS = 6.0
CASES = ('clean', 'nan', 'lost', 'jitter', 'wrapped', 'reversed', 'dead', 'text', 'empty',
         'cut', 'sqlite3', 'bare')  # bare: the stored parameter file dropped (a convert)


def _damage(src: str, dst: str, case: str) -> None:
    rng = np.random.default_rng(11)
    if case in ('text', 'empty', 'cut'):
        mcap = next(os.path.join(src, f) for f in os.listdir(src) if f.endswith('.mcap'))
        with open(mcap, 'rb') as f:
            data = f.read()
        with open(dst + '.mcap', 'wb') as f:
            f.write({'text': b'this is not a bag\n', 'empty': b'', 'cut': data[:3000]}[case])
        return
    if case == 'sqlite3':
        _as_sqlite3(src, dst)
        return
    reader, first = JointStateReader(), []
    bag = BagReader(src)
    with BagWriter(dst, {} if case == 'bare' else bag.report.custom_data) as w:
        for m in BagReader(src).messages():
            data = m.data
            if m.topic == '/armature_current':
                v = float64_value(data)
                v = {'nan': math.nan if rng.random() < 0.02 else v, 'reversed': -v,
                     'dead': 0.0}.get(case, v)
                data = float64_message(v)
            elif m.topic == '/joint_states':
                ns, names, pos, vel, eff = reader.read(data)
                first = first or [ns]
                pos = list(pos)
                if case == 'nan' and rng.random() < 0.05:
                    pos[0] = math.nan
                if case == 'lost' and (rng.random() < 0.1 or 2e9 < ns - first[0] < 3e9):
                    continue
                if case == 'jitter':
                    ns += int(rng.uniform(-3e6, 3e6))
                if case == 'wrapped':
                    pos[0] = (pos[0] + math.pi) % (2 * math.pi) - math.pi
                data = JointStateWriter(names, len(pos), len(vel), len(eff)).write(
                    ns, pos, vel, eff)
            w.write_raw(m.topic, m.msgtype, data, m.log_time)


def _as_sqlite3(src: str, dst: str) -> None:
    """Write a bag's messages and stored parameter file into a sqlite3 bag (rosbags)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    ours = BagReader(src)
    with Writer(dst, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        for k, v in ours.report.custom_data.items():
            w.set_custom_data(k, v)
        conns = {}
        for m in ours.messages():
            if m.topic not in conns:
                conns[m.topic] = w.add_connection(m.topic, m.msgtype, typestore=ts)
            w.write(conns[m.topic], m.log_time, bytes(m.data))


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    from dcmotor_observer.commands.record import record
    root = tmp_path_factory.mktemp('hostile')
    clean = str(root / 'clean')
    record(config_path('small_servo.yaml'), SECONDS, clean)
    out = {'clean': clean}
    for case in CASES[1:]:
        out[case] = str(root / case)
        _damage(clean, out[case], case)
        if case in ('text', 'empty', 'cut'):
            out[case] += '.mcap'
    return out


def _run(*args):
    return subprocess.run([sys.executable, '-m', 'dcmotor_observer', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.parametrize('case', CASES)
def test_every_verb_on_a_hostile_recording_succeeds_sanely_or_says_why(bags, case, tmp_path):
    true_j = yaml.safe_load(open(config_path('small_servo.yaml')))['/**']['ros__parameters'][
        'motor']['inertia']
    p = _run('identify', bags[case], '--config', 'small_servo', '--out',
             str(tmp_path / 'id.yaml'))
    assert 'Traceback' not in p.stderr, p.stderr
    if p.returncode == 0:
        written = yaml.safe_load(open(tmp_path / 'id.yaml'))
        j = next(iter(written.values()))['ros__parameters']['motor']['inertia']
        assert 0.5 * true_j < j < 2.0 * true_j, (case, j, true_j)
    else:
        assert p.returncode == 2 and p.stderr.startswith('error:'), (case, p.stderr)
    assert (p.returncode == 0) == (case in ('clean', 'nan', 'lost', 'wrapped', 'sqlite3',
                                            'bare')), \
        (case, p.returncode, p.stderr[-300:])
    p = _run('replay', bags[case], '--out', str(tmp_path / 'replay'), '--no-plots', '--json')
    assert 'Traceback' not in p.stderr, p.stderr
    if p.returncode == 0:
        import json
        s = json.loads(p.stdout)
        rmse = s['velocity_rmse_vs_truth [rad/s]']  # None: no estimate met a true stamp
        assert s['samples_estimated'] > 0 and (rmse is None or math.isfinite(rmse)), s
        text = ' '.join(s['warnings'])
        said = {'wrapped': 'the positions wrap at +-pi', 'jitter': 'stamps step back'}
        if case in said:  # the true cause, not a wrong model or noise model
            assert said[case] in text and 'does not fit' not in text, text
            assert 'too optimistic' not in text, text
        if case in ('clean', 'sqlite3'):
            assert 'does not fit' not in text and 'skipped' not in text, text
    else:
        assert p.returncode == 2 and p.stderr.startswith('error:'), (case, p.stderr)
        assert case in ('text', 'empty', 'cut', 'bare'), (case, p.stderr)
        if case == 'bare':
            assert 'stores no parameter file' in p.stderr and '--config' in p.stderr


def test_a_block_without_a_usable_sample_is_passed_over(bags, tmp_path, monkeypatch):
    """The first half of the run has NaN positions: whole blocks of the replay have no
    usable sample; the rest is estimated and the summary warns of the share skipped."""
    from dcmotor_observer.commands import replay as replay_module
    monkeypatch.setattr(replay_module, 'BLOCK', 500)
    reader, first = JointStateReader(), []
    half = str(tmp_path / 'half')
    with BagWriter(half, BagReader(bags['clean']).report.custom_data) as w:
        for m in BagReader(bags['clean']).messages():
            data = m.data
            if m.topic == '/joint_states':
                ns, names, pos, vel, eff = reader.read(data)
                first = first or [ns]
                if ns - first[0] < SECONDS / 2 * 1e9:
                    data = JointStateWriter(names, len(pos), len(vel), len(eff)).write(
                        ns, [math.nan], vel, eff)
            w.write_raw(m.topic, m.msgtype, data, m.log_time)
    s = replay_module.replay(half, str(tmp_path / 'out'), plots=False, progress=False)
    assert 0.4 < s['samples_estimated'] / (SECONDS * 1000) < 0.6, s['samples_estimated']
    assert s['skipped']['nonfinite:position'] > 0.4 * SECONDS * 1000
    assert any('of the samples were skipped (nonfinite:position' in w for w in s['warnings'])


def test_identify_without_a_seed_warns_that_j_follows_a_guessed_torque_constant(bags, tmp_path):
    bare = str(tmp_path / 'bare')  # the clean bag without the parameter file record stores
    with BagWriter(bare) as w:
        for m in BagReader(bags['clean']).messages():
            w.write_raw(m.topic, m.msgtype, m.data, m.log_time)
    p = _run('identify', bare, '--out', str(tmp_path / 'id.yaml'))
    assert p.returncode == 0, p.stderr
    assert 'no --config and no parameter file in the bag' in p.stdout, p.stdout
    assert "probably not your motor's" in p.stdout
