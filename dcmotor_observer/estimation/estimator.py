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

"""From samples to estimates: the one definition of what happens to a sample.

:meth:`Estimator.process_one` is the definition, one sample of plain floats at a time
(the live node runs it per message). In order:

1. **checks** (:class:`Rules`): the first failed rule is the skip reason:
   ``missing:<signal>``, ``nonfinite:<signal>``, ``out_of_range:<signal>`` (beyond
   ``limits.max_abs_*``), ``near_zero:<signal>`` (series ln|i|, field division by iw);
2. **time policy** (:func:`policy`): ``duplicate_stamp`` and ``backwards_stamp`` are
   skipped; a step back longer than ``limits.backward_reset`` (a bag that loops) or a
   gap longer than ``limits.max_gap`` starts a new estimate (events ``time_jump_reset``,
   ``gap_reinit``; the first sample: ``init``);
3. **current outliers** (:class:`OutlierGate`): a current further than
   ``limits.current_outlier_threshold`` noise stds from the median of its last 7 used
   values is replaced by that median (event ``current_outlier``; the sample is used);
4. **the observer step** (:meth:`Observer.step_one`), and the physical estimate; a
   non-finite state or estimate (an overflowing exp, say) is skipped as
   ``nonfinite_estimate`` and the estimate restarts at the next sample;
5. **the residual monitor** (:class:`ResidualMonitor`): the output residuals y - C x_hat
   against their noise-predicted size; a sustained excess is an inconsistency (a wrong
   model, an unmodelled torque), reported, never hidden. Its recursion is written once,
   over blocks; the per-sample path queues the residuals (:attr:`Estimator.monitor`).

:meth:`Estimator.process` is its vectorisation over arrays (the replay, the
simulation): the same rule list, the same policy function (vectorised while stamps
increase, the same scalar function otherwise), the same gate (the median of the same
values), the same observer recursion, and the restart after a non-finite estimate
re-plans the rest exactly as the live path would. A property test holds the two equal
on fuzzed samples (test_estimator).
"""

from collections import Counter, deque
from dataclasses import dataclass, field
import math
import sys
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .monitor import MonitorSettings, ResidualMonitor
from ..errors import FieldError
from ..model.design import ObserverDesign

CLOCKS = ('stamps', 'regular')
GATE_WINDOW = 7  # values in the outlier gate's median
GATE_MIN = 3  # the gate needs at least this many
MONITOR_QUEUE = 256  # accepted samples the monitor takes at once (Estimator.monitor)


@dataclass(frozen=True)
class Limits:
    """Sample acceptance limits (SI units).

    max_abs_position [rad], max_abs_current [A], max_abs_voltage [V], max_abs_load_torque
    [N*m]: larger magnitudes are skipped as absurd. min_abs_current [A]: the series motor
    takes ln|i| and the field-controlled motor divides by iw; samples closer to 0 are
    skipped. max_gap [s]: after a longer silence the estimate is re-initialised.
    backward_reset [s]: a stamp this far behind the last one (a bag that loops) resets the
    estimate; a smaller step back is skipped. stale_timeout [s]: a held signal older than
    this is not used. current_outlier_threshold: in current noise stds (0: no gate).
    sample_period [s]: the nominal spacing of the stamps; longer steps count the samples
    the stamps say are missing (:func:`missing_samples`). clock: 'stamps' steps the
    observer exactly between the stamps; 'regular' takes the drive to sample on a steady
    clock of sample_period whose stamps jitter (a driver that stamps when it reads), so
    each step is the whole number of periods nearest to the stamps' step, at least one
    (:class:`Clock`).
    """

    max_abs_position: float = 1.0e6
    max_abs_current: float = 1.0e4
    max_abs_voltage: float = 1.0e4
    max_abs_load_torque: float = 1.0e5
    min_abs_current: float = 1.0e-3
    max_gap: float = 0.5
    backward_reset: float = 1.0
    stale_timeout: float = 0.5
    current_outlier_threshold: float = 0.0
    sample_period: float = 1.0e-3
    clock: str = 'stamps'

    def __post_init__(self):
        """Check that every limit is a positive finite number (the threshold may be 0)."""
        if self.clock not in CLOCKS:
            raise FieldError('Limits.clock', self.clock, f'is not one of {", ".join(CLOCKS)}')
        for name, value in self.__dict__.items():
            if name == 'clock':
                continue
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
                math.isfinite(value) and (value > 0 or (name == 'current_outlier_threshold'
                                                        and value == 0))
            if not ok:
                raise FieldError(f'Limits.{name}', value, 'must be a finite number > 0')
        if self.sample_period >= self.max_gap:
            raise FieldError('Limits.sample_period', self.sample_period,
                             f'must be below limits.max_gap = {self.max_gap:g} s: with a longer '
                             'period every step is a gap, and the estimate would restart at '
                             'every sample')

    def magnitude_limit(self, signal: str) -> float:
        """Return the largest magnitude accepted for a named signal."""
        if signal == 'position':
            return self.max_abs_position
        if signal.endswith('current'):
            return self.max_abs_current
        if signal.endswith('voltage'):
            return self.max_abs_voltage
        return self.max_abs_load_torque


# --------------------------------------------------------------------------- 1. checks


@dataclass(frozen=True)
class Rule:
    """One check: ``kind`` of ``signal`` against ``bound`` (see :class:`Rules`)."""

    signal: str
    kind: str
    bound: float = 0.0

    @property
    def reason(self) -> str:
        """Return the skip reason this rule gives."""
        return f'{self.kind}:{self.signal}'

    def fails(self, v, xp):
        """Return whether value(s) v fail the rule (xp: math for a float, numpy for arrays)."""
        if self.kind == 'nonfinite':
            return ~np.isfinite(v) if xp is np else not math.isfinite(v)
        if self.kind == 'out_of_range':
            return abs(v) > self.bound
        return abs(v) < self.bound  # near_zero


class Rules:
    """The checks of a sample, in order; the first failed one is the skip reason.

    For each needed signal: missing, nonfinite, out_of_range; then the optional known
    load (nonfinite, out_of_range); then near_zero where the coordinates need it.
    """

    def __init__(self, required: Sequence[str], needs_nonzero: Sequence[str], limits: Limits):
        """Build the rule list of a design's signals under these limits."""
        self.required = tuple(required)
        rules = [Rule('t', 'nonfinite')]
        for name in self.required + ('load_torque',):
            if name != 'load_torque':
                rules.append(Rule(name, 'missing'))
            rules.append(Rule(name, 'nonfinite'))
            rules.append(Rule(name, 'out_of_range', limits.magnitude_limit(name)))
        rules += [Rule(name, 'near_zero', limits.min_abs_current) for name in needs_nonzero]
        self.rules: Tuple[Rule, ...] = tuple(rules)
        # the same rules as bounds lo <= |v| <= hi per signal (NaN fails both, inf the
        # upper one; t: finite), so that a good sample passes in one comparison each
        low = {r.signal: r.bound for r in rules if r.kind == 'near_zero'}
        high = {r.signal: r.bound for r in rules if r.kind == 'out_of_range'}
        high['t'] = sys.float_info.max
        self._bounds = tuple((name, low.get(name, 0.0), high[name])
                             for name in dict.fromkeys(('t',) + self.required + tuple(low)))
        self._load_bound = high['load_torque']

    def first_failure(self, sample: Dict[str, float]) -> Optional[str]:
        """Return the reason one sample (plain floats) is skipped, or None."""
        try:
            for name, lo, hi in self._bounds:
                if not lo <= abs(sample[name]) <= hi:
                    break
            else:
                load = sample.get('load_torque', 0.0)
                if abs(load) <= self._load_bound:
                    return None
        except KeyError:  # a missing signal: the rules name it
            pass
        return self._first_failure(sample)

    def _first_failure(self, sample: Dict[str, float]) -> Optional[str]:
        for rule in self.rules:
            if rule.signal not in sample:
                if rule.kind == 'missing':
                    return rule.reason
                continue  # the optional load torque
            if rule.kind != 'missing' and rule.fails(sample[rule.signal], math):
                return rule.reason
        return None

    def failures(self, sig: Dict[str, np.ndarray], N: int) -> List[Optional[str]]:
        """Return, per sample, :meth:`first_failure` of the arrays (vectorised)."""
        reasons: List[Optional[str]] = [None] * N
        bad = np.zeros(N, dtype=bool)
        for rule in self.rules:
            if rule.signal not in sig:
                if rule.kind != 'missing':
                    continue
                mask = np.ones(N, dtype=bool)
            elif rule.kind == 'missing':
                continue
            else:
                with np.errstate(invalid='ignore'):
                    mask = rule.fails(sig[rule.signal], np)
            new = mask & ~bad
            if new.any():  # the usual case: nothing to mark
                for k in np.flatnonzero(new):
                    reasons[k] = rule.reason
                bad |= mask
        return reasons


# --------------------------------------------------------------------------- 2. time


def policy(t: float, t_last: Optional[float], limits: Limits) -> Tuple[str, Optional[str]]:
    """Return what the time policy does with a valid sample at t [s] after t_last.

    ('skip', reason): 'duplicate_stamp' or 'backwards_stamp' (a step back shorter than
    backward_reset); ('new', event): start a new estimate, event 'init', 'time_jump_reset'
    (a longer step back) or 'gap_reinit' (a gap over max_gap); ('step', None): continue.
    """
    if t_last is None:
        return 'new', 'init'
    dt = t - t_last
    if dt == 0:
        return 'skip', 'duplicate_stamp'
    if dt < 0:
        if -dt < limits.backward_reset:
            return 'skip', 'backwards_stamp'
        return 'new', 'time_jump_reset'
    if dt > limits.max_gap:
        return 'new', 'gap_reinit'
    return 'step', None


class Clock:
    """The times the observer steps to: the stamps, or a regular clock (Limits.clock).

    'regular': from the first sample of an estimate (its stamp t0), the k-th time is t0 +
    n_k T, n_k the number of periods counted so far: each step adds the whole number of
    periods nearest to the stamps' step, at least one. Counting in integers keeps one
    sample and a whole array of them (the same sums in another order) bit for bit equal.
    """

    def __init__(self, limits: Limits):
        """Follow ``limits.clock`` with the period ``limits.sample_period``."""
        self.regular = limits.clock == 'regular'
        self.period = limits.sample_period
        self.origin: Optional[float] = None  # the regular clock's t0 [s]
        self.count = 0  # periods since t0
        self.stamp: Optional[float] = None  # the last stamp stepped to

    def restart(self) -> None:
        """Forget the clock: the next sample starts it (a new estimate)."""
        self.origin, self.count, self.stamp = None, 0, None

    def periods(self, dt, xp=math):
        """Return the number of sample periods, at least 1, nearest to stamp steps dt [s]."""
        k = xp.floor(dt / self.period + 0.5)
        return xp.maximum(k, 1) if xp is np else max(k, 1)

    def times(self, t: np.ndarray) -> np.ndarray:
        """Return the observer times of the next samples, stamped t [s], and advance."""
        t = np.asarray(t, dtype=float)
        if not len(t) or not self.regular:
            if len(t):
                self.stamp = float(t[-1])
            return t
        prev = np.concatenate([[self.stamp if self.stamp is not None else t[0]], t[:-1]])
        steps = self.periods(t - prev, np).astype(np.int64)
        if self.origin is None:
            self.origin = float(t[0])
            steps[0] = 0
        counts = self.count + np.cumsum(steps)
        self.count, self.stamp = int(counts[-1]), float(t[-1])
        return self.origin + counts * self.period

    def time(self, t: float) -> float:
        """Return the observer time of one sample stamped t [s], and advance."""
        if not self.regular:
            self.stamp = t
            return t
        if self.origin is None:
            self.origin, self.count = t, 0
        else:
            self.count += int(self.periods(t - self.stamp))
        self.stamp = t
        return self.origin + self.count * self.period


def wraps(position: np.ndarray) -> int:
    """Return how often positions within +-pi jump by most of a turn (an angle modulo 2 pi).

    No drive turns its motor by 3/4 of a turn in one sample and stays within +-pi: such
    jumps are a driver reporting the angle modulo one turn. Non-finite values are passed
    over.
    """
    p = np.asarray(position, dtype=float)
    p = p[np.isfinite(p)]
    if len(p) < 2 or np.max(np.abs(p)) > math.pi + 1e-9:
        return 0
    return int(np.sum(np.abs(np.diff(p)) > 1.5 * math.pi))


def missing_samples(dt, period: float, xp=math):
    """Return how many samples the stamps say are missing in steps dt [s] (floats or arrays).

    A step of about k sample periods misses k - 1 samples; steps up to 1.5 periods (jitter)
    miss none. ``xp``: math for a float, numpy for an array.
    """
    k = xp.floor(dt / period + 0.5) - 1
    return k * (dt > 1.5 * period)


def plan(t: np.ndarray, valid: np.ndarray, t_last: Optional[float], limits: Limits
         ) -> Tuple[List[Tuple[str, Optional[str]]], Optional[float]]:
    """Return :func:`policy` for every sample of an array (invalid ones: None) and t_last.

    Vectorised when the valid stamps increase (then every step is 'step' or a gap); the
    scalar policy, sample by sample, otherwise.
    """
    idx = np.flatnonzero(valid)
    out: List = [None] * len(t)
    if len(idx) == 0:
        return out, t_last
    tv = t[idx]
    prev = np.concatenate([[t_last if t_last is not None else -math.inf], tv[:-1]])
    d = tv - prev
    if np.all(d > 0):
        gaps = d > limits.max_gap
        for j, k in enumerate(idx.tolist()):
            out[k] = ('new', 'gap_reinit') if gaps[j] else ('step', None)
        if t_last is None:
            out[idx[0]] = ('new', 'init')
        return out, float(tv[-1])
    for k in idx.tolist():
        tk = float(t[k])
        out[k] = policy(tk, t_last, limits)
        if out[k][0] != 'skip':
            t_last = tk
    return out, t_last


# --------------------------------------------------------------------------- 3. outliers


class OutlierGate:
    """Replace a current far from the median of its last used values (a Hampel filter).

    The allowed distance is threshold x max(sigma, 1.4826 MAD of the history) [A]: the
    history's own spread keeps a current that ramps or steps from being taken for
    outliers. The history holds the original values of the last :data:`GATE_WINDOW` used
    samples (so a real step passes once the window has seen it) and is cleared when a new
    estimate starts. State-free of the model: a wrong model cannot make good currents
    look like outliers.
    """

    def __init__(self, signals: Sequence[str], threshold: float, sigma: float):
        """Gate ``signals`` (the design's currents); threshold 0 or sigma 0: off."""
        self.signals = tuple(signals) if threshold > 0 and sigma > 0 else ()
        self.threshold, self.sigma = threshold, sigma
        self.history: Dict[str, deque] = {s: deque(maxlen=GATE_WINDOW) for s in self.signals}

    def clear(self) -> None:
        """Forget the history (a new estimate starts)."""
        for h in self.history.values():
            h.clear()

    @staticmethod
    def _median(values: Sequence[float]) -> float:
        v = sorted(values)
        n = len(v)
        return v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2

    def gate_one(self, sample: Dict[str, float]) -> int:
        """Replace outliers in one sample (in place); return how many were replaced."""
        hits = 0
        for name in self.signals:
            h = self.history[name]
            v = sample[name]
            if len(h) >= GATE_MIN:
                med = self._median(h)
                dev = abs(v - med)
                # max(sigma, mad) >= sigma: within threshold * sigma it is never an outlier,
                # and the spread (a second sort) is needed only beyond
                if dev > self.threshold * self.sigma:
                    mad = 1.4826 * self._median([abs(x - med) for x in h])
                    if dev > self.threshold * max(self.sigma, mad):
                        sample[name] = med
                        hits += 1
            h.append(v)
        return hits

    def gate_block(self, sig: Dict[str, np.ndarray], rows: np.ndarray,
                   fresh: bool) -> np.ndarray:
        """Replace outliers in the rows of a block (one run of used samples), as gate_one.

        ``fresh``: the run starts a new estimate (empty history). Returns the number of
        replacements per row.
        """
        hits = np.zeros(len(rows), dtype=int)
        if fresh:
            self.clear()
        for name in self.signals:
            h = self.history[name]
            v = np.asarray(sig[name], dtype=float)[rows]
            past = np.array(list(h), dtype=float)
            full = np.concatenate([np.full(GATE_WINDOW - len(past), np.nan), past, v])
            windows = np.lib.stride_tricks.sliding_window_view(full[:-1], GATE_WINDOW)
            count = np.sum(np.isfinite(windows), axis=1)
            with np.errstate(all='ignore'), _quiet():
                med = np.nanmedian(windows, axis=1) if len(windows) else np.empty(0)
                mad = 1.4826 * (np.nanmedian(np.abs(windows - med[:, None]), axis=1)
                                if len(windows) else np.empty(0))
            out = (count >= GATE_MIN) & (np.abs(v - med) > self.threshold *
                                         np.maximum(self.sigma, mad))
            if out.any():
                col = np.array(sig[name], dtype=float)
                col[rows[out]] = med[out]
                sig[name] = col
                hits += out
            h.extend(v[-GATE_WINDOW:].tolist())
        return hits


class _quiet:
    """Silence numpy's 'All-NaN slice' RuntimeWarning (the gate counts instead)."""

    def __enter__(self):
        import warnings
        self._w = warnings.catch_warnings()
        self._w.__enter__()
        warnings.simplefilter('ignore', RuntimeWarning)

    def __exit__(self, *exc):
        self._w.__exit__(*exc)


# --------------------------------------------------------------------------- estimator


@dataclass
class EstimateBatch:
    """Estimates of the accepted samples of one ``Estimator.process`` call.

    t [s], states (observer coordinates, N x n), physical (named arrays: velocity
    [rad/s], position [rad], currents [A], load_torque [N*m]), index (which input sample
    each row came from), skipped (input index, reason) pairs, events (input index,
    'gap_reinit' | 'time_jump_reset' | 'init' | 'current_outlier').
    """

    t: np.ndarray
    states: np.ndarray
    physical: Dict[str, np.ndarray]
    index: np.ndarray
    skipped: List[Tuple[int, str]]
    events: List[Tuple[int, str]]


@dataclass
class Counts:
    """What an estimator did (all cumulative).

    accepted samples, skipped reasons, events, missing: samples the stamps say never
    arrived (see :meth:`Estimator.seen`).
    """

    accepted: int = 0
    missing: int = 0
    skipped: Counter = field(default_factory=Counter)
    events: Counter = field(default_factory=Counter)


class Estimator:
    """Validated, policy-driven observer over samples (see the module docstring)."""

    def __init__(self, design: ObserverDesign, limits: Limits = Limits(),
                 monitor: Optional[MonitorSettings] = None, current_noise_std: float = 0.0):
        """Build the observer of ``design`` with the acceptance ``limits``.

        ``monitor``: the residual monitor's settings (None: no monitor);
        current_noise_std [A]: the sigma of the outlier gate.
        """
        self.counts = Counts()
        self._last_seen: Optional[int] = None  # the latest stamp seen [ns] (seen())
        self.last_skip: Optional[str] = None
        self._noise = current_noise_std
        self.design = design
        self.observer = design.make_observer()
        self._monitor_settings = monitor
        self._monitor = ResidualMonitor(monitor) if monitor is not None else None
        self._queued: Tuple[list, list, list] = ([], [], [])  # t, y, x_hat (see monitor)
        self.configure(design, limits, monitor, current_noise_std)

    # ------------------------------------------------------------ configuration
    def configure(self, design: ObserverDesign, limits: Limits,
                  monitor: Optional[MonitorSettings] = None,
                  current_noise_std: Optional[float] = None) -> None:
        """Apply a new design, limits and monitor from the next sample on.

        The estimate is kept when the state dimension stays (a gain or motor parameter
        change): no jump. Adding or removing the load state re-initialises at the next
        sample.
        """
        self._flush()  # the queued residuals belong to the old design
        same = (design.model.name == self.design.model.name and
                design.system.n == self.design.system.n)
        if same:
            self.observer.set_gain(design.G, design.system, design.x0_default())
        else:
            self.observer = design.make_observer()
        self.design = design
        old_clock = getattr(self, 'clock', None)
        self.clock = Clock(limits)
        if old_clock is not None:
            if (old_clock.regular, old_clock.period) == (self.clock.regular, self.clock.period):
                self.clock = old_clock
            else:  # another clock: the next sample starts a new estimate on it
                self.observer.reset()
        self.limits = limits
        if current_noise_std is not None:
            self._noise = current_noise_std
        needs_nonzero = {'series': ['armature_current'],
                         'field': ['field_current']}.get(design.model.name, [])
        if design.model.name in ('current_fed', 'current_filtered') and \
                design.model.params.kind == 'field':
            needs_nonzero = []
        self.rules = Rules(design.model.signals, needs_nonzero, limits)
        currents = [s for s in design.model.signals if s.endswith('current')]
        old = getattr(self, 'gate', None)
        self.gate = OutlierGate(currents, limits.current_outlier_threshold, self._noise)
        if old is not None and old.signals == self.gate.signals:
            self.gate.history = old.history
        if monitor is not None and monitor != self._monitor_settings:
            self._monitor_settings = monitor
            self._monitor = ResidualMonitor(monitor)

    @property
    def monitor(self) -> Optional[ResidualMonitor]:
        """Return the residual monitor, up to date with every accepted sample; or None.

        :meth:`process_one` queues each sample's output and estimate, and the monitor
        takes the queue as one block (:meth:`ResidualMonitor.update`) when it is read, when
        an estimate ends, and every :data:`MONITOR_QUEUE` samples: the same numbers as one
        sample at a time, at a fraction of the cost per sample.
        """
        self._flush()
        return self._monitor

    def _flush(self) -> None:
        t, y, x = self._queued
        if t:
            self._queued = ([], [], [])  # emptied first: _judge reads self.monitor
            self._judge(np.array(t, dtype=float), np.array(y, dtype=float),
                        np.array(x, dtype=float))

    @property
    def required(self) -> Tuple[str, ...]:
        """Return the measured signals the design needs."""
        return self.design.model.signals

    @property
    def accepted(self) -> int:
        """Return how many samples were used."""
        return self.counts.accepted

    @property
    def events(self) -> Counter:
        """Return the event counts."""
        return self.counts.events

    def reset(self) -> None:
        """Forget the estimate; the next good sample initialises it."""
        self.observer.reset()
        self.counts.events['reset'] += 1

    def seen(self, ns) -> None:
        """Count the samples missing before stamp(s) ns [integer ns; an int or an array].

        The stream calls it for every message that makes or would make a sample, used or
        skipped, so a step over 1.5 ``limits.sample_period`` between two of them means
        samples that never arrived: lost in transport, in the driver, or to an overloaded
        machine. Steps over ``limits.max_gap`` are silences (event ``gap_reinit``), not
        counted; a stamp behind the last one counts nothing and, when
        ``limits.backward_reset`` behind, restarts the count from it. Integer nanoseconds,
        so that the live and the offline path (and any time origin) count alike.
        """
        lim = self.limits
        last = self._last_seen
        if not isinstance(ns, np.ndarray):
            if last is None or ns > last:
                if last is not None and (ns - last) * 1e-9 <= lim.max_gap:
                    self.counts.missing += int(missing_samples((ns - last) * 1e-9,
                                                               lim.sample_period))
                self._last_seen = ns
            elif (last - ns) * 1e-9 > lim.backward_reset:
                self._last_seen = ns
            return
        if not len(ns):
            return
        full = np.asarray(ns, dtype=np.int64)
        if last is not None:
            full = np.concatenate([np.array([last], dtype=np.int64), full])
        d = np.diff(full)
        if np.all(d > 0):
            dt = d * 1e-9
            self.counts.missing += int(missing_samples(dt[dt <= lim.max_gap],
                                                       lim.sample_period, np).sum())
            self._last_seen = int(full[-1])
            return
        for k in np.asarray(ns, dtype=np.int64).tolist():
            self.seen(k)

    def _skipped(self, reason: str) -> None:
        self.counts.skipped[reason] += 1
        self.last_skip = reason

    def _last_stamp(self) -> Optional[float]:
        """Return the stamp [s] of the last sample stepped to (None: no estimate)."""
        return self.clock.stamp if self.observer.t is not None else None

    def _new_estimate(self, t: float, label: str) -> None:
        self.observer.reset()
        self.clock.restart()
        self.gate.clear()
        self.counts.events[label] += 1
        if self._monitor is not None:
            self.monitor.new_estimate(t)

    # ------------------------------------------------------------ the definition
    def process_one(self, sample: Dict[str, float]) -> Optional[Dict[str, float]]:
        """Estimate from one sample of plain floats: the definition (module docstring).

        Return the physical estimate, or None when the sample is skipped (counted).
        ``sample`` is not changed.
        """
        reason = self.rules.first_failure(sample)
        if reason is None:
            action, label = policy(sample['t'], self._last_stamp(), self.limits)
            if action == 'skip':
                reason = label
        if reason is not None:
            self._skipped(reason)
            return None
        if action == 'new':
            self._new_estimate(sample['t'], label)
        if self.gate.signals:
            sample = dict(sample)
            hits = self.gate.gate_one(sample)
            if hits:
                self.counts.events['current_outlier'] += hits
        obs = self.observer
        try:
            y, u, tau = self.design.model.measure_one(sample)
            s = obs.step_one(self.clock.time(sample['t']), y, u, tau)
            phys = self.design.physical_one(s, sample)
            finite = all(map(math.isfinite, phys.values())) and all(map(math.isfinite, s))
        except (ArithmeticError, ValueError):  # math.exp overflow where numpy gives inf
            finite = False
        if not finite:
            self._skipped('nonfinite_estimate')
            obs.reset()
            return None
        if self._monitor is not None:
            t_queue, y_queue, x_queue = self._queued
            t_queue.append(sample['t'])
            y_queue.append(y)
            x_queue.append(s)
            if len(t_queue) >= MONITOR_QUEUE:
                self._flush()
        self.counts.accepted += 1
        return phys

    # ------------------------------------------------------------ its vectorisation
    def process(self, sig: Dict[str, np.ndarray]) -> EstimateBatch:
        """Run :meth:`process_one`'s semantics over N samples: sig['t'] [s] and the arrays."""
        sig = {k: np.array(np.atleast_1d(v), dtype=float) for k, v in sig.items()}
        t = sig['t']
        N = len(t)
        n = self.design.system.n
        reasons = self.rules.failures(sig, N)
        skipped: List[Tuple[int, str]] = [(k, r) for k, r in enumerate(reasons)
                                          if r is not None]
        events: List[Tuple[int, str]] = []
        valid = np.array([r is None for r in reasons], dtype=bool)
        rows_out, index_out = [], []
        start = 0
        t_last = self._last_stamp()
        while start < N:
            steps, _ = plan(t[start:], valid[start:], t_last, self.limits)
            # runs of used samples: each 'new' starts one
            runs: List[Tuple[bool, str, List[int]]] = []
            planned_skips: List[Tuple[int, str]] = []
            for j, st in enumerate(steps):
                if st is None:
                    continue
                k = start + j
                action, label = st
                if action == 'skip':
                    planned_skips.append((k, label))
                elif action == 'new':
                    runs.append((True, label, [k]))
                elif runs:
                    runs[-1][2].append(k)
                else:
                    runs.append((False, '', [k]))
            restart = None
            for fresh, label, idx in runs:
                idx = np.asarray(idx)
                if fresh:
                    self._new_estimate(float(t[idx[0]]), label)
                    events.append((int(idx[0]), label))
                states, phys, ok, Y, hits = self._run(sig, idx, fresh)
                bad = np.flatnonzero(~ok)
                if len(bad):  # as process_one: skip the first, restart at the next
                    j = int(bad[0])
                    keep = idx[:j]
                    self._gated(idx[:j + 1], hits[:j + 1], events)  # the failed one was gated
                    self.observer.reset()
                    rows_out.append((states[:j], {k: v[:j] for k, v in phys.items()}))
                    index_out.append(keep)
                    self._judge(t[keep], Y[:j], states[:j])
                    skipped.append((int(idx[j]), 'nonfinite_estimate'))
                    restart = int(idx[j]) + 1
                    break
                rows_out.append((states, phys))
                index_out.append(idx)
                self._gated(idx, hits, events)
                self._judge(t[idx], Y, states)
            # the time policy's skips stand up to a restart; past it, the plan is redone
            skipped += [sk for sk in planned_skips if restart is None or sk[0] < restart]
            if restart is None:
                break
            start, t_last = restart, None
        for _, reason in skipped:
            self._skipped(reason)
        index = np.concatenate(index_out) if index_out else np.empty(0, dtype=int)
        states = np.vstack([r[0] for r in rows_out]) if rows_out else np.empty((0, n))
        physical: Dict[str, np.ndarray] = {}
        if rows_out:
            for key in rows_out[0][1]:
                physical[key] = np.concatenate([r[1][key] for r in rows_out])
        self.counts.accepted += len(index)
        return EstimateBatch(t=t[index], states=states, physical=physical, index=index,
                             skipped=sorted(skipped), events=events)

    def _run(self, sig, idx: np.ndarray, fresh: bool):
        """Gate, measure and step one run of used samples.

        Return states, physical, ok, Y and the gate's replacements per row. ``sig`` is
        not changed: the gate works on the run's own copy, so that a restart after a
        non-finite estimate sees the original values, as :meth:`process_one` does.
        """
        part = {name: sig[name][idx] for name in self.required}
        if 'load_torque' in sig:
            part['load_torque'] = sig['load_torque'][idx]
        hits = self.gate.gate_block(part, np.arange(len(idx)), fresh) if self.gate.signals \
            else np.zeros(len(idx), dtype=int)
        Y, U, tau = self.design.model.measurements(part)
        with np.errstate(all='ignore'):
            states = self.observer.run(self.clock.times(sig['t'][idx]), Y, U, tau)
            phys = self.design.physical(states, part)
        ok = np.all(np.isfinite(states), axis=1)
        for v in phys.values():
            ok &= np.isfinite(v)
        return states, phys, ok, Y, hits

    def _gated(self, idx: np.ndarray, hits: np.ndarray, events: list) -> None:
        """Count the gate's replacements in the rows of idx that were used (or failed)."""
        for k, h in zip(idx.tolist(), hits.tolist()):
            events.extend([(k, 'current_outlier')] * h)
        if hits.any():
            self.counts.events['current_outlier'] += int(hits.sum())

    def _judge(self, t: np.ndarray, Y: np.ndarray, states: np.ndarray) -> None:
        if self._monitor is not None and len(t):
            self.monitor.update(t, Y - states @ self.design.system.C.T)
