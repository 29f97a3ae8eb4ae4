"""From measured samples to estimates: validation, time policies and the observer.

This is the one code path that both the live node and offline replay use:

* :class:`SampleAssembler` joins signals that arrive on separate topics: a
  *trigger* signal (the joint position, or the armature current for the
  sensorless motor) makes a sample from the latest value of every other
  signal (zero-order hold), in arrival order.
* :class:`Estimator` checks each sample (finite, within limits, away from
  the singular points of the coordinate change), applies the time policy
  (duplicate or backwards stamps skipped, a long backwards jump resets, a gap
  longer than ``max_gap`` re-initialises rather than extrapolates) and runs
  the observer over each contiguous run of good samples at once.

Every sample is either used (a step or a re-initialisation) or skipped with
a counted reason; nothing is dropped silently, nothing non-finite comes out.
"""

from collections import Counter
from dataclasses import dataclass
import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from .design import ObserverDesign


@dataclass(frozen=True)
class Limits:
    """Sample acceptance limits (SI units).

    max_abs_position [rad], max_abs_current [A], max_abs_voltage [V],
    max_abs_load_torque [N*m]: larger magnitudes are skipped as absurd.
    min_abs_current [A]: the series motor takes ln|i| and the field
    controlled motor divides by iw; samples closer to 0 are skipped.
    max_gap [s]: after a longer silence the estimate is re-initialised.
    backward_reset [s]: a stamp this far behind the last one (a bag that
    loops) resets the estimate; a smaller step back is skipped.
    stale_timeout [s]: a held signal older than this is not used.
    """

    max_abs_position: float = 1.0e6
    max_abs_current: float = 1.0e4
    max_abs_voltage: float = 1.0e4
    max_abs_load_torque: float = 1.0e5
    min_abs_current: float = 1.0e-3
    max_gap: float = 0.5
    backward_reset: float = 1.0
    stale_timeout: float = 0.5

    def __post_init__(self):
        """Check that every limit is a positive finite number."""
        for name, value in self.__dict__.items():
            if not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ValueError(f'limits.{name}: {value!r} must be a finite number > 0')

    def magnitude_limit(self, signal: str) -> float:
        """Return the largest magnitude accepted for a named signal."""
        if signal == 'position':
            return self.max_abs_position
        if signal.endswith('current'):
            return self.max_abs_current
        if signal.endswith('voltage'):
            return self.max_abs_voltage
        return self.max_abs_load_torque


class SampleAssembler:
    """Join a trigger signal with the latest values of the held signals.

    ``hold(name, value, t_rx)`` stores a held signal received at t_rx [s];
    ``trigger(t, values, t_rx)`` returns ``(sample, None)`` with every signal,
    or ``(None, reason)`` when a needed held signal has not arrived or is
    stale. Optional signals (the known load torque) default to 0.
    """

    def __init__(self, required: Tuple[str, ...], trigger_signals: Tuple[str, ...],
                 stale_timeout: float, optional: Tuple[str, ...] = ('load_torque',)):
        """Set which signals the trigger carries and which are held."""
        self.trigger_signals = tuple(trigger_signals)
        self.held = tuple(s for s in required if s not in self.trigger_signals)
        self.optional = tuple(optional)
        self.stale_timeout = stale_timeout
        self._latest: Dict[str, Tuple[float, float]] = {}

    def hold(self, name: str, value: float, t_rx: float) -> None:
        """Store the latest value of a held signal."""
        self._latest[name] = (float(value), float(t_rx))

    def age(self, name: str, now: float) -> Optional[float]:
        """Return how old [s] the latest value of a held signal is (None: never)."""
        if name not in self._latest:
            return None
        return now - self._latest[name][1]

    def clear(self) -> None:
        """Forget every held value."""
        self._latest.clear()

    def trigger(self, t: float, values: Dict[str, float], t_rx: float
                ) -> Tuple[Optional[Dict[str, float]], Optional[str]]:
        """Return the assembled sample at time t, or None and the reason it cannot be made."""
        sample = dict(values)
        sample['t'] = t
        for name in self.held:
            if name not in self._latest:
                return None, f'waiting_for:{name}'
            value, rx = self._latest[name]
            if t_rx - rx > self.stale_timeout:
                return None, f'stale:{name}'
            sample[name] = value
        for name in self.optional:
            if name in self._latest and t_rx - self._latest[name][1] <= self.stale_timeout:
                sample[name] = self._latest[name][0]
            else:
                sample.setdefault(name, 0.0)
        return sample, None


@dataclass
class EstimateBatch:
    """Estimates of the accepted samples of one ``Estimator.process`` call.

    t [s], states (observer coordinates, N x n), physical (named arrays: velocity
    [rad/s], position [rad], currents [A], load_torque [N*m]), index (which input
    sample each row came from), skipped (input index, reason) pairs, events
    (input index, 'gap_reinit' | 'time_jump_reset' | 'init').
    """

    t: np.ndarray
    states: np.ndarray
    physical: Dict[str, np.ndarray]
    index: np.ndarray
    skipped: List[Tuple[int, str]]
    events: List[Tuple[int, str]]


class Estimator:
    """Validated, policy-driven observer over samples (see the module docstring)."""

    def __init__(self, design: ObserverDesign, limits: Limits = Limits()):
        """Build the observer of ``design`` with the acceptance ``limits``."""
        self._limits = limits
        self.counts: Counter = Counter()
        self.events: Counter = Counter()
        self.accepted = 0
        self.last_skip: Optional[str] = None
        self._set(design)

    @property
    def limits(self) -> Limits:
        """Return the acceptance limits."""
        return self._limits

    @limits.setter
    def limits(self, limits: Limits) -> None:
        self._limits = limits
        self._rules_cache = self.rules()

    def _set(self, design: ObserverDesign) -> None:
        self.design = design
        self._set_guards(design)
        self.observer = design.make_observer()

    def set_design(self, design: ObserverDesign) -> None:
        """Apply a new design from the next sample on, keeping the estimate where possible.

        The estimate is kept when the state dimension stays (a gain or motor
        parameter change): no jump. Adding or removing the load state
        re-initialises at the next sample.
        """
        same_size = (design.model.name == self.design.model.name and
                     design.system.n == self.design.system.n)
        if same_size:
            self.observer.set_gain(design.G, design.system, design.x0_default())
            self.design = design
            self._set_guards(design)
        else:
            self._set(design)

    def _set_guards(self, design: ObserverDesign) -> None:
        # the coordinate changes take ln|i| (series) or divide by iw (field)
        self._needs_nonzero = {'series': ['armature_current'],
                               'field': ['field_current']}.get(design.model.name, [])
        self._rules_cache = self.rules()

    def reset(self) -> None:
        """Forget the estimate; the next good sample initialises it."""
        self.observer.reset()
        self.events['reset'] += 1

    @property
    def required(self) -> Tuple[str, ...]:
        """Return the measured signals the design needs."""
        return self.design.model.signals

    def rules(self) -> List[Tuple[str, str, float]]:
        """Return the sample checks in order: (signal, kind, bound).

        The first check a sample fails is its reason. kind: 'missing',
        'nonfinite', 'out_of_range' (|v| > bound) or 'near_zero' (|v| < bound).
        One list serves the batch and the single-sample check.
        """
        out = [('t', 'nonfinite', 0.0)]
        for name in self.required + ('load_torque',):
            if name != 'load_torque':
                out.append((name, 'missing', 0.0))
            out.append((name, 'nonfinite', 0.0))
            out.append((name, 'out_of_range', self.limits.magnitude_limit(name)))
        for name in self._needs_nonzero:
            out.append((name, 'near_zero', self.limits.min_abs_current))
        return out

    def check(self, sig: Dict[str, np.ndarray]) -> List[Optional[str]]:
        """Return, per sample, None if valid or the reason it is skipped."""
        N = len(np.atleast_1d(sig['t']))
        reasons: List[Optional[str]] = [None] * N
        bad = np.zeros(N, dtype=bool)
        for name, kind, bound in self._rules_cache:
            if kind == 'missing':
                mask = np.full(N, name not in sig)
            elif name not in sig:
                continue  # the optional load torque
            else:
                v = np.asarray(sig[name], dtype=float)
                with np.errstate(invalid='ignore'):
                    if kind == 'nonfinite':
                        mask = ~np.isfinite(v)
                    elif kind == 'out_of_range':
                        mask = np.abs(v) > bound
                    else:  # near_zero
                        mask = np.abs(v) < bound
            if mask.any():  # the usual case: nothing to mark
                for k in np.flatnonzero(mask & ~bad):
                    reasons[k] = f'{kind}:{name}'
                bad |= mask
        return reasons

    def check_one(self, sample: Dict[str, float]) -> Optional[str]:
        """Return None if one sample (plain floats) is valid, else the reason: as :meth:`check`."""
        for name, kind, bound in self._rules_cache:
            if name not in sample:
                if kind == 'missing':
                    return f'missing:{name}'
                continue
            v = sample[name]
            if kind == 'nonfinite':
                if not math.isfinite(v):
                    return f'nonfinite:{name}'
            elif kind == 'out_of_range':
                if abs(v) > bound:
                    return f'out_of_range:{name}'
            elif kind == 'near_zero' and abs(v) < bound:
                return f'near_zero:{name}'
        return None

    def policy(self, t: float, t_last: Optional[float]) -> Tuple[str, Optional[str]]:
        """Return what the time policy does with a valid sample at t [s] after t_last.

        ('skip', reason): 'duplicate_stamp' or 'backwards_stamp' (a step back shorter
        than backward_reset); ('new', event): start a new estimate, event 'init',
        'time_jump_reset' (a longer step back) or 'gap_reinit' (a gap over max_gap);
        ('step', None): continue the estimate.
        """
        if t_last is None:
            return 'new', 'init'
        dt = t - t_last
        if dt == 0:
            return 'skip', 'duplicate_stamp'
        if dt < 0:
            if -dt < self.limits.backward_reset:
                return 'skip', 'backwards_stamp'
            return 'new', 'time_jump_reset'
        if dt > self.limits.max_gap:
            return 'new', 'gap_reinit'
        return 'step', None

    def process_one(self, sample: Dict[str, float]) -> Optional[Dict[str, float]]:
        """Estimate from one sample of plain floats (the live path).

        As :meth:`process` on one sample: return the physical estimate, or None
        when it is skipped (counted).
        """
        reason = self.check_one(sample)
        if reason is None:
            action, label = self.policy(sample['t'], self.observer.t)
            if action == 'skip':
                reason = label
        if reason is not None:
            self._skipped(reason)
            return None
        obs = self.observer
        if action == 'new':
            obs.reset()
            self.events[label] += 1
        try:
            y, u, tau = self.design.model.measure_one(sample)
            s = obs.step_one(sample['t'], y, u, tau)
            phys = self.design.physical_one(s, sample)
            finite = all(math.isfinite(v) for v in phys.values())
        except (ArithmeticError, ValueError):  # math.exp overflow where numpy gives inf
            finite = False
        if not finite:
            self._skipped('nonfinite_estimate')  # see process()
            obs.reset()
            return None
        self.accepted += 1
        return phys

    def _skipped(self, reason: str) -> None:
        self.counts[reason] += 1
        self.last_skip = reason

    def process(self, sig: Dict[str, np.ndarray]) -> EstimateBatch:
        """Run the observer over N samples: sig['t'] [s] and the named signal arrays."""
        sig = {k: np.atleast_1d(np.asarray(v, dtype=float)) for k, v in sig.items()}
        t = sig['t']
        N = len(t)
        if N == 0:
            return EstimateBatch(t=t, states=np.empty((0, self.design.system.n)), physical={},
                                 index=np.empty(0, dtype=int), skipped=[], events=[])
        reasons = self.check(sig)
        skipped: List[Tuple[int, str]] = []
        events: List[Tuple[int, str]] = []
        segments: List[Tuple[bool, List[int]]] = []  # (re-initialise first?, indices)
        obs = self.observer
        t_last = obs.t
        tl = t.tolist()
        for k in range(N):
            if reasons[k] is not None:
                skipped.append((k, reasons[k]))
                continue
            tk = tl[k]
            action, label = self.policy(tk, t_last)
            if action == 'skip':
                skipped.append((k, label))
                continue
            if action == 'new':
                segments.append((True, [k]))
                events.append((k, label))
            elif segments:
                segments[-1][1].append(k)
            else:
                segments.append((False, [k]))
            t_last = tk
        rows, index = [], []
        for reinit, idx in segments:
            idx = np.asarray(idx)
            part = {name: sig[name][idx] for name in self.required}
            if 'load_torque' in sig:
                part['load_torque'] = sig['load_torque'][idx]
            Y, U, tau = self.design.model.measurements(part)
            if reinit:
                obs.reset()
            rows.append(obs.run(t[idx], Y, U, tau))
            index.append(idx)
        n = self.design.system.n
        states = np.vstack(rows) if rows else np.empty((0, n))
        index_arr = np.concatenate(index) if index else np.empty(0, dtype=int)
        used = {name: sig[name][index_arr] for name in self.required}
        physical = self.design.physical(states, used) if len(index_arr) else {}
        ok = np.all(np.isfinite(states), axis=1) if len(states) else np.ones(0, dtype=bool)
        if not np.all(ok):
            # The maths is exact and the inputs are checked, so this should not happen;
            # if it does, never hand out a non-finite estimate: skip and restart.
            for k in index_arr[~ok]:
                skipped.append((int(k), 'nonfinite_estimate'))
            states, index_arr = states[ok], index_arr[ok]
            physical = {k: v[ok] for k, v in physical.items()}
            obs.reset()
        for _, reason in skipped:
            self._skipped(reason)
        for _, event in events:
            self.events[event] += 1
        self.accepted += len(index_arr)
        return EstimateBatch(t=t[index_arr], states=states, physical=physical,
                             index=index_arr, skipped=sorted(skipped), events=events)
