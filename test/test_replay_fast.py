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

"""The fast replay: equal to the per-message path, sample for sample and byte for byte.

Vectorised assembly (SampleStream.assemble) against SampleStream fed message by message;
Observer.run's filter for steady periods against its loop; the CSV formatter against
'%.10g'; replay() against the per-message replay; the fleet (parallel bags).
"""

import functools
import json
import os
import shutil
import subprocess
import sys

from hypothesis import assume, given, settings, strategies as st
import numpy as np
import pytest

from conftest import config_path, ROOT
from dcmotor_observer.estimation.stream import JOINT_TOPIC
from dcmotor_observer.io.bag import BagReader, BagWriter, ColumnBlock, joint_state, TopicColumns
from dcmotor_observer.params.config import build, load_config

FLOAT = 'std_msgs/msg/Float64'
JOINT = 'sensor_msgs/msg/JointState'
START = 1_700_000_000_000_000_000
NS = 10 ** 9

# ----------------------------------------------------------------------- 1. assembly

SETUPS = {  # config, changes: the three kinds of trigger and hold
    'position + held current and voltage': ('ctms_pm_motor.yaml', {}),
    'effort as current': ('small_servo.yaml', {'io.current_source': 'effort'}),
    'current topic triggers (sensorless field motor)':
        ('field_modelica.yaml', {'io.current_source': 'topic'}),
}


@functools.lru_cache(maxsize=None)
def _config(setup, stale, scale):
    name, changes = SETUPS[setup]
    cfg = load_config(config_path(name))
    values = dict(cfg.values, **changes)
    values['limits.stale_timeout'] = stale
    if values.get('io.current_source') == 'effort':
        values['io.effort_scale'] = scale
    return build(values)


def _stream(setup, stale, scale):
    return _config(setup, stale, scale).stream()


def _topic_map(stream):
    return {'/' + n: n for n in stream.topics}


finite = st.floats(-1e3, 1e3)
value = st.one_of(finite, finite, finite, st.floats(allow_nan=True, allow_infinity=True))
layout = st.tuples(st.sampled_from([('motor_joint',), ('other', 'motor_joint'),
                                    ('motor_joint', 'other', 'third'), ('other',), ()]),
                   st.integers(0, 3), st.integers(0, 3))
# a message: which topic (an index into the stream's topics, or the joint), the step of
# log time before it [ns] (0: a tie; near the stale timeout; long gaps), a stamp choice
message = st.tuples(st.integers(0, 5),
                    st.sampled_from([0, 1, 999, 1_000_000, 2_999_999, 3_000_000, 3_000_001,
                                     250_000_000, 2 * NS]),
                    st.sampled_from(['log', 'zero', 'other', 'negative']), value, value,
                    st.booleans())


def _messages(stream, draws, layouts, base):
    """Return the messages (topic, log time, fields) the draws describe, in merged order."""
    scalars = [t for t in stream.topics if t != JOINT_TOPIC]
    joint = '/' + JOINT_TOPIC
    out = []
    lt = base
    li = 0
    for pick, step, stamp, v1, v2, change in draws:
        lt += step
        if change:
            li = (li + 1) % len(layouts)
        if stream.trigger_topic == JOINT_TOPIC and pick >= len(scalars):
            names, n_pos, n_eff = layouts[li]
            st_ns = {'log': lt, 'zero': 0, 'other': lt - 7 * NS + 5,
                     'negative': -3 * NS - 1}[stamp]
            pos = [v1 + i for i in range(n_pos)]
            eff = [v2 - i for i in range(n_eff)]
            out.append((joint, lt, {'stamp_ns': st_ns, 'names': tuple(names),
                                    'position': pos, 'effort': eff}))
        else:
            topic = '/' + scalars[pick % len(scalars)]
            out.append((topic, lt, {'data': v1}))
    return out


def _per_message(stream, msgs, topic_map):
    samples = []
    for topic, lt, f in msgs:
        name = topic_map[topic]
        if name == JOINT_TOPIC:
            s = stream.joint_state(f['stamp_ns'], f['names'], f['position'], f['effort'], lt)
        else:
            s = stream.scalar(name, f['data'], lt)
        if s is not None:
            samples.append(s)
    return samples


def _matrix(rows, k):
    return np.array(rows, dtype=float).reshape(len(rows), k)


def _blocks(msgs, cuts):
    """Cut the messages into ColumnBlocks (a new block wherever a JointState layout changes)."""
    edges = {0, len(msgs)} | {c for c in cuts if 0 < c < len(msgs)}
    last = {}
    for i, (topic, _, f) in enumerate(msgs):
        if 'names' in f:
            key = (f['names'], len(f['position']), len(f['effort']))
            if topic in last and last[topic] != key:
                edges.add(i)
            last[topic] = key
    edges = sorted(edges)
    topics = sorted({m[0] for m in msgs})
    blocks = []
    for a, b in zip(edges[:-1], edges[1:]):
        cols = {}
        for topic in topics:
            idx = [i for i in range(a, b) if msgs[i][0] == topic]
            lt = np.array([msgs[i][1] for i in idx], dtype=np.int64)
            seq = np.array(idx, dtype=np.int64)
            fs = [msgs[i][2] for i in idx]
            if topic != '/' + JOINT_TOPIC:
                cols[topic] = TopicColumns(FLOAT, lt, seq,
                                           data=np.array([f['data'] for f in fs], dtype=float))
                continue
            if fs:
                names, n_pos, n_eff = fs[0]['names'], len(fs[0]['position']), \
                    len(fs[0]['effort'])
            else:
                names, n_pos, n_eff = None, 0, 0
            cols[topic] = TopicColumns(
                JOINT, lt, seq, stamp_ns=np.array([f['stamp_ns'] for f in fs], dtype=np.int64),
                names=names, frame_id='' if fs else None,
                position=_matrix([f['position'] for f in fs], n_pos),
                velocity=np.zeros((len(fs), 0)),
                effort=_matrix([f['effort'] for f in fs], n_eff))
        blocks.append(ColumnBlock(a, b, cols))
    return blocks


def _same(a, b) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


def _assert_assembly_equal(setup, stale, scale, base, draws, layouts, cuts):
    one = _stream(setup, stale, scale)
    many = _stream(setup, stale, scale)
    tmap = _topic_map(one)
    msgs = _messages(one, draws, layouts, base)
    want = _per_message(one, msgs, tmap)
    parts = [many.assemble(b, tmap) for b in _blocks(msgs, cuts)]
    got = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]} if parts else {}
    assert len(got.get('t', ())) == len(want)
    if want:
        assert set(got) - {'seq'} == set(want[0])
        for k in want[0]:
            col = [s[k] for s in want]
            assert _same(got[k], col), k
            if k == 'stamp_ns':
                assert got[k].tolist() == col  # exact integers
    assert many.skips == one.skips and many.period == one.period
    assert many.estimator.counts.missing == one.estimator.counts.missing  # by the stamps
    latest = one.assembler._latest
    assert many.assembler._latest.keys() == latest.keys()
    assert all(_same(many.assembler._latest[k], latest[k]) for k in latest)
    assert many.time.origin_ns == one.time.origin_ns
    assert (many.last_sample is None) == (one.last_sample is None)
    if one.last_sample is not None:
        assert set(many.last_sample) == set(one.last_sample)
        assert all(_same(many.last_sample[k], one.last_sample[k]) for k in one.last_sample)
    return want, one


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(SETUPS)), st.sampled_from([0.003, 0.5, 1e-9]),
       st.sampled_from([1.0, 2.5]), st.sampled_from([START, 0, 5 * NS + 3]),
       st.lists(message, max_size=60), st.lists(layout, min_size=1, max_size=3),
       st.lists(st.integers(0, 60), max_size=6))
def test_property_assemble_equals_the_messages_one_by_one(setup, stale, scale, base, draws,
                                                          layouts, cuts):
    """Random interleavings, gaps, ties, stale holds, missing joints, short arrays, stamps 0.

    The same samples (every signal, t and the stamp, bit for bit), the same skip counts by
    reason, and the same state carried to what comes next.
    """
    _assert_assembly_equal(setup, stale, scale, base, draws, layouts, cuts)


def test_assemble_exercises_every_skip_reason():
    """The strategies above reach each reason (so the property test is not vacuous)."""
    seen = set()
    rng = np.random.default_rng(3)
    steps = [0, 1, 1_000_000, 3_000_000, 3_000_001, 250_000_000, 2 * NS]
    for setup in sorted(SETUPS):
        for _ in range(40):
            draws = [(int(rng.integers(0, 6)), int(rng.choice(steps)),
                      str(rng.choice(['log', 'zero', 'other'])), float(rng.normal()),
                      float(rng.normal()), bool(rng.random() < 0.1)) for _ in range(60)]
            layouts = [(('motor_joint',), 1, 1), (('other',), 1, 1), (('motor_joint',), 0, 1),
                       (('motor_joint',), 1, 0)]
            _, s = _assert_assembly_equal(setup, 0.003, 2.5, START, draws, layouts,
                                          [7, 19, 33])
            seen |= {r.split(':')[0] for r in s.skips}
    assert seen >= {'missing_joint', 'short_position_array', 'short_effort_array',
                    'waiting_for', 'stale'}


def test_a_hold_exactly_at_the_stale_timeout_at_epoch_times():
    """Receive times at 1.7e9 s round to 0.24 us: the decision is the assembler's, exactly."""
    draws = []
    for k in range(200):  # holds, then triggers 3 ms +- a few ns later
        draws += [(0, 1, 'log', 0.1, 0, False), (1, 1, 'log', 1.0, 0, False),
                  (3, 2_999_990 + k % 21, 'log', 0.5, 0, False)]
    want, one = _assert_assembly_equal('position + held current and voltage', 0.003, 1.0,
                                       START, draws, [(('motor_joint',), 1, 0)], [100, 301])
    assert one.skips['stale:armature_current'] > 0 and want


# ----------------------------------------------------------------- 3. steady periods


def _loop_reference(Phi, h, x):
    out = np.empty_like(h)
    for k in range(len(h)):
        x = Phi @ x + h[k]
        out[k] = x
    return out


def _close(a, b, ref):
    return np.max(np.abs(a - b)) <= 1e-9 * max(1.0, np.max(np.abs(ref)))


@st.composite
def stable_systems(draw):
    """A stable M (n <= 5; complex modes, stiff and slow ones; near-defective), dt, inputs."""
    n = draw(st.integers(1, 5))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(['random', 'random', 'jordan', 'near_jordan', 'rotation']))
    if kind == 'random':
        A = rng.normal(size=(n, n)) * draw(st.sampled_from([1.0, 30.0, 1000.0]))
        M = A - (np.max(np.linalg.eigvals(A).real) + draw(st.floats(0.1, 50.0))) * np.eye(n)
    else:
        lam = -draw(st.floats(0.5, 200.0))
        J = lam * np.eye(n) + np.diag(np.ones(n - 1), 1)
        if kind == 'near_jordan':
            J += np.diag(rng.normal(size=n)) * draw(st.sampled_from([1e-12, 1e-9, 1e-6]))
        if kind == 'rotation' and n >= 2:
            J[0, 1], J[1, 0] = 40.0, -40.0
        S = np.eye(n) + 0.3 * rng.normal(size=(n, n))
        M = S @ J @ np.linalg.inv(S)
    dt = draw(st.sampled_from([1e-4, 1e-3, 2.5e-3, 1e-2]))
    N = draw(st.one_of(st.integers(1, 40), st.integers(32, 3000)))
    h = rng.normal(size=(N, n)) * draw(st.sampled_from([1e-3, 1.0, 1e3]))
    if draw(st.booleans()):
        h[:] = h[0]  # a constant input: the state converges (a large steady state)
    x0 = rng.normal(size=n) * draw(st.sampled_from([0.0, 1.0, 1e4]))
    return M, dt, h, x0, kind


@settings(max_examples=250, deadline=None)
@given(stable_systems())
def test_property_steady_period_recurrence_equals_the_loop(system):
    """Modal filters (lfilter per mode, complex modes too) or matrix powers, to 1e-9."""
    from scipy.linalg import expm
    from dcmotor_observer.model.observer import lti_plan, recurrence
    M, dt, h, x0, kind = system
    Phi = expm(M * dt)
    assume(np.all(np.isfinite(Phi)))
    want = _loop_reference(Phi, h, x0.copy())
    out = np.empty_like(h)
    last = recurrence(Phi[None], np.zeros(len(h), dtype=int), h, x0.copy(), out)
    assert _close(out, want, want)
    assert np.array_equal(last, out[-1])
    plan = lti_plan(Phi)
    if kind in ('jordan', 'near_jordan') and len(M) > 1:
        w, V = np.linalg.eig(Phi)
        if np.linalg.cond(V) > 1e6:  # (nearly) defective: never the modal filters
            assert plan[0] != 'modal'


def test_near_defective_phi_falls_back_and_unstable_phi_loops():
    from scipy.linalg import expm
    from dcmotor_observer.model.observer import lti_plan
    J = np.array([[-5.0, 1.0, 0.0], [0.0, -5.0, 1.0], [0.0, 0.0, -5.0 + 1e-9]])
    assert lti_plan(expm(J * 1e-3))[0] == 'powers'
    assert lti_plan(expm(np.diag([-1.0, -2.0]) * 1e-3))[0] == 'modal'
    assert lti_plan(expm(np.array([[0.0, 50.0], [-50.0, -1.0]]) * 1e-3))[0] == 'modal'
    assert lti_plan(np.array([[1.0, 0.0], [0.0, 0.5]]))[0] == 'loop'
    assert lti_plan(np.array([[np.nan, 0.0], [0.0, 0.5]]))[0] == 'loop'


@pytest.mark.parametrize('name', ['ctms_pm_motor.yaml', 'field_modelica.yaml',
                                  'small_servo.yaml', 'modelica_separately_excited.yaml',
                                  'series_chiasson_mehta.yaml', 'ctms_current_fed.yaml'])
def test_observer_run_equals_its_loop_on_the_shipped_designs(name, monkeypatch):
    """Steady 1 kHz stamps with jittered stretches and a second rate: as the loop, 1e-9."""
    from dcmotor_observer.model import observer as obs_mod
    from dcmotor_observer.sim.simulation import run_plant
    cfg = load_config(config_path(name))
    run = run_plant(cfg.scenario(), 3.0, 1e-3)
    d = cfg.design
    t = run.t.copy()
    t[1000:1100] += np.random.default_rng(1).uniform(-2e-5, 2e-5, 100)  # jitter
    t[2000:] = t[2000] + (t[2000:] - t[2000]) * 2  # then 500 Hz
    part = {k: run.measured[k] for k in d.model.signals}
    Y, U, tau = d.model.measurements(dict(part, load_torque=np.zeros(len(t))))
    fast = d.make_observer().run(t, Y, U, tau)
    monkeypatch.setattr(obs_mod, 'MIN_RUN', 10 ** 9)
    slow = d.make_observer().run(t, Y, U, tau)
    assert np.all(np.isfinite(slow))
    scale = np.max(np.abs(slow), axis=0)
    assert np.all(np.abs(fast - slow) <= 1e-9 * np.maximum(1.0, scale))


# ------------------------------------------------------------------------ 2. the CSV


def _text(rows):
    return [bytes(r[r != 0]).decode('ascii') for r in rows]


special = [0.0, -0.0, np.nan, -np.nan, np.inf, -np.inf, 1e-4, 9.99999999995e-5,
           9.9999999994999e-5, 1e-5, 1e10, 9999999999.5, 9999999999.499998, 12345678905.0,
           12345678915.0, 0.5, 2.5, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
           1e22, 1e23, 1e-13, 1e-14, 123456.78905, 0.001, 0.999, 1.0, 10.0, 100.0]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                          st.floats(-1e4, 1e4), st.floats(-1e-3, 1e-3),
                          st.integers(-10 ** 12, 10 ** 12).map(float),
                          st.sampled_from(special),
                          st.integers(0, 2 ** 64 - 1).map(
                              lambda b: float(np.array([b], dtype=np.uint64).view(float)[0]))),
                min_size=1, max_size=80))
def test_property_format_g10_is_printf_byte_for_byte(values):
    from dcmotor_observer.io.csvtext import format_g10
    assert _text(format_g10(np.array(values))) == ['%.10g' % v for v in values]


def test_format_g10_on_the_replays_columns_and_every_power_of_ten():
    from dcmotor_observer.io.csvtext import format_g10
    rng = np.random.default_rng(5)
    x = np.concatenate([np.arange(20001) * 1e-3, rng.normal(size=20000),
                        rng.normal(size=20000) * 10.0 ** rng.integers(-30, 30, 20000),
                        10.0 ** np.arange(-320, 309),
                        np.nextafter(10.0 ** np.arange(-300, 300), 0),
                        np.round(rng.normal(size=5000), 9)])
    assert _text(format_g10(x)) == ['%.10g' % v for v in x.tolist()]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-2 ** 63, 2 ** 63 - 1), min_size=1, max_size=50),
       st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=5, max_size=5))
def test_property_csv_rows_equal_the_per_row_format(stamps, row):
    from dcmotor_observer.io.csvtext import csv_rows, format_int
    assert _text(format_int(np.array(stamps, dtype=np.int64))) == [str(v) for v in stamps]
    cols = [np.full(len(stamps), v) for v in row]
    want = ''.join('%d,%.10g,%.10g,%.10g,%.10g,%.10g\n' % ((s,) + tuple(row)) for s in stamps)
    assert csv_rows(np.array(stamps, dtype=np.int64), cols) == want.encode('ascii')


# ----------------------------------------------------------------------- replay()

TIMING = ('elapsed [s]', 'samples_per_s', 'estimates_bag', 'csv', 'time [s]', 'time_shares',
          'read_path', 'warnings', 'bag')


def _messages_of(bag):
    r = BagReader(bag)
    out = {}
    for m in r.messages():
        out.setdefault(m.topic, []).append((m.log_time, bytes(m.data)))
    return out, r.report.types


def _replay_both(bag, tmp_path, config=None, block=None, read=None, monkeypatch=None):
    """Replay by both methods; assert equal outputs; return the fast summary."""
    from dcmotor_observer.commands import bagsamples, replay as rp
    if block:
        monkeypatch.setattr(rp, 'BLOCK', block)
    if read:
        monkeypatch.setattr(bagsamples, 'READ_MESSAGES', read)
    out = {}
    for method in ('messages', 'columns'):
        d = str(tmp_path / f'out_{method}')
        out[method] = rp.replay(bag, d, config, plots=False, progress=False, method=method)
    a, b = out['messages'], out['columns']
    assert {k: v for k, v in a.items() if k not in TIMING} == \
        {k: v for k, v in b.items() if k not in TIMING}
    assert [w for w in a['warnings'] if 'undecodable' not in w] == \
        [w for w in b['warnings'] if 'undecodable' not in w]
    with open(a['csv'], 'rb') as f, open(b['csv'], 'rb') as g:
        assert f.read() == g.read()  # byte-equal
    assert _messages_of(a['estimates_bag']) == _messages_of(b['estimates_bag'])
    assert set(b['time_shares']) == {'read', 'compute', 'write'}
    return b


@pytest.fixture(scope='module')
def ctms_bag(tmp_path_factory):
    from dcmotor_observer.commands.record import record
    out = str(tmp_path_factory.mktemp('fast') / 'ctms')
    record(config_path('ctms_pm_motor.yaml'), 2.0, out, start_ns=START)
    return out


@pytest.mark.parametrize('block,read', [(None, None), (97, 61), (1, 7)])
def test_replay_equals_the_per_message_replay_on_a_recording(ctms_bag, tmp_path, monkeypatch,
                                                             block, read):
    """Bit-equal estimates, byte-equal CSV, the same bag of estimates, any block sizes.

    The truth is found at every estimate (also the last of a block, whose truth message
    comes after its trigger).
    """
    s = _replay_both(ctms_bag, tmp_path, block=block, read=read, monkeypatch=monkeypatch)
    assert s['samples_estimated'] == 2001 and s['read_path'].startswith('columns (every')
    with open(s['csv']) as f:
        rows = [r.split(',') for r in f.read().splitlines()]
    assert rows[0][3] == 'omega_true' and all(r[3] != 'nan' for r in rows[1:])


@pytest.mark.parametrize('config,changes', [
    ('small_servo.yaml', ('current_source: topic', 'current_source: effort')),
    ('field_modelica.yaml', ('current_source: effort', 'current_source: topic')),
    ('field_modelica.yaml', None)])
def test_replay_equals_the_per_message_replay_for_each_trigger(tmp_path, monkeypatch, config,
                                                               changes):
    """The effort as the current; the sensorless field motor triggered by its current."""
    from dcmotor_observer.commands.record import record
    text = open(config_path(config)).read()
    if changes:
        assert changes[0] in text or 'current_source' not in text
        text = text.replace(changes[0], changes[1]) if changes[0] in text else \
            text.replace('    io:\n', f'    io:\n      {changes[1]}\n')
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    bag = str(tmp_path / 'bag')
    record(str(path), 1.2, bag, start_ns=START)
    s = _replay_both(bag, tmp_path, block=113, read=89, monkeypatch=monkeypatch)
    assert s['samples_estimated'] > 1000


def _messy_bag(path, index=True):
    """A bag with everything that goes wrong: gaps, stale currents, stamps 0, other joints,
    short arrays, duplicate and backward stamps, a time jump, late and missing truth, NaN,
    undecodable messages, unsorted log times."""
    rng = np.random.default_rng(11)
    with BagWriter(str(path), chunk_size=4096) as w:
        truth_late, prev = [], None
        for k in range(1500):
            ns = START + k * 1_000_000 + int(rng.integers(-200, 200))
            lt = ns + int(rng.integers(0, 50_000))  # received a little later
            if 700 <= k < 900:
                ns -= 2_000_500_000  # stamps jump back (a looped bag): a new estimate
            if k == 300:
                ns = prev  # a duplicate stamp
            prev = ns
            if not (400 <= k < 1150 and k % 7 == 0) and not (800 <= k < 1400):
                w.write('/armature_current', FLOAT, {'data': float(rng.normal())}, lt - 10)
            if k >= 20:  # the voltage starts late
                w.write('/armature_voltage', FLOAT, {'data': 12.0 if k % 400 < 200 else -12.0},
                        lt - 5)
            if k in (50, 51, 600):
                w.write_raw('/armature_current', FLOAT, b'\x00\x01\x02', lt - 3)
            names = ['other'] if 100 <= k < 130 else ['base', 'motor_joint']
            pos = [] if 200 <= k < 210 else [0.0, 0.01 * k + (np.nan if k == 555 else 0.0)]
            stamp = 0 if k % 97 == 0 else ns
            js = dict(joint_state(stamp, 'motor_joint', pos), name=names)
            w.write('/joint_states', JOINT, js, lt)
            if k % 13:
                truth = joint_state(ns, 'motor_joint', [0.01 * k], [float(rng.normal())], [0.0])
                if k % 5 == 0:
                    truth_late.append((truth, lt))
                else:
                    w.write('/true_state', JOINT, truth, lt + 1)
            if len(truth_late) > 2 or k == 1499:  # truth recorded two samples late
                for tr, t0 in truth_late:
                    w.write('/true_state', JOINT, tr, lt + 2)
                truth_late = []
    if not index:  # cut the summary: the file has no index, columns() goes message by message
        f = next(path.glob('*.mcap'))
        data = f.read_bytes()
        f.write_bytes(data[:int(len(data) * 0.9)])
    return str(path)


@pytest.mark.parametrize('index', [True, False])
def test_replay_equals_the_per_message_replay_on_a_messy_bag(tmp_path, monkeypatch, index):
    bag = _messy_bag(tmp_path / 'messy', index)
    s = _replay_both(bag, tmp_path, config_path('ctms_pm_motor.yaml'), block=101, read=73,
                     monkeypatch=monkeypatch)
    for reason in ('missing_joint:motor_joint', 'short_position_array',
                   'waiting_for:armature_voltage', 'stale:armature_current',
                   'undecodable:/armature_current', 'duplicate_stamp'):
        assert s['skipped'].get(reason), (reason, s['skipped'])
    assert s['events'].get('time_jump_reset')
    if index:
        assert 'message by message' in s['read_path']  # the undecodable ones
    else:
        assert 'no footer' in s['read_path'] and 'message by message' in s['read_path']
    assert s['velocity_rmse_vs_truth [rad/s]'] is not None


def test_the_benchmarks_bag_is_the_recorders(tmp_path):
    """benchmarks/replay_speed.py writes with write_columns what record() writes."""
    import replay_speed  # benchmarks/ (setup.cfg: pytest's pythonpath)
    from dcmotor_observer.commands.record import record
    for name in ('ctms_pm_motor.yaml', 'small_servo.yaml'):
        a, b = tmp_path / f'rec_{name}', tmp_path / f'cols_{name}'
        record(config_path(name), 0.3, str(a), start_ns=replay_speed.START)
        replay_speed.write_bag(config_path(name), 0.3, str(b))
        assert _messages_of(str(a)) == _messages_of(str(b))
        assert BagReader(str(a)).report.custom_data == BagReader(str(b)).report.custom_data


# ------------------------------------------------------------------------- 4. fleet


def _cli(*args):
    env = dict(os.environ, OPENBLAS_NUM_THREADS='1')
    return subprocess.run([sys.executable, '-m', 'dcmotor_observer', *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300, env=env)


def test_a_fleet_of_three_bags_one_broken_with_two_jobs(ctms_bag, tmp_path):
    """A folder of bags: a bag folder, a lone .mcap, and a broken one; --jobs 2.

    The broken bag is in the table and does not stop the others (exit status 2); each
    good bag's outputs are those of replaying it alone.
    """
    fleet = tmp_path / 'fleet'
    fleet.mkdir()
    shutil.copytree(ctms_bag, fleet / 'run_a')
    mcap = next(p for p in os.listdir(ctms_bag) if p.endswith('.mcap'))
    shutil.copy(os.path.join(ctms_bag, mcap), fleet / 'run_b.mcap')
    (fleet / 'broken.mcap').write_bytes(b'\x89MCAP0\r\n' + os.urandom(2000))
    (fleet / 'notes.txt').write_text('not a bag')
    out = tmp_path / 'out'
    r = _cli('replay', str(fleet), '--out', str(out), '--jobs', '2', '--no-plots')
    assert r.returncode == 2, r.stderr
    assert 'Traceback' not in r.stderr and 'Traceback' not in r.stdout
    lines = r.stdout.splitlines()
    rows = {ln.split('|')[1].strip(): ln for ln in lines if ln.startswith('| ')}
    assert set(rows) == {'bag', 'broken', 'run_a', 'run_b'}
    assert 'FAILED' in rows['broken'] and '| ok ' in rows['run_a'] and '| ok ' in rows['run_b']
    assert '2 of 3 bags replayed, 1 failed:' in r.stdout
    assert json.loads((out / 'broken' / 'summary.json').read_text())['status'] == 'failed'
    alone = tmp_path / 'alone'
    from dcmotor_observer.commands.replay import replay
    s = replay(ctms_bag, str(alone), plots=False, progress=False)
    for name in ('run_a', 'run_b'):
        got = json.loads((out / name / 'summary.json').read_text())
        assert got['status'] == 'ok' and got['samples_estimated'] == s['samples_estimated']
        assert (out / name / 'replay.csv').read_bytes() == (alone / 'replay.csv').read_bytes()
        assert str(s['samples_estimated']) in rows[name]


def test_several_bag_arguments_and_bad_input(ctms_bag, tmp_path):
    other = tmp_path / 'other'
    shutil.copytree(ctms_bag, other)
    out = tmp_path / 'out'
    r = _cli('replay', ctms_bag, str(other), '--out', str(out), '--no-plots', '--json')
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert [x['status'] for x in res] == ['ok', 'ok']
    assert sorted(os.listdir(out)) == ['ctms', 'other']
    for args, words in [
            ((ctms_bag, str(tmp_path / 'nothing')), "BAG '"),
            ((str(tmp_path / 'empty'),), 'holds no bag'),
            ((ctms_bag, '--jobs', '0'), '--jobs: 0'),
            ((ctms_bag, '--jobs', 'two'), '--jobs'),
            ((ctms_bag, '--out-of-range'), 'unrecognized'),
    ]:
        (tmp_path / 'empty').mkdir(exist_ok=True)
        r = _cli('replay', *args, '--out', str(tmp_path / 'o'))
        assert r.returncode == 2 and words in r.stderr, (args, r.stderr)
        assert 'Traceback' not in r.stderr
    (tmp_path / 'a_file').write_text('x')
    r = _cli('replay', ctms_bag, '--out', str(tmp_path / 'a_file'))
    assert r.returncode == 2 and '--out' in r.stderr and 'Traceback' not in r.stderr


# ------------------------------------------------------------------- 6. step_one


@pytest.mark.parametrize('name', ['ctms_pm_motor.yaml', 'field_modelica.yaml',
                                  'small_servo.yaml', 'series_chiasson_mehta.yaml',
                                  'ctms_current_fed.yaml'])
def test_step_one_at_a_steady_rate_equals_run_and_hands_over_to_it(name):
    """The fused steady step (g = 0: one product with [x, z_(k-1), z_k]) equals run() to
    rounding, also when run() continues after it and when a jittered step follows."""
    from dcmotor_observer.sim.simulation import run_plant
    cfg = load_config(config_path(name))
    d = cfg.design
    run = run_plant(cfg.scenario(), 0.6, 1e-3)
    t = run.t.copy()
    t[300] += 3e-4  # one jittered step in the middle
    part = {k: run.measured[k] for k in d.model.signals}
    Y, U, tau = d.model.measurements(dict(part, load_torque=np.zeros(len(t))))
    batch = d.make_observer().run(t, Y, U, tau)
    o = d.make_observer()
    one = [o.step_one(float(t[k]), Y[k].tolist(), U[k].tolist(), float(tau[k]))
           for k in range(400)]
    if getattr(d.system.g_columns, 'is_zero', False):
        assert o._w is None  # the fused path was taken
    rest = o.run(t[400:], Y[400:], U[400:], tau[400:])
    both = np.vstack([np.array(one), rest])
    scale = np.maximum(1.0, np.max(np.abs(batch), axis=0))
    assert np.all(np.abs(both - batch) <= 1e-10 * scale)


def test_a_run_that_overflows_is_stepped_as_the_loop_steps_it():
    from scipy.linalg import expm
    from dcmotor_observer.model.observer import recurrence
    Phi = expm(np.array([[-1.0, 5.0], [0.0, -3.0]]) * 1e-3)
    h = np.ones((200, 2))
    h[120] = [1e308, -1e308]
    h[121:] = 1e308
    out = np.empty_like(h)
    with np.errstate(all='ignore'):
        want = _loop_reference(Phi, h, np.zeros(2))
        recurrence(Phi[None], np.zeros(200, dtype=int), h, np.zeros(2), out)
    assert np.array_equal(np.isfinite(out), np.isfinite(want))
    assert np.array_equal(out[:120], want[:120]) or _close(out[:120], want[:120], want[:120])
