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

from ..errors import FieldError
from ..model.design import ObserverDesign
from ..model.linalg import first_order_filter

CLOCKS = ('stamps', 'regular')
GATE_WINDOW = 7  # values in the outlier gate's median
GATE_MIN = 3  # the gate needs at least this many
BIAS_Z = 4.0  # the implied torque's significance that counts (stds of its noise spread)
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


# --------------------------------------------------------------------------- 5. monitor


@dataclass(frozen=True)
class MonitorSettings:
    """The residual monitor's reference and thresholds.

    residual_std: the noise-predicted std of each output residual (observer coordinates);
    window [s]: time constant of the averages (counted in nominal sample periods);
    ratio: the rms residual / predicted above which a sample is inconsistent;
    min_duration [s]: how long it must last to count; settle [s]: residuals are not
    judged this long after a new estimate starts (the initial error decays first);
    torque_per_residual [N*m/rad]: the constant unmodelled torque that leaves a mean
    position residual of 1 rad (0: unknown, e.g. with a load state).
    consistency_window [s], consistency_ratio: the slow check of the noise model itself: a
    ratio over the whole run, or over a window of this length, above consistency_ratio
    says the noise model is too optimistic (the predicted errors too low); velocity_std
    [rad/s]: the predicted velocity error; shares (:class:`dcmotor_observer.model.noise.
    Shares`): what each noise source adds to it and to the residuals, to say by how much.
    """

    residual_std: Tuple[float, ...]
    output_names: Tuple[str, ...]
    window: float = 0.5
    ratio: float = 5.0
    min_duration: float = 0.2
    sample_period: float = 1e-3
    settle: float = 0.5
    torque_per_residual: float = 0.0
    consistency_window: float = 5.0
    consistency_ratio: float = 1.5
    velocity_std: float = math.nan
    shares: Optional[object] = None
    mean_std: Tuple[float, ...] = ()
    torque_signature: Tuple[float, ...] = ()
    velocity_per_torque: float = 0.0


@dataclass
class MonitorState:
    """What the monitor has seen: episodes, time inconsistent, the worst ratio, per output."""

    episodes: int = 0
    inconsistent_time: float = 0.0
    first_time: Optional[float] = None
    max_ratio: float = 0.0
    max_output: str = ''
    implied_torque: float = 0.0
    last_ratio: Tuple[float, ...] = ()
    max_bias: float = 0.0  # the largest |torque the residuals' means imply| / its spread
    bias_torque: float = 0.0  # [N*m] that torque
    bias_velocity: float = 0.0  # [rad/s] the velocity error it leaves
    window_ratio: Tuple[float, ...] = ()  # the slow average's ratio, per output
    max_window_ratio: Tuple[float, ...] = ()  # its largest value once the window filled
    optimistic_time: float = 0.0  # time with the slow ratio above consistency_ratio

    def ratio_over(self, sums: Sequence[float], count: int) -> Tuple[float, ...]:
        """Return the whole-run ratio per output from the sums of squared ratios."""
        return tuple(math.sqrt(x / count) if count else 0.0 for x in sums)


class ResidualMonitor:
    """Averages of the squared normalised residuals, and the inconsistency episodes.

    Per output j, with q = (r_j / residual_std_j)^2: ema <- ema + a (q - ema), a = 1 -
    exp(-sample_period / window), started when the settle time after a new estimate is
    over, bias-corrected (ema / (1 - (1 - a)^count)); the ratio is sqrt of that.

    A residual can also be wrong in its mean while its size stays within the noise (a
    high-gain observer turns an unmodelled torque into a small steady residual and a
    large velocity error): the same average of the signed residuals gives the torque
    they imply (least squares on the residual a constant torque leaves,
    ``torque_signature``, weighted by each mean's predicted spread ``mean_std``), which
    counts when it is over :data:`BIAS_Z` of its spread and leaves a velocity error over
    ``ratio`` x the predicted one.

    A sample is above when the largest ratio exceeds ``ratio`` or the torque counts; a
    run of samples above that lasts ``min_duration`` is an episode, and its time from
    then on counts as inconsistent.
    """

    def __init__(self, settings: MonitorSettings):
        """Start with no history."""
        self.s = settings
        m = len(settings.residual_std)
        self.sigma = np.maximum(np.asarray(settings.residual_std, dtype=float), 1e-300)
        # the moving mean's predicted std (none given: inf, the mean is not judged)
        self.mean_sigma = np.maximum(np.asarray(settings.mean_std, dtype=float), 1e-300) \
            if len(settings.mean_std) == m else np.full(m, math.inf)
        # the torque the means imply: least squares over the outputs, each weighted by
        # its spread (a matched filter for the torque's signature k: r = k d)
        k = np.asarray(settings.torque_signature, dtype=float) \
            if len(settings.torque_signature) == m else np.zeros(m)
        w = k / self.mean_sigma ** 2
        info = float(k @ w)
        self.torque_weights = w / info if info > 0 and math.isfinite(info) else np.zeros(m)
        self.torque_std = 1.0 / math.sqrt(info) if info > 0 and math.isfinite(info) \
            else math.inf
        # it counts when the velocity error it leaves is over `ratio` x the predicted one
        vp = abs(settings.velocity_per_torque)
        self.torque_floor = settings.ratio * settings.velocity_std / vp if vp > 0 and \
            math.isfinite(settings.velocity_std) else math.inf
        self.alpha = -math.expm1(-settings.sample_period / settings.window)
        self.beta = -math.expm1(-settings.sample_period / settings.consistency_window)
        # log(1 - a) of the bias correction; a = 1 (a window below a sample period): -inf
        self._log_a, self._log_b = (math.log1p(-x) if x < 1 else -math.inf
                                    for x in (self.alpha, self.beta))
        self.fill = max(1, int(round(settings.consistency_window / settings.sample_period)))
        self.state = MonitorState(last_ratio=(0.0,) * m, window_ratio=(0.0,) * m,
                                  max_window_ratio=(0.0,) * m)
        self.period = MonitorState(last_ratio=(0.0,) * m)  # since the last diagnostics
        self.sums = [0.0] * m  # of the squared ratios of every judged sample (whole run)
        self.judged = 0
        self._restart(None)
        self._t_prev: Optional[float] = None
        self._above_since: Optional[float] = None
        self._flagged = False

    def run_ratio(self) -> Tuple[float, ...]:
        """Return each output's residual RMS over its prediction, over the whole run."""
        return self.state.ratio_over(self.sums, self.judged)

    def _restart(self, t0: Optional[float]) -> None:
        m = len(self.sigma)
        self._ema = [0.0] * m
        self._slow = [0.0] * m  # the consistency window's average
        self._means = [0.0] * m  # ema of each signed residual (the position's: torque)
        self._count = 0
        self._start = t0

    def new_estimate(self, t0: float) -> None:
        """Restart the averages for an estimate that starts at t0 (after the settle time)."""
        self._restart(t0)
        self._above_since = None
        self._flagged = False

    def reset_period(self) -> None:
        """Start a new diagnostics period."""
        self.period = MonitorState(last_ratio=self.state.last_ratio)

    def _record(self, last_ratio: Sequence[float], max_ratio: float, max_output: int,
                newly: int, first_time: Optional[float], time_added: float,
                implied: Optional[float]) -> None:
        last = tuple(np.asarray(last_ratio, dtype=float).tolist()) \
            if isinstance(last_ratio, np.ndarray) else tuple(last_ratio)
        for st in (self.state, self.period):
            st.last_ratio = last
            if max_ratio > st.max_ratio:
                st.max_ratio = float(max_ratio)
                st.max_output = self.s.output_names[max_output]
            if newly:
                st.episodes += newly
                if st.first_time is None:
                    st.first_time = first_time
            st.inconsistent_time += time_added
            if implied is not None:
                st.implied_torque = implied

    def _slow_record(self, slow_ratio: List[float], time_added: float,
                     filled: bool) -> None:
        st = self.state
        st.window_ratio = tuple(slow_ratio)
        if filled:
            st.max_window_ratio = tuple(map(max, st.max_window_ratio, slow_ratio))
        st.optimistic_time += time_added

    def update(self, t: np.ndarray, R: np.ndarray) -> None:
        """Take the residuals of a run of accepted samples of one estimate (N x m).

        The recursion of the class docstring over the block: the averages by a
        first-order filter, the episodes by run lengths. Cut anywhere, a run gives the
        same result: one sample at a time or all at once (test_estimator).
        """
        N = len(t)
        if N == 0:
            return
        prev = np.concatenate([[self._t_prev if self._t_prev is not None else t[0]], t[:-1]])
        dt = t - prev
        self._t_prev = float(t[-1])
        judged = np.ones(N, dtype=bool) if self._start is None else \
            (t - self._start >= self.s.settle)
        if not judged.any():
            self._above_since, self._flagged = None, False
            return
        first = int(np.argmax(judged))  # settle ends within or before the block
        tj, Rj, dtj = t[first:], R[first:], dt[first:]
        a, bb = self.alpha, self.beta
        Q = (Rj / self.sigma) ** 2
        ema = first_order_filter(np.full(Q.shape[1], 1.0 - a), a * Q, np.asarray(self._ema))
        slow = first_order_filter(np.full(Q.shape[1], 1.0 - bb), bb * Q,
                                  np.asarray(self._slow))
        means = first_order_filter(np.full(Q.shape[1], 1.0 - a), a * Rj, np.asarray(self._means))
        mean = means[:, 0]
        torque = means @ self.torque_weights
        bias = np.abs(torque) / self.torque_std
        bias[np.abs(torque) <= self.torque_floor] = 0.0  # within what the velocity can take
        count = self._count + np.arange(1, len(tj) + 1)
        ratio = np.sqrt(ema / -np.expm1(count * self._log_a)[:, None])
        slow_ratio = np.sqrt(slow / -np.expm1(count * self._log_b)[:, None])
        filled = count >= self.fill
        over = filled & (np.max(slow_ratio, axis=1) > self.s.consistency_ratio)
        self.sums = [x + float(v) for x, v in zip(self.sums, Q.sum(axis=0))]
        self.judged += len(tj)
        peak_slow = np.max(slow_ratio[filled], axis=0) if filled.any() else None
        self._slow_record(slow_ratio[-1].tolist(), float(np.sum(dtj[over])), False)
        if peak_slow is not None:
            self.state.max_window_ratio = tuple(max(a_, float(b_)) for a_, b_ in
                                                zip(self.state.max_window_ratio, peak_slow))
        self._ema, self._means, self._count = ema[-1].tolist(), means[-1].tolist(), \
            int(count[-1])
        self._slow = slow[-1].tolist()
        peak = np.max(ratio, axis=1)
        bias_peak = bias
        newly, qualifies = self._episodes(tj, (peak > self.s.ratio) |
                                          (bias_peak > BIAS_Z), first)
        k = int(np.argmax(peak))
        q_idx = np.flatnonzero(qualifies)
        self._record(ratio[-1], float(peak[k]), int(np.argmax(ratio[k])), int(newly.sum()),
                     float(tj[np.argmax(newly)]) if newly.any() else None,
                     float(np.sum(dtj[qualifies])),
                     self.s.torque_per_residual * float(mean[q_idx[-1]]) if len(q_idx)
                     else None)
        kb = int(np.argmax(bias))
        for st in (self.state, self.period):
            if bias[kb] > st.max_bias:
                st.max_bias, st.bias_torque = float(bias[kb]), float(torque[kb])
                st.bias_velocity = abs(float(torque[kb]) * self.s.velocity_per_torque)

    def _episodes(self, tj: np.ndarray, above: np.ndarray, first: int):
        """Return (newly, qualifies) per sample: an episode starts, the time counts.

        ``above``: the sample's ratio or mean is over the threshold; a run of such
        samples qualifies once it has lasted min_duration (a run carried from the last
        block continues when the block starts judged, ``first`` == 0).
        """
        run_start = self._above_since if first == 0 else None
        starts = above & ~np.concatenate([[run_start is not None], above[:-1]])
        run_id = np.cumsum(starts)
        anchor = np.concatenate([[run_start if run_start is not None else np.nan],
                                 tj[starts]])
        start_t = anchor[run_id]
        qualifies = above & (tj - start_t >= self.s.min_duration)
        carried_flag = self._flagged and first == 0 and run_start is not None
        newly = qualifies & ~np.concatenate([[False], qualifies[:-1]])
        if carried_flag and len(newly) and above[0]:
            newly[0] = False  # that run was counted already
        if above[-1]:
            self._above_since = float(start_t[-1])
            self._flagged = bool(qualifies[-1]) or carried_flag
        else:
            self._above_since, self._flagged = None, False
        return newly, qualifies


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
            self._queued = ([], [], [])
            Y = np.array(y, dtype=float)
            self._monitor.update(np.array(t, dtype=float),
                                 Y - np.array(x, dtype=float) @ self.design.system.C.T)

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
