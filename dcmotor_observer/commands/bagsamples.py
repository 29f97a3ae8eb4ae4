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

"""From a bag to samples: the configuration, the topics, blocks of samples.

:class:`ColumnSamples` (the default: numpy blocks of the bag through
:meth:`SampleStream.assemble`) and :class:`BagSamples` (the reference: message by
message) give replay its samples; :func:`read_samples` gives identify the same samples
as arrays. :func:`params_for` is the parameter file a bag was recorded with (or the
one given), :func:`match_topics` which of its topics feed which signal.
"""

import math
import time
from typing import Dict, Iterator, List, Optional, Tuple

import numpy as np

from ..estimation.stream import JOINT_TOPIC, NS, SampleStream
from ..io.bag import BagReader, CONFIG_KEY, FLOAT64, JOINT_STATE
from ..params import paramfile
from ..params.config import Config, config_of
from ..params.joints import is_multi, joints_of
from ..paths import config_file

BLOCK = 20000  # samples per Estimator.process call (both methods)
IDENTIFY_SIGNALS = ('t', 'position', 'armature_current', 'field_current', 'armature_voltage',
                    'field_voltage')  # what read_samples returns
READ_MESSAGES = 100_000  # messages per ColumnBlock read
DEFAULT_CONFIG = 'ctms_pm_motor.yaml'


def params_for(reader: BagReader, config: Optional[str], node: str, guess: bool = False
               ) -> Tuple[Dict[str, object], str]:
    """Return the parameters to run (flat, as read from the file) and where they came from.

    The --config file; else the parameter file stored in the bag; else, with ``guess``
    (identify's seed, which it then fits), the shipped default, said to be a guess; else
    an error: an observer run with another motor's file estimates nothing of this one.
    """
    if config is not None:
        path = config_file(config)
        return paramfile.load(path, node), path
    if CONFIG_KEY in reader.report.custom_data:
        return (paramfile.load_text(reader.report.custom_data[CONFIG_KEY], node,
                                    'the parameter file stored in the bag'),
                'the parameter file stored in the bag')
    if not guess:
        raise ValueError('the bag stores no parameter file (record stores one; ros2 bag '
                         'record, and ros2 bag convert of a recorded bag, do not) and no '
                         "--config was given: give the motor's parameter file with --config "
                         '(identify writes one from a recording)')
    path = config_file(DEFAULT_CONFIG)
    return paramfile.load(path, node), (f'{path} (the shipped default: the bag stores no '
                                        'parameter file and no --config was given)')


def joints_for(reader: BagReader, config: Optional[str], node: str) -> Tuple[str, ...]:
    """Return the joints of the parameters :func:`params_for` finds (io.joint_names)."""
    params, _ = params_for(reader, config, node)
    return joints_of(params) if is_multi(params) else ()


def config_for(reader: BagReader, config: Optional[str], node: str,
               joint: Optional[str] = None, guess: bool = False) -> Tuple[Config, str]:
    """Return the configuration to run (of ``joint``, for a many-joint file) and its origin.

    ``guess``: see :func:`params_for`.
    """
    params, used = params_for(reader, config, node, guess)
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


class TimeShares:
    """Seconds spent reading (and decoding), computing, and writing."""

    def __init__(self):
        """Start at zero."""
        self.read = self.compute = self.write = 0.0

    def shares(self) -> Dict[str, float]:
        """Return each part's share of the total."""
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

    def chunks(self, size: int = BLOCK, clock: Optional[TimeShares] = None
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

    def chunks(self, size: int = BLOCK, clock: Optional[TimeShares] = None
               ) -> Iterator[Dict[str, np.ndarray]]:
        """Yield blocks of ``size`` assembled samples as arrays."""
        clock = clock or TimeShares()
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
    cfg, used = config_for(reader, config, node, joint, guess=True)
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
