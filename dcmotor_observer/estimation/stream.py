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

"""Messages in arrival order -> samples: the one path of the live node and the replay.

A :class:`SampleStream` receives the measured signals as they arrive (a JointState's
position, and with ``io.current_source: effort`` its effort as the armature current, or
a scalar such as a current), holds the latest value of every non-trigger signal
(:class:`SampleAssembler`, a zero-order hold), and turns each trigger into a sample for
the :class:`~dcmotor_observer.estimation.estimator.Estimator`. The observer node feeds it from
subscriptions, the replay from a bag in log-time order; both call the same functions
with the same times, so their estimates agree.

The topics a design needs are written once, in :func:`input_topics`.

:meth:`SampleStream.assemble` is the same assembly over a whole
:class:`~dcmotor_observer.io.bag.ColumnBlock` of a bag (numpy, no Python call per message):
the samples, skip counts, stamps and times that feeding the block's messages one by one
in their merged order (``seq``) through :meth:`SampleStream.joint_state` and
:meth:`SampleStream.scalar` gives, with the held values and the time origin carried from
block to block (a property test holds the two equal, test_replay_fast).
"""

from collections import Counter
import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .estimator import Estimator
from .limits import Limits
from .monitor import MonitorSettings
from ..model.design import ObserverDesign

NS = 1_000_000_000
# scalar signals that arrive on topics of their own (std_msgs/Float64), by topic name
SCALAR_SIGNALS = ('armature_current', 'field_current', 'armature_voltage', 'field_voltage',
                  'load_torque')
# estimates published (live) and written (replay) as estimate/<name>, where a model has them
ESTIMATED_SIGNALS = ('armature_current', 'field_current', 'load_torque')
JOINT_TOPIC = 'joint_states'


def input_topics(signals: Sequence[str], current_source: str = 'topic'
                 ) -> Tuple[str, Tuple[str, ...], Tuple[str, ...]]:
    """Return (trigger topic, held scalar topics, signals from the JointState).

    The JointState triggers a sample when it carries a needed signal: the position, or
    with ``current_source`` 'effort' the armature current. Otherwise (the sensorless
    field motor with currents on topics) the armature current's topic triggers. The
    known load torque is always held (optional, default 0).
    """
    from_joint = tuple(s for s in ('position', 'armature_current') if s in signals and
                       (s == 'position' or current_source == 'effort'))
    trigger = JOINT_TOPIC if from_joint else 'armature_current'
    held = tuple(s for s in SCALAR_SIGNALS if (s in signals or s == 'load_torque') and
                 s not in from_joint and s != trigger)
    return trigger, held, from_joint


class TimeBase:
    """Seconds relative to an origin, so float64 keeps nanosecond resolution.

    The origin is the whole second of the first stamp seen: an epoch stamp in float64
    seconds would resolve only about 0.2 us.
    """

    def __init__(self):
        """Start without an origin; the first stamp sets it."""
        self.origin_ns: Optional[int] = None

    def seconds(self, ns: int) -> float:
        """Return ns as seconds since the origin."""
        if self.origin_ns is None:
            self.origin_ns = (int(ns) // NS) * NS
        return (int(ns) - self.origin_ns) / NS


class SampleAssembler:
    """Join a trigger's values with the latest values of the held signals.

    ``hold(name, value, t_rx)`` stores a held signal received at t_rx [s];
    ``complete(sample, t_rx)`` adds every held signal to a trigger's sample, or returns
    the reason it cannot: a needed held signal has not arrived or is stale. Optional
    signals (the known load torque) default to 0.
    """

    def __init__(self, held: Sequence[str], stale_timeout: float,
                 optional: Sequence[str] = ('load_torque',)):
        """Set which signals are held and when they go stale [s]."""
        self.held = tuple(s for s in held if s not in optional)
        self.optional = tuple(optional)
        self.stale_timeout = stale_timeout
        self._latest: Dict[str, Tuple[float, float]] = {}

    def hold(self, name: str, value: float, t_rx: float) -> None:
        """Store the latest value of a held signal."""
        self._latest[name] = (float(value), float(t_rx))

    def complete(self, sample: Dict[str, float], t_rx: float) -> Optional[str]:
        """Add the held signals to a trigger's sample (in place); return why not, or None."""
        latest, timeout = self._latest, self.stale_timeout
        for name in self.held:
            got = latest.get(name)
            if got is None:
                return f'waiting_for:{name}'
            if t_rx - got[1] > timeout:
                return f'stale:{name}'
            sample[name] = got[0]
        for name in self.optional:
            got = latest.get(name)
            if got is not None and t_rx - got[1] <= timeout:
                sample[name] = got[0]
            else:
                sample.setdefault(name, 0.0)
        return None


class SampleStream:
    """Assemble samples from messages and estimate; see the module docstring."""

    def __init__(self, design: ObserverDesign, limits: Limits,
                 monitor: Optional[MonitorSettings] = None, current_noise_std: float = 0.0,
                 joint: str = 'motor_joint', current_source: str = 'topic',
                 effort_scale: float = 1.0):
        """Set up the estimator (see :class:`Estimator`) and the assembler.

        ``joint``: the name of the joint in JointState; ``current_source``: 'effort' (the
        armature current is JointState.effort times ``effort_scale`` [A per unit]) or
        'topic' (its own topic). :meth:`dcmotor_observer.params.config.Config.stream`
        makes one from parameters.
        """
        self.estimator = Estimator(design, limits, monitor, current_noise_std)
        self.joint = joint
        self.current_source = current_source
        self.effort_scale = effort_scale
        self.time = TimeBase()
        self.trigger_topic, self.held_topics, self.joint_signals = \
            input_topics(design.model.signals, self.current_source)
        self._position_in_joint = 'position' in self.joint_signals
        self._current_in_joint = 'armature_current' in self.joint_signals
        self.assembler = SampleAssembler(self.held_topics, limits.stale_timeout)
        self.skips: Counter = Counter()  # reasons found before the estimator
        self.period: Counter = Counter()  # skips and accepted samples since take_period()
        self.last_sample: Optional[Dict[str, float]] = None
        self._index: Tuple[Optional[Tuple[str, ...]], int] = (None, -1)

    def reconfigure(self, design: ObserverDesign, limits: Limits,
                    monitor: Optional[MonitorSettings] = None,
                    current_noise_std: Optional[float] = None) -> None:
        """Apply a new design from the next message on, keeping the estimate."""
        self.estimator.configure(design, limits, monitor, current_noise_std)
        self.assembler.stale_timeout = limits.stale_timeout

    @property
    def topics(self) -> List[str]:
        """Return every topic to subscribe to: the held ones first, then the trigger."""
        return list(self.held_topics) + [self.trigger_topic]

    def skip(self, reason: str) -> None:
        """Count a message that makes no sample, with the reason (diagnostics, summary)."""
        self._skip_many(reason, 1)

    def _joint_index(self, names: Sequence[str]) -> int:
        key = tuple(names)
        if key != self._index[0]:
            self._index = (key, key.index(self.joint) if self.joint in key else -1)
        return self._index[1]

    def joint_state(self, stamp_ns: int, names: Sequence[str], positions: Sequence[float],
                    efforts: Sequence[float], rx_ns: int) -> Optional[Dict[str, float]]:
        """Take a JointState (stamp 0: use rx_ns); return the sample or None (counted)."""
        ns = stamp_ns or rx_ns
        self.estimator.seen(ns)
        k = self._joint_index(names)
        if k < 0:
            self.skip(f'missing_joint:{self.joint}')
            return None
        sample = {}
        if self._position_in_joint:
            if k >= len(positions):
                self.skip('short_position_array')
                return None
            sample['position'] = float(positions[k])
        if self._current_in_joint:
            if k >= len(efforts):
                self.skip('short_effort_array')
                return None
            sample['armature_current'] = float(efforts[k]) * self.effort_scale
        return self._complete(sample, ns, rx_ns)

    def scalar(self, name: str, value: float, rx_ns: int) -> Optional[Dict[str, float]]:
        """Take a scalar signal received at rx_ns; return a sample if it is the trigger."""
        if name == self.trigger_topic:
            self.estimator.seen(rx_ns)
            return self._complete({name: float(value)}, rx_ns, rx_ns)
        self.assembler.hold(name, float(value), rx_ns / NS)
        return None

    def _complete(self, sample: Dict[str, float], ns: int, rx_ns: int):
        sample['t'] = self.time.seconds(ns)
        why = self.assembler.complete(sample, rx_ns / NS)
        if why is not None:
            self.skip(why)
            return None
        sample['stamp_ns'] = ns
        self.last_sample = sample
        return sample

    # ------------------------------------------------------------ whole blocks
    def assemble(self, block, topic_map: Dict[str, str]) -> Dict[str, np.ndarray]:
        """Assemble the samples of a ColumnBlock: what the messages one by one would give.

        ``block``: a :class:`~dcmotor_observer.io.bag.ColumnBlock` (the next messages of the
        merged log-time order: blocks must come in order); ``topic_map``: bag topic ->
        signal name (:data:`JOINT_TOPIC` or a scalar signal; other topics of the block are
        ignored). Returns the samples that :meth:`joint_state` / :meth:`scalar` return for
        the block's messages taken in ``seq`` order, as arrays of equal length: the
        signals, 't' [s], 'stamp_ns' (int64) and 'seq' (int64, the trigger message's place
        in the merged order). The skip counts (``skips``, ``period``), the held values,
        the time origin and ``last_sample`` end as they would.

        Hold semantics: a trigger takes each held signal's latest message before it in the
        merged order (``np.searchsorted`` on seq, or the one carried from an earlier
        block); none yet: ``waiting_for:<signal>``; received more than stale_timeout before
        the trigger (receive times in float seconds, as the assembler compares them):
        ``stale:<signal>``; the first failing held signal (in ``held`` order) names the
        reason; the optional load torque is 0 when missing or stale.
        """
        trig, held_cols = None, {}
        for topic, name in topic_map.items():
            cols = block.topics.get(topic)
            if cols is None:
                continue
            if name == self.trigger_topic:
                trig = cols
            else:
                held_cols[name] = cols
        values, ns, lt, seq = self._trigger_columns(trig)
        out = self._hold_columns(values, ns, lt, seq, held_cols)
        a = self.assembler
        for name in a.held + a.optional:  # the latest value of every held signal, carried
            cols = held_cols.get(name)
            if cols is not None and len(cols):
                a._latest[name] = (float(cols.data[-1]), int(cols.log_time[-1]) / NS)
        if len(out['t']):
            last = {k: (int(v[-1]) if k == 'stamp_ns' else float(v[-1]))
                    for k, v in out.items() if k != 'seq'}
            self.last_sample = last
        return out

    def _skip_many(self, reason: str, count: int) -> None:
        if count:
            self.skips[reason] += count
            self.period[reason] += count

    def _trigger_columns(self, trig):
        """Return the trigger messages that pass the JointState checks: values, ns, lt, seq.

        The checks depend on the layout only (the names and array lengths), the same for
        every message of a block: all of a block's JointStates pass or fail together.
        """
        empty = np.zeros(0, dtype=np.int64)
        keys = self.joint_signals if self.trigger_topic == JOINT_TOPIC else \
            (self.trigger_topic,)
        none = ({k: np.zeros(0) for k in keys}, empty, empty, empty)
        if trig is None or not len(trig):
            return none
        lt = np.asarray(trig.log_time, dtype=np.int64)
        seq = np.asarray(trig.seq, dtype=np.int64)
        values: Dict[str, np.ndarray] = {}
        if self.trigger_topic != JOINT_TOPIC:
            self.estimator.seen(lt)
            values[self.trigger_topic] = np.asarray(trig.data, dtype=float)
            return values, lt, lt, seq
        stamp = np.asarray(trig.stamp_ns, dtype=np.int64)
        ns = np.where(stamp != 0, stamp, lt)
        self.estimator.seen(ns)  # every JointState, also those skipped below
        n = len(lt)
        k = self._joint_index(trig.names or ())
        if k < 0:
            self._skip_many(f'missing_joint:{self.joint}', n)
            return none
        if 'position' in self.joint_signals:
            if k >= trig.position.shape[1]:
                self._skip_many('short_position_array', n)
                return none
            values['position'] = np.array(trig.position[:, k], dtype=float)
        if 'armature_current' in self.joint_signals:
            if k >= trig.effort.shape[1]:
                self._skip_many('short_effort_array', n)
                return none
            values['armature_current'] = trig.effort[:, k].astype(float) * self.effort_scale
        return values, ns, lt, seq

    def _hold_columns(self, values, ns, lt, seq, held_cols) -> Dict[str, np.ndarray]:
        """Join the triggers with the held signals; count the skips; return the samples."""
        n = len(ns)
        if n:
            self.time.seconds(int(ns[0]))  # the first trigger sets the origin
        t = _seconds_since(ns, self.time.origin_ns)
        a = self.assembler
        trx = _rx_seconds(lt)
        reason = np.zeros(n, dtype=np.int64)  # 0: a sample; 1 + 2i waiting, 2 + 2i stale
        held_values = {}
        names = a.held + a.optional
        for i, name in enumerate(names):
            cols = held_cols.get(name)
            carried = a._latest.get(name)
            if cols is not None and len(cols):
                j = np.searchsorted(np.asarray(cols.seq, dtype=np.int64), seq) - 1
                h_lt = np.asarray(cols.log_time, dtype=np.int64)
                h_data = np.asarray(cols.data, dtype=float)
            else:
                j = np.full(n, -1, dtype=np.int64)
                h_lt, h_data = np.zeros(1, dtype=np.int64), np.zeros(1)
            inside = j >= 0
            jj = np.maximum(j, 0)
            c_val, c_rx = carried if carried is not None else (math.nan, math.nan)
            value = np.where(inside, h_data[jj], c_val)
            rx = np.where(inside, _rx_seconds(h_lt)[jj], c_rx)
            have = inside | (carried is not None)
            stale = _older(trx, rx, have, a.stale_timeout, lt, h_lt, j, c_rx)
            if name in a.optional:
                held_values[name] = np.where(have & ~stale, value, 0.0)
                continue
            held_values[name] = value
            free = reason == 0
            reason[free & ~have] = 1 + 2 * i
            reason[free & have & stale] = 2 + 2 * i
        if reason.any():
            counts = np.bincount(reason, minlength=1 + 2 * len(names))
            for i, name in enumerate(names):
                self._skip_many(f'waiting_for:{name}', int(counts[1 + 2 * i]))
                self._skip_many(f'stale:{name}', int(counts[2 + 2 * i]))
        ok = reason == 0
        out = {k: v[ok] for k, v in values.items()}
        out['t'] = t[ok]
        for name in names:
            out[name] = held_values[name][ok]
        out['stamp_ns'] = ns[ok]
        out['seq'] = seq[ok]
        return out

    def update(self, sample: Dict[str, float]) -> Optional[Dict[str, float]]:
        """Estimate from one assembled sample; None when skipped (counted)."""
        phys = self.estimator.update(sample)
        self.period[self.estimator.last_skip if phys is None else 'accepted'] += 1
        return phys

    def reset(self) -> Optional[Dict[str, float]]:
        """Forget the estimate and re-initialise it from the latest sample, if any."""
        self.estimator.reset()
        if self.last_sample is None:
            return None
        return self.update(dict(self.last_sample, t=self.last_sample['t']))

    def take_period(self) -> Counter:
        """Return the period's counts (skip reasons, 'accepted') and start a new period."""
        out, self.period = self.period, Counter()
        return out

    @property
    def counts(self) -> Counter:
        """Return every skip reason with its count (message level and sample level)."""
        return self.skips + self.estimator.counts.skipped


_EXACT = 2 ** 53  # integers below this are exact in float64 (and Python divides them so)
_SAFE = 2 ** 62  # int64 differences of values below this do not overflow


def _seconds_since(ns: np.ndarray, origin: Optional[int]) -> np.ndarray:
    """Return (ns - origin) / NS [s] for int64 ns: :meth:`TimeBase.seconds` of each.

    Python divides integers below 2**53 as float64 numbers (one correctly rounded
    division, as numpy's); larger differences are divided exactly in Python.
    """
    if not len(ns):
        return np.zeros(0)
    if np.all((ns > -_SAFE) & (ns < _SAFE)) and abs(origin) < _SAFE:
        d = ns - np.int64(origin)
        t = d.astype(float) / NS
        big = np.flatnonzero((d > _EXACT) | (d < -_EXACT))
    else:
        t = np.zeros(len(ns))
        big = np.arange(len(ns))
    for k in big.tolist():
        t[k] = (int(ns[k]) - origin) / NS
    return t


def _rx_seconds(lt: np.ndarray) -> np.ndarray:
    """Return lt / NS [s] within 2 ulp of Python's correctly rounded ``int / NS``."""
    q, r = np.divmod(np.asarray(lt, dtype=np.int64), NS)
    return q.astype(float) + r / NS


def _older(trx, rx, have, limit, lt, h_lt, j, c_rx) -> np.ndarray:
    """Return ``t_rx - rx > limit`` as the assembler computes it (Python floats of ns / NS).

    Computed from the approximate seconds; where the difference is within a few ulp of
    the limit, again exactly as the assembler does.
    """
    with np.errstate(invalid='ignore'):
        age = trx - rx
        stale = age > limit
        band = 8 * np.finfo(float).eps * (np.maximum(np.abs(trx), np.abs(rx)) + np.abs(age))
        near = have & ~(np.abs(age - limit) > band)
    for k in np.flatnonzero(near).tolist():
        held_rx = int(h_lt[j[k]]) / NS if j[k] >= 0 else c_rx
        stale[k] = int(lt[k]) / NS - held_rx > limit
    return stale
