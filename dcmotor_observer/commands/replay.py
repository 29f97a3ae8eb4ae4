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

"""Run the observer offline over a bag: the live node's path, in blocks.

``replay BAG [--config C] --out DIR`` reads the measured topics of a bag (a folder or a
lone .mcap) and writes ``DIR/estimates`` (a bag with the topics the live node
publishes), ``DIR/replay.csv`` and ``DIR/replay.png``; the summary says which
configuration it used, what was skipped, the certificate, the disturbance bound, the
noise-predicted error, what the residual monitor found, the RMSE against the truth when
the bag has ``/true_state``, how the bag was read and the read / compute / write shares
of the time. Several bags, or a folder of bags, run in parallel: :mod:`.fleet`.

The path (``method='columns'``, the default): :meth:`BagReader.columns` reads the topics
as numpy blocks (chunks decoded in bulk; where it cannot, e.g. a file without index or
message compression, it reads message by message itself and says why: ``read_path`` in
the summary), :meth:`SampleStream.assemble` turns each block into samples (the live
node's assembly, vectorised), :meth:`Estimator.process` estimates them in blocks of
:data:`BLOCK` samples, and :class:`EstimateWriter` writes each block with
:meth:`BagWriter.write_columns` and the CSV with a vectorised formatter.

``method='messages'`` is the reference: every message decoded and fed one by one through
:meth:`SampleStream.joint_state` / :meth:`SampleStream.scalar`, every estimate written
with :meth:`BagWriter.write`, the CSV formatted per row. The two give the same samples,
skip counts, estimates (bit for bit: the same :data:`BLOCK` samples go into each
``Estimator.process`` call), the same estimates bag (read back) and a byte-equal CSV
(test_replay_fast). One difference: a message that does not decode is counted as
``undecodable:<topic>`` by both, but warned about as columns() words it.

The CSV: ``stamp_ns`` as an integer, the other columns as C's ``'%.10g'`` (10
significant digits, trailing zeros dropped, exponent form below 1e-4 and from 1e10;
``nan``, ``inf``, ``-0``), byte for byte what ``'%.10g' % x`` gives (:func:`format_g10`).

The truth (``/true_state``'s velocity, matched by stamp): an estimate takes the latest
truth message with its stamp read by the time the next block of :data:`BLOCK` samples is
complete (so a truth message recorded after its sample's trigger is found), truth older
than the block's last estimate is then forgotten; both methods do exactly this.

Pieces: :class:`ColumnSamples` and :class:`BagSamples` (topics -> blocks of samples),
:class:`EstimateWriter` (bag + CSV), :class:`ReplaySummary` (the numbers);
:func:`read_samples` gives ``identify`` the same samples as arrays. Memory stays bounded:
blocks in, blocks out (a read block of :data:`READ_MESSAGES` messages, two blocks of
estimates); the plot keeps at most :data:`PLOT_POINTS` points.
"""

import io
import math
import os
import shutil
import sys
import time
from typing import Dict, Iterator, List, Optional, Tuple

import numpy as np

from .record import CONFIG_KEY
from ..estimation.estimator import wraps
from ..estimation.report import data_causes, disturbance_report, inconsistency, losses, \
    noise_report, optimism
from ..estimation.stream import ESTIMATED_SIGNALS, JOINT_TOPIC, NS, SampleStream
from ..io.bag import BagReader, BagWriter, FLOAT64, JOINT_STATE, joint_state
from ..params import paramfile
from ..params.config import Config, config_of
from ..params.joints import is_multi, joints_of
from ..paths import config_file

BLOCK = 20000  # samples per Estimator.process call (both methods)
IDENTIFY_SIGNALS = ('t', 'position', 'armature_current', 'field_current', 'armature_voltage',
                    'field_voltage')  # what read_samples returns
READ_MESSAGES = 100_000  # messages per ColumnBlock read
PLOT_POINTS = 20000
CHUNK_BYTES = 768 * 1024  # the estimates bag's chunks: rosbag2's default size
DEFAULT_CONFIG = 'ctms_pm_motor.yaml'


def params_for(reader: BagReader, config: Optional[str], node: str
               ) -> Tuple[Dict[str, object], str]:
    """Return the parameters to run (flat, as read from the file) and where they came from.

    The --config file; else the parameter file stored in the bag; else the shipped
    default, with a warning that it is a guess.
    """
    if config is not None:
        path = config_file(config)
        return paramfile.load(path, node), path
    if CONFIG_KEY in reader.report.custom_data:
        return (paramfile.load_text(reader.report.custom_data[CONFIG_KEY], node,
                                    'the parameter file stored in the bag'),
                'the parameter file stored in the bag')
    path = config_file(DEFAULT_CONFIG)
    return paramfile.load(path, node), (f'{path} (the shipped default: the bag stores no '
                                        'parameter file and no --config was given)')


def joints_for(reader: BagReader, config: Optional[str], node: str) -> Tuple[str, ...]:
    """Return the joints of the parameters :func:`params_for` finds (io.joint_names)."""
    params, _ = params_for(reader, config, node)
    return joints_of(params) if is_multi(params) else ()


def config_for(reader: BagReader, config: Optional[str], node: str,
               joint: Optional[str] = None) -> Tuple[Config, str]:
    """Return the configuration to run (of ``joint``, for a many-joint file) and its origin."""
    params, used = params_for(reader, config, node)
    try:
        return config_of(params, joint), used
    except ValueError as e:
        raise ValueError(f'{used}: {e}') from e


def match_topics(types: Dict[str, str], stream: SampleStream,
                 joint_topic: str = '/' + JOINT_TOPIC) -> Dict[str, str]:
    """Map each bag topic the stream needs to its signal name (by its last name component).

    A joint's own topic (``/<joint>/<signal>``, a many-joint recording) comes first.
    """
    out = {}
    for name in stream.topics:
        want = joint_topic.strip('/').split('/')[-1] if name == JOINT_TOPIC else name
        cands = [t for t in types if t.strip('/').split('/')[-1] == want]
        if name == JOINT_TOPIC and joint_topic in types:
            cands = [joint_topic]
        own = [t for t in cands if t.strip('/').split('/')[-2:-1] == [stream.joint]]
        if name != JOINT_TOPIC and own:
            cands = own
        if not cands:
            if name == 'load_torque':
                continue
            raise ValueError(f'bag: no topic {want!r}, needed by this observer; the bag has '
                             f'{", ".join(sorted(types)) or "no topics"}')
        if len(cands) > 1:
            raise ValueError(f'bag: {len(cands)} topics end in {want!r} ({", ".join(cands)}); '
                             'pass --joint-topic or remap when recording')
        expected = JOINT_STATE if name == JOINT_TOPIC else FLOAT64
        if types[cands[0]] != expected:
            raise ValueError(f'bag: topic {cands[0]} is {types[cands[0]]}, expected {expected}')
        out[cands[0]] = name
    return out


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


def _truth_topic(types: Dict[str, str]) -> Optional[str]:
    """Return the bag's truth topic: the first ending in true_state (a JointState)."""
    topic = next((t for t in types if t.endswith('true_state')), None)
    return topic if topic is not None and types[topic] == JOINT_STATE else None


def _truth_index(names, joint: str) -> Optional[int]:
    """Return the joint's index in a truth message: by name, or the only joint there is."""
    names = list(names)
    if joint in names:
        return names.index(joint)
    return 0 if len(names) <= 1 else None


class _Clock:
    """Seconds spent reading (and decoding), computing, and writing."""

    def __init__(self):
        self.read = self.compute = self.write = 0.0

    def shares(self) -> Dict[str, float]:
        total = self.read + self.compute + self.write
        return {k: (getattr(self, k) / total if total > 0 else 0.0)
                for k in ('read', 'compute', 'write')}


class BagSamples:
    """The samples of a bag, assembled by a SampleStream from its messages in log-time order.

    The reference path (``replay(method='messages')``): every message decoded and fed one
    by one. ``blocks(size)`` yields lists of samples (dicts with 't', 'stamp_ns' and
    signals); ``truth`` holds the bag's true velocity by stamp (the latest message of a
    stamp; pruned by :meth:`prune`).
    """

    def __init__(self, reader: BagReader, stream: SampleStream, joint_topic: str,
                 progress=None):
        """Match the topics; the truth topic is /true_state when the bag has one."""
        self.reader, self.stream, self.progress = reader, stream, progress
        self.topic_map = match_topics(reader.report.types, stream, joint_topic)
        self.truth_topic = _truth_topic(reader.report.types)
        self.truth: Dict[int, float] = {}
        self.messages = 0

    def blocks(self, size: int = BLOCK) -> Iterator[List[dict]]:
        """Yield blocks of assembled samples."""
        topics = list(self.topic_map) + ([self.truth_topic] if self.truth_topic else [])
        pending: List[dict] = []
        stream = self.stream
        for m in self.reader.messages(topics, progress=self.progress):
            self.messages += 1
            try:
                msg = m.decode()
            except Exception as e:  # a corrupt message: counted, never fatal
                key = f'undecodable:{m.topic}'
                stream.skips[key] += 1
                if stream.skips[key] == 1:
                    self.reader.report.warnings.append(f'{m.topic}: undecodable message ({e})')
                continue
            if m.topic == self.truth_topic:
                k = _truth_index(msg.name, stream.joint)
                if k is not None and len(msg.velocity) > k:
                    self.truth[_stamp(msg)] = float(msg.velocity[k])
                continue
            name = self.topic_map[m.topic]
            if name == JOINT_TOPIC:
                sample = stream.joint_state(_stamp(msg), msg.name, msg.position, msg.effort,
                                            m.log_time)
            else:
                sample = stream.scalar(name, msg.data, m.log_time)
            if sample is not None:
                pending.append(sample)
                if len(pending) >= size:
                    yield pending
                    pending = []
        if pending:
            yield pending

    def chunks(self, size: int = BLOCK, clock: Optional[_Clock] = None
               ) -> Iterator[Dict[str, np.ndarray]]:
        """Yield :meth:`blocks` as arrays (the time taken counts as reading)."""
        it = self.blocks(size)
        while True:
            t0 = time.perf_counter()
            samples = next(it, None)
            if clock is not None:
                clock.read += time.perf_counter() - t0
            if samples is None:
                return
            yield _arrays(samples)

    def lookup(self, stamps: np.ndarray, limit: Optional[int]) -> np.ndarray:
        """Return the true velocity at each stamp (NaN where none was read yet)."""
        return np.array([self.truth.get(ns, math.nan) for ns in stamps.tolist()])

    def prune(self, last: int, limit: Optional[int]) -> None:
        """Forget the truth of stamps before ``last`` (read so far)."""
        for ns in [k for k in self.truth if k < last]:
            del self.truth[ns]

    @property
    def read_path(self) -> str:
        """Say how the bag was read."""
        return 'messages (one by one)'


class _TruthBuffer:
    """The truth read so far as arrays in merged order: seq, stamp [ns], velocity [rad/s].

    :meth:`lookup` and :meth:`prune` see only the messages before ``limit`` (a seq): what
    the per-message path had read at that point, so both find the same truth.
    """

    def __init__(self, joint: str):
        self.joint = joint
        self.seq = np.zeros(0, dtype=np.int64)
        self.stamp = np.zeros(0, dtype=np.int64)
        self.velocity = np.zeros(0)

    def add(self, cols) -> None:
        """Append a ColumnBlock's truth topic (the joint's velocity)."""
        if cols is None or not len(cols):
            return
        k = _truth_index(cols.names or (), self.joint)
        if k is None or cols.velocity.shape[1] <= k:
            return
        self.seq = np.concatenate([self.seq, np.asarray(cols.seq, dtype=np.int64)])
        self.stamp = np.concatenate([self.stamp, np.asarray(cols.stamp_ns, dtype=np.int64)])
        self.velocity = np.concatenate([self.velocity, cols.velocity[:, k].astype(float)])

    def _seen(self, limit: Optional[int]) -> int:
        return len(self.seq) if limit is None else int(np.searchsorted(self.seq, limit))

    def lookup(self, stamps: np.ndarray, limit: Optional[int]) -> np.ndarray:
        """Return, per stamp, the velocity of the latest truth message of it before limit."""
        out = np.full(len(stamps), math.nan)
        k = self._seen(limit)
        if not k or not len(stamps):
            return out
        st = self.stamp[:k]
        order = np.lexsort((self.seq[:k], st))  # by stamp, then merged order
        st_sorted = st[order]
        last = np.flatnonzero(np.r_[st_sorted[1:] != st_sorted[:-1], True])
        keys, vals = st_sorted[last], self.velocity[:k][order][last]
        pos = np.minimum(np.searchsorted(keys, stamps), len(keys) - 1)
        hit = keys[pos] == stamps
        out[hit] = vals[pos[hit]]
        return out

    def prune(self, last: int, limit: Optional[int]) -> None:
        """Forget the truth messages before limit whose stamp is before ``last``."""
        k = self._seen(limit)
        keep = np.ones(len(self.seq), dtype=bool)
        keep[:k] = self.stamp[:k] >= last
        if not keep.all():
            self.seq, self.stamp = self.seq[keep], self.stamp[keep]
            self.velocity = self.velocity[keep]


class ColumnSamples:
    """The samples of a bag from :meth:`BagReader.columns` blocks and SampleStream.assemble.

    ``chunks(size)`` yields the same samples as :meth:`BagSamples.blocks` (as arrays, with
    the trigger's ``seq``), in blocks of exactly ``size`` (the last may be shorter);
    ``truth`` the bag's true velocity (:class:`_TruthBuffer`).
    """

    def __init__(self, reader: BagReader, stream: SampleStream, joint_topic: str,
                 progress=None, read_messages: Optional[int] = None):
        """Match the topics; the truth topic is /true_state when the bag has one."""
        self.reader, self.stream, self.progress = reader, stream, progress
        self.topic_map = match_topics(reader.report.types, stream, joint_topic)
        self.truth_topic = _truth_topic(reader.report.types)
        self.truth = _TruthBuffer(stream.joint)
        self.read_messages = read_messages or READ_MESSAGES
        self.messages = 0

    def chunks(self, size: int = BLOCK, clock: Optional[_Clock] = None
               ) -> Iterator[Dict[str, np.ndarray]]:
        """Yield blocks of ``size`` assembled samples as arrays."""
        clock = clock or _Clock()
        types = self.reader.report.types
        topics = {t: types[t] for t in self.topic_map}
        if self.truth_topic:
            topics[self.truth_topic] = JOINT_STATE
        rep = self.reader.report
        bad0 = sum(rep.undecodable.get(t, 0) for t in topics)
        it = self.reader.columns(topics, self.read_messages, self.progress)
        parts: List[Dict[str, np.ndarray]] = []
        count = 0
        while True:
            t0 = time.perf_counter()
            block = next(it, None)
            t1 = time.perf_counter()
            clock.read += t1 - t0
            if block is None:
                break
            self.messages += len(block)
            got = self.stream.assemble(block, self.topic_map)
            if self.truth_topic:
                self.truth.add(block.topics.get(self.truth_topic))
            if len(got['t']):
                parts.append(got)
                count += len(got['t'])
            clock.compute += time.perf_counter() - t1
            while count >= size:
                t2 = time.perf_counter()
                chunk, parts = _split(parts, size)
                count -= size
                clock.compute += time.perf_counter() - t2
                yield chunk
        for t in topics:  # what columns() left out, counted as the per-message path does
            n = rep.undecodable.get(t, 0)
            if n:
                self.stream.skips[f'undecodable:{t}'] += n
                self.stream.period[f'undecodable:{t}'] += n
        self.messages += sum(rep.undecodable.get(t, 0) for t in topics) - bad0
        if count:
            yield _split(parts, count)[0]

    def lookup(self, stamps: np.ndarray, limit: Optional[int]) -> np.ndarray:
        """Return the true velocity at each stamp (see :class:`_TruthBuffer`)."""
        return self.truth.lookup(stamps, limit)

    def prune(self, last: int, limit: Optional[int]) -> None:
        """Forget the truth before ``last`` read before limit."""
        self.truth.prune(last, limit)

    @property
    def read_path(self) -> str:
        """Say how the bag was read: in bulk, or where columns() fell back and why."""
        rep = self.reader.report
        if rep.fast_path is None or rep.fast_path:
            return 'columns (every message decoded in bulk)'
        return 'columns, partly message by message: ' + '; '.join(rep.fallbacks)


def _split(parts: List[Dict[str, np.ndarray]], size: int):
    """Return the first ``size`` samples of a list of sample blocks, and the rest."""
    whole = parts[0] if len(parts) == 1 else \
        {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    head = {k: v[:size] for k, v in whole.items()}
    rest = {k: v[size:] for k, v in whole.items()}
    return head, ([rest] if len(rest['t']) else [])


def _arrays(samples: List[dict]) -> Dict[str, np.ndarray]:
    keys = [k for k in samples[0] if k != 'stamp_ns']
    out = {k: np.array([s[k] for s in samples], dtype=float) for k in keys}
    out['stamp_ns'] = np.array([s['stamp_ns'] for s in samples], dtype=np.int64)
    return out


def read_samples(bag: str, config: Optional[str] = None, node: str = 'observer',
                 joint_topic: str = '/' + JOINT_TOPIC, observer_model: Optional[str] = None,
                 joint: Optional[str] = None
                 ) -> Tuple[Dict[str, np.ndarray], BagReader, Config, str]:
    """Return a bag's samples as arrays (as the live node would assemble them), for identify.

    ``observer_model`` overrides the configuration's observer.model, so that the topics
    read are those that model needs (identify reads the voltage if the bag has it).
    """
    reader = BagReader(bag)
    reader.topics()
    cfg, used = config_for(reader, config, node, joint)
    if observer_model is not None and observer_model != cfg['observer.model']:
        from ..params.config import build
        values = dict(cfg.values)
        values.update({'observer.model': observer_model, 'observer.tuning': 'paper',
                       'observer.gains': [], 'observer.gain_matrix': [],
                       'observer.estimate_load': False, 'observer.certificate_norm':
                       'spectral'})
        cfg = build(values)
    src = ColumnSamples(reader, cfg.stream(), joint_topic)
    # only what identify fits (not the stamps in ns, the order, the optional load): the
    # memory of a long recording is these arrays, twice while they are joined
    parts = [{k: v for k, v in p.items() if k in IDENTIFY_SIGNALS} for p in src.chunks(BLOCK)]
    if not parts:
        raise ValueError(f'bag: no usable sample in {bag} (read {src.messages} messages; '
                         f'skipped: {dict(src.stream.counts) or "none"}; '
                         f'{"; ".join(reader.report.warnings) or "no warnings"})')
    rows = {}
    for k in list(parts[0]):  # one signal at a time, its blocks freed as it is joined
        rows[k] = np.concatenate([p.pop(k) for p in parts])
    return rows, reader, cfg, used


# ------------------------------------------------------------------------- the CSV

_PAD = 0  # a byte that no formatted number holds: removed when the rows are joined
_P10 = 10.0 ** np.arange(23)  # exact in float64
_I10 = 10 ** np.arange(19, dtype=np.int64)


def _ascii_words(count: int, digits: int) -> np.ndarray:
    """Return uint32 words holding the ASCII digits of 0..count-1 (zero-padded, in order)."""
    v = np.arange(count)
    b = np.zeros((count, 4), dtype=np.uint8)
    for i in range(digits):
        b[:, i] = v // 10 ** (digits - 1 - i) % 10 + 48
    return b.view(np.uint32).reshape(-1)


def _trailing_zeros(count: int, digits: int) -> np.ndarray:
    v = np.arange(count)
    tz = np.zeros(count, dtype=np.int64)
    for j in range(1, digits + 1):
        tz += v % 10 ** j == 0
    return tz


_W4, _W2 = _ascii_words(10_000, 4), _ascii_words(100, 2)
_TZ4, _TZ2 = _trailing_zeros(10_000, 4), _trailing_zeros(100, 2)
_WORDS = 10  # uint32 words per formatted float (40 bytes, most of them 0)


def _byte(value: int, at: int) -> int:
    return value << (8 * at)


def _g10_tables():
    """Return, per layout key, the digit masks and constant words of format_g10's layout.

    A number's words: 0 [separator slot, sign, '0' of 0.xxx]; 1-3 the digits 0-3, 4-7,
    8-9 as integer part; 4 ['.', up to 3 zeros of 0.000xxx]; 5-7 the same digits as the
    fraction; 8-9 the exponent (e+dd, e-ddd). The masks keep, per key, the integer digits
    and the fraction digits (trailing zeros dropped). Keys: (e + 4) * 10 + s - 1 for
    fixed notation (exponent e in -4..9, s significant digits), 140 + s - 1 exponent
    notation.
    """
    masks = np.zeros((150, 6, 4), dtype=np.uint8)
    const0 = np.zeros(150, dtype=np.uint32)
    const4 = np.zeros(150, dtype=np.uint32)
    for key in range(150):
        s = key % 10 + 1
        if key < 140:
            e = key // 10 - 4
            whole = range(e + 1) if e >= 0 else ()
            frac = range(max(e + 1, 0), s)
            dot = e < 0 or s > e + 1
            if e < 0:
                const0[key] = _byte(ord('0'), 2)
                const4[key] = sum(_byte(ord('0'), 1 + i) for i in range(-e - 1))
        else:
            whole, frac, dot = range(1), range(1, s), s > 1
        for j in whole:
            masks[key, j // 4, j % 4] = 0xFF
        for j in frac:
            masks[key, 3 + j // 4, j % 4] = 0xFF
        if dot:
            const4[key] |= ord('.')
    return masks.view(np.uint32).reshape(150, 6), const0, const4


_MASKS, _CONST0, _CONST4 = _g10_tables()


def _int_masks() -> np.ndarray:
    """Return, per number of digits 1..20, the masks of 5 words of 4 digits (no leading 0s)."""
    m = np.zeros((21, 5, 4), dtype=np.uint8)
    for width in range(1, 21):
        for j in range(20 - width, 20):
            m[width, j // 4, j % 4] = 0xFF
    return m.view(np.uint32).reshape(21, 5)


_INT_MASKS = _int_masks()


def _scale(a: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Return a * 10**(9 - e), one correctly rounded operation by an exact power of ten."""
    k = 9 - e
    p = _P10[np.minimum(np.abs(k), 22)]
    return np.where(k >= 0, a * p, a / p)


def _put(out8: np.ndarray, rows: np.ndarray, text: bytes) -> None:
    """Write a text into rows of a field (from its byte 1; byte 0 is the separator's)."""
    out8[rows, 1:] = _PAD
    out8[rows, 1:1 + len(text)] = np.frombuffer(text, dtype=np.uint8)


def format_g10(x, out: Optional[np.ndarray] = None) -> np.ndarray:
    """Return ``'%.10g' % v`` of each value as (n, 40) bytes, with 0 bytes to be dropped.

    Vectorised: the 10 significant digits from one correctly rounded scaling by an exact
    power of ten (the scaled value is then within 1e-6 of the exact one), rounded to
    nearest as C's printf rounds the exact binary value; a value whose scaled fraction
    lies within 1e-5 of one half, or whose exponent is beyond +-22 of the digits, is
    formatted by Python's own '%.10g'. The characters sit in fixed slots (4-digit ASCII
    words, masked per layout: fixed notation from 1e-4 up to 1e10, else exponent
    notation, trailing zeros dropped); byte 0 is left 0 for a separator. Equal to
    '%.10g' byte for byte once the 0 bytes are removed (hypothesis test in
    test_replay_fast). ``out``: (n, 10) uint32 words (a view into a row buffer).
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    n = len(x)
    if out is None:
        out = np.zeros((n, _WORDS), dtype=np.uint32)
    out8 = out.view(np.uint8)
    if not n:
        return out8
    a = np.abs(x)
    regular = np.isfinite(x) & (a != 0)
    with np.errstate(all='ignore'):
        e = np.floor(np.log10(np.where(regular, a, 1.0))).astype(np.int64)
        scaled = _scale(a, e)
        for _ in range(2):  # log10 may be one off near powers of ten
            off = (scaled < 999_999_999.5) | (scaled >= 9_999_999_999.5)
            if not off.any():
                break
            i = np.flatnonzero(off)
            e[i] += (scaled[i] >= 9_999_999_999.5).astype(np.int64) * 2 - 1
            scaled[i] = _scale(a[i], e[i])
        frac = scaled - np.floor(scaled)
    ok = regular & (np.abs(e - 9) <= 22) & (np.abs(frac - 0.5) > 1e-5) & \
        (scaled >= 999_999_999.5) & (scaled < 9_999_999_999.5)
    d = np.where(ok, np.floor(scaled + 0.5), 1e9).astype(np.int64)
    g1, rest = np.divmod(d, 1_000_000)
    g2, g3 = np.divmod(rest, 100)
    tz = np.where(g3 != 0, _TZ2[g3], np.where(g2 != 0, 2 + _TZ4[g2], 6 + _TZ4[g1]))
    fixed = (e >= -4) & (e <= 9)
    key = np.where(fixed, (np.clip(e, -4, 9) + 4) * 10, 140) + (9 - tz)
    w1, w2, w3 = _W4[g1], _W4[g2], _W2[g3]
    m = _MASKS[key]
    out[:, 0] = _CONST0[key] | (np.signbit(x) * np.uint32(_byte(ord('-'), 1)))
    out[:, 1] = w1 & m[:, 0]
    out[:, 2] = w2 & m[:, 1]
    out[:, 3] = w3 & m[:, 2]
    out[:, 4] = _CONST4[key]
    out[:, 5] = w1 & m[:, 3]
    out[:, 6] = w2 & m[:, 4]
    out[:, 7] = w3 & m[:, 5]
    out[:, 8:] = 0
    expo = ok & ~fixed
    if expo.any():  # e+dd, e-dd, e+ddd
        r = np.flatnonzero(expo)
        ae = np.abs(e[r])
        sign = np.where(e[r] < 0, ord('-'), ord('+'))
        three = ae >= 100
        h, t, u = ae // 100 % 10 + 48, ae // 10 % 10 + 48, ae % 10 + 48
        out[r, 8] = (ord('e') | (sign << 8) | (np.where(three, h, t) << 16) |
                     (np.where(three, t, u) << 24)).astype(np.uint32)
        out[r, 9] = np.where(three, u, 0).astype(np.uint32)
    if not ok.all():
        _put(out8, np.flatnonzero(np.isnan(x)), b'nan')
        _put(out8, np.flatnonzero(x == np.inf), b'inf')
        _put(out8, np.flatnonzero(x == -np.inf), b'-inf')
        _put(out8, np.flatnonzero((a == 0) & ~np.signbit(x)), b'0')
        _put(out8, np.flatnonzero((a == 0) & np.signbit(x)), b'-0')
        for i in np.flatnonzero(regular & ~ok).tolist():
            _put(out8, np.array([i]), ('%.10g' % float(x[i])).encode('ascii'))
    return out8


def format_int(v, out: Optional[np.ndarray] = None) -> np.ndarray:
    """Return ``'%d' % i`` of each int64 as (n, 24) bytes, with 0 bytes to be dropped.

    ``out``: (n, 6) uint32 words to write into (byte 0 is left 0 for a separator).
    """
    v = np.asarray(v, dtype=np.int64).reshape(-1)
    n = len(v)
    if out is None:
        out = np.zeros((n, 6), dtype=np.uint32)
    out8 = out.view(np.uint8)
    if not n:
        return out8
    plain = v > np.iinfo(np.int64).min
    a = np.abs(np.where(plain, v, 0))
    width = np.maximum(np.searchsorted(_I10, a, side='right'), 1)  # digits of a
    m = _INT_MASKS[width]
    out[:, 0] = (v < 0) * np.uint32(_byte(ord('-'), 1))
    rest = a
    for j, p in enumerate((10 ** 16, 10 ** 12, 10 ** 8, 10 ** 4, 1)):
        g, rest = np.divmod(rest, p)
        out[:, 1 + j] = _W4[g] & m[:, j]
    for i in np.flatnonzero(~plain).tolist():
        _put(out8, np.array([i]), str(int(v[i])).encode('ascii'))
    return out8


def csv_rows(stamps: np.ndarray, columns: List[np.ndarray]) -> bytes:
    """Return the CSV rows, one line per stamp: the stamp as '%d', the columns as '%.10g'."""
    n = len(stamps)
    if not n:
        return b''
    pieces = [format_int(stamps).view(np.uint32)]
    for c in columns:  # each field in an array of its own (contiguous), then one join
        words = format_g10(c).view(np.uint32)
        words[:, 0] |= np.uint32(ord(','))
        pieces.append(words)
    pieces.append(np.full((n, 1), ord('\n'), dtype=np.uint32))
    return np.hstack(pieces).tobytes().translate(None, b'\x00')


class EstimateWriter:
    """The replay's outputs: an estimates bag with the live node's topics, and a CSV."""

    COLUMNS = ('stamp_ns', 't', 'omega_hat', 'omega_true', 'omega_fd', 'position_hat')

    def __init__(self, out: str, joint: str):
        """Create DIR/estimates (replaced if it exists) and DIR/replay.csv."""
        os.makedirs(out, exist_ok=True)
        self.bag_path = os.path.join(out, 'estimates')
        if os.path.exists(self.bag_path):
            shutil.rmtree(self.bag_path)
        self.csv_path = os.path.join(out, 'replay.csv')
        self.joint = joint
        self._bag = BagWriter(self.bag_path, chunk_size=CHUNK_BYTES)
        self._csv = open(self.csv_path, 'wb')
        self._csv.write((','.join(self.COLUMNS) + '\n').encode('ascii'))

    def write(self, stamps: np.ndarray, table: Dict[str, np.ndarray],
              physical: Dict[str, np.ndarray]) -> None:
        """Write one block message by message and row by row (the reference path)."""
        w = self._bag
        has_pos = 'position' in physical
        has_load = 'load_torque' in physical
        for j, ns in enumerate(stamps.tolist()):
            w_hat = float(physical['velocity'][j])
            w.write('/velocity', FLOAT64, {'data': w_hat}, ns)
            w.write('/estimate', JOINT_STATE, joint_state(
                ns, self.joint, [float(physical['position'][j])] if has_pos else [], [w_hat],
                [float(physical['load_torque'][j])] if has_load else []), ns)
            for name in ESTIMATED_SIGNALS:
                if name in physical:
                    w.write(f'/estimate/{name}', FLOAT64, {'data': float(physical[name][j])}, ns)
        rows = np.column_stack([table[c] for c in self.COLUMNS[1:]])
        buf = io.StringIO()
        np.savetxt(buf, rows, fmt='%.10g', delimiter=',')
        lines = buf.getvalue().splitlines()
        self._csv.write(''.join(f'{ns},{line}\n' for ns, line in
                                zip(stamps.tolist(), lines)).encode('ascii'))

    def write_block(self, stamps: np.ndarray, table: Dict[str, np.ndarray],
                    physical: Dict[str, np.ndarray]) -> None:
        """Write one block with write_columns and the vectorised CSV: what write() writes."""
        n = len(stamps)
        if n:
            w = self._bag
            lt = np.asarray(stamps, dtype=np.int64)
            w_hat = physical['velocity']
            w.write_columns('/velocity', FLOAT64, lt, data=w_hat)
            w.write_columns('/estimate', JOINT_STATE, lt, names=[self.joint], stamp_ns=lt,
                            position=physical.get('position'), velocity=w_hat,
                            effort=physical.get('load_torque'))
            for name in ESTIMATED_SIGNALS:
                if name in physical:
                    w.write_columns(f'/estimate/{name}', FLOAT64, lt, data=physical[name])
            w.flush()
        self._csv.write(csv_rows(stamps, [table[c] for c in self.COLUMNS[1:]]))

    def close(self) -> None:
        """Finish the bag and the CSV."""
        self._bag.close()
        self._csv.close()

    def __enter__(self):
        """Return the writer."""
        return self

    def __exit__(self, *exc):
        """Close (also on an exception, so what was written stays readable)."""
        self.close()


class ReplaySummary:
    """The replay's numbers: estimates, errors against the truth and against differences."""

    def __init__(self):
        """Start empty."""
        self.n = 0
        self.sq = self.sq_fd = 0.0
        self.n_truth = self.n_fd = 0
        self.max_err = 0.0
        self.prev: Optional[Tuple[float, float]] = None  # last (t, position) for differences
        self.plot = {c: [] for c in EstimateWriter.COLUMNS}
        self.every = 1

    def table(self, batch, stamps: np.ndarray, positions: np.ndarray,
              w_true: np.ndarray) -> Dict[str, np.ndarray]:
        """Return the block's CSV columns, and account for its errors.

        ``w_true``: the true velocity of each estimate (NaN where the bag has none).
        """
        t = batch.t
        w_hat = batch.physical['velocity']
        w_true = np.asarray(w_true, dtype=float)
        fd = np.full(len(t), math.nan)
        if len(t) and np.any(np.isfinite(positions)):
            tp = np.concatenate([[self.prev[0] if self.prev else math.nan], t])
            pp = np.concatenate([[self.prev[1] if self.prev else math.nan], positions])
            with np.errstate(invalid='ignore', divide='ignore'):
                fd = np.diff(pp) / np.diff(tp)
            fd[~(np.diff(tp) > 0)] = math.nan
            self.prev = (float(t[-1]), float(positions[-1]))
        pos_hat = batch.physical.get('position', np.full(len(t), math.nan))
        self.n += len(t)
        e = w_hat - w_true
        ok = np.isfinite(e)
        self.sq += float(np.sum(e[ok] ** 2))
        self.n_truth += int(ok.sum())
        if ok.any():
            self.max_err = max(self.max_err, float(np.max(np.abs(e[ok]))))
        e_fd = w_hat - fd
        ok = np.isfinite(e_fd)
        self.sq_fd += float(np.sum(e_fd[ok] ** 2))
        self.n_fd += int(ok.sum())
        table = {'stamp_ns': stamps, 't': t, 'omega_hat': w_hat, 'omega_true': w_true,
                 'omega_fd': fd, 'position_hat': pos_hat}
        self._keep(table)
        return table

    def _keep(self, table: Dict[str, np.ndarray]) -> None:
        """Keep every ``every``-th row for the plot; thin by 2 when it grows too long."""
        first = (-len(self.plot['t'])) % self.every if self.plot['t'] else 0
        for c in EstimateWriter.COLUMNS:
            self.plot[c].extend(np.asarray(table[c])[first::self.every].tolist())
        while len(self.plot['t']) >= PLOT_POINTS:
            for c in EstimateWriter.COLUMNS:
                self.plot[c] = self.plot[c][::2]
            self.every *= 2

    def errors(self) -> Dict[str, Optional[float]]:
        """Return the error figures (None where there was nothing to compare with)."""
        return {
            'velocity_rmse_vs_truth [rad/s]': math.sqrt(self.sq / self.n_truth)
            if self.n_truth else None,
            'velocity_max_error_vs_truth [rad/s]': self.max_err if self.n_truth else None,
            'rms_difference_vs_finite_difference [rad/s]':
                math.sqrt(self.sq_fd / self.n_fd) if self.n_fd else None,
        }


class _Progress:
    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.last = -1

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        pct = int(100 * done / total)
        step = 1 if sys.stderr.isatty() else 10
        if pct // step != self.last // step:
            self.last = pct
            bar = '#' * (pct // 4)
            end = '\r' if sys.stderr.isatty() and pct < 100 else '\n'
            sys.stderr.write(f'replay [{bar:<25}] {pct:3d}%{end}')
            sys.stderr.flush()


METHODS = ('columns', 'messages')


def replay(bag: str, out: str, config: Optional[str] = None, node: str = 'observer',
           joint_topic: str = '/' + JOINT_TOPIC, plots: bool = True,
           progress: bool = True, method: str = 'columns', joint: Optional[str] = None) -> dict:
    """Run the observer over a bag; write estimates (bag, CSV, plot); return the summary.

    ``method``: 'columns' (bulk reading, vectorised assembly and writing) or 'messages'
    (the per-message reference); they give the same outputs (module docstring).
    ``joint``: the joint of a many-joint parameter file to run (:func:`replay_joints`
    runs each).
    """
    if method not in METHODS:
        raise ValueError(f'method: {method!r} is not one of {", ".join(METHODS)}')
    reader = BagReader(bag)
    reader.topics()
    cfg, used = config_for(reader, config, node, joint)
    stream = cfg.stream()
    fast = method == 'columns'
    kind = ColumnSamples if fast else BagSamples
    source = kind(reader, stream, joint_topic, _Progress(progress))
    summary = ReplaySummary()
    clock = _Clock()
    est = stream.estimator
    t0 = time.perf_counter()
    with EstimateWriter(out, cfg['io.joint_name']) as writer:
        write = writer.write_block if fast else writer.write

        def finish(done: dict, limit: Optional[int]) -> None:
            t1 = time.perf_counter()
            stamps = done['stamps']
            if not len(stamps):  # a block without a usable sample: nothing to write
                return
            table = summary.table(done['batch'], stamps, done['positions'],
                                  source.lookup(stamps, limit))
            source.prune(int(stamps[-1]), limit)  # truth without an estimate is dropped
            t2 = time.perf_counter()
            write(stamps, table, done['batch'].physical)
            clock.compute += t2 - t1
            clock.write += time.perf_counter() - t2

        pending = None
        wrapped, last_position = 0, np.empty(0)
        for arrays in source.chunks(BLOCK, clock):
            t1 = time.perf_counter()
            n = len(arrays['t'])
            if 'position' in arrays:  # an angle reported modulo a turn (a driver's wrap)
                wrapped += wraps(np.concatenate([last_position, arrays['position']]))
                last_position = arrays['position'][-1:]
            batch = est.process({k: v for k, v in arrays.items()
                                 if k not in ('stamp_ns', 'seq')})
            done = {'batch': batch, 'stamps': arrays['stamp_ns'][batch.index],
                    'positions': arrays.get('position', np.full(n, math.nan))[batch.index],
                    'limit': int(arrays['seq'][-1]) if fast else None}
            clock.compute += time.perf_counter() - t1
            if pending is not None:  # its truth is complete once the next block is
                finish(pending, done['limit'])
            pending = done
        if pending is not None:
            finish(pending, None)
    elapsed = time.perf_counter() - t0
    rep = reader.report
    if summary.n == 0:
        raise ValueError(f'bag: no usable sample in {bag} (read {source.messages} messages; '
                         f'skipped: {dict(stream.counts) or "none"}; '
                         f'{"; ".join(rep.warnings) or "no warnings"})')
    cert = cfg.design.certificate()
    warnings = list(rep.warnings) + list(cfg.warnings)
    causes = data_causes(wrapped, stream.counts.get('backwards_stamp', 0), summary.n)
    finding = inconsistency(est.monitor.state, est.monitor.s, cfg.design.estimate_load,
                            causes)
    warnings += [finding] if finding else causes
    # the noise model is judged only on data without such causes
    too_low = None if causes else optimism(est.monitor.state, est.monitor.run_ratio(),
                                           est.monitor.s)
    if too_low:
        warnings.append(too_low)
    if not cert.contracting:
        warnings.append(f'the gains do not contract: {cert.reason}')
    warnings += losses(stream.counts, summary.n, est.counts.missing, cfg.limits.sample_period)
    s = {
        'bag': bag, 'config': used, **({'joint': joint} if joint else {}),
        'observer': cfg.design.model.name,
        'messages_read': source.messages, 'samples_estimated': summary.n,
        'skipped': dict(sorted(stream.counts.items())),
        'samples_missing_by_stamps': est.counts.missing,
        'events': dict(sorted(est.events.items())),
        'duration [s]': ((rep.end_ns or 0) - (rep.start_ns or 0)) / 1e9,
        **summary.errors(),
        'certificate': cert.reason,
        **noise_report(cfg),
        'monitor.max_residual_ratio': est.monitor.state.max_ratio,
        'monitor.inconsistent_time [s]': est.monitor.state.inconsistent_time,
        **{f'monitor.run_ratio.{n}': v for n, v in zip(est.monitor.s.output_names,
                                                       est.monitor.run_ratio())},
        **{f'monitor.max_window_ratio.{n}': v for n, v in zip(
            est.monitor.s.output_names, est.monitor.state.max_window_ratio)},
        **disturbance_report(cfg, cert),
        'warnings': warnings, 'elapsed [s]': elapsed,
        'samples_per_s': summary.n / elapsed if elapsed > 0 else None,
        'estimates_bag': writer.bag_path, 'csv': writer.csv_path,
        'read_path': source.read_path,
        'time [s]': {'read': clock.read, 'compute': clock.compute, 'write': clock.write},
        'time_shares': clock.shares(),
    }
    if plots:
        s['plot'] = _plot(out, summary.plot, cfg.motor.kind)
    return s


def _plot(out: str, plot: Dict[str, list], motor: str) -> str:
    from .plots import pyplot, save
    plt = pyplot()
    t = np.array(plot['t'])
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    w_hat = np.array(plot['omega_hat'])
    truth = np.array(plot['omega_true'])
    ref, label = (truth, 'omega (truth in the bag)') if np.any(np.isfinite(truth)) else \
        (np.array(plot['omega_fd']), 'finite difference of the position')
    axes[0].plot(t, ref, color='0.6', lw=0.8, label=label)
    axes[0].plot(t, w_hat, '--', label='omega_hat (replay)')
    axes[0].set_ylabel('rad/s')
    axes[0].legend(loc='best')
    axes[0].set_title(f'{motor}: offline replay')
    axes[1].plot(t, w_hat - ref, color='C3')
    axes[1].set_ylabel('omega_hat - reference\n[rad/s]')
    axes[1].set_xlabel('t [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return save(fig, os.path.join(out, 'replay.png'))
