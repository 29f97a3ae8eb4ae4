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

:meth:`Estimator.update` is the definition, one sample of plain floats at a time (the
live node runs it per message). In order:

1. **checks** (:class:`~.checks.Rules`): the first failed rule is the skip reason:
   ``missing:<signal>``, ``nonfinite:<signal>``, ``out_of_range:<signal>`` (beyond
   ``limits.max_abs_*``), ``near_zero:<signal>`` (series ln|i|, field division by iw);
2. **time policy** (:func:`~.timing.step_kind`): ``duplicate_stamp`` and
   ``backwards_stamp`` are skipped; a step back longer than ``limits.backward_reset`` (a
   bag that loops) or a gap longer than ``limits.max_gap`` starts a new estimate (events
   ``time_jump_reset``, ``gap_reinit``; the first sample: ``init``);
3. **current outliers** (:class:`~.checks.OutlierGate`): a current further than
   ``limits.current_outlier_threshold`` noise stds from the median of its last 7 used
   values is replaced by that median (event ``current_outlier``; the sample is used);
4. **the observer step** (:meth:`Observer.step_one`), and the physical estimate; a
   non-finite state or estimate (an overflowing exp, say) is skipped as
   ``nonfinite_estimate`` and the estimate restarts at the next sample;
5. **the residual monitor** (:class:`ResidualMonitor`): the output residuals y - C x_hat
   against their noise-predicted size; a sustained excess is an inconsistency (a wrong
   model, an unmodelled torque), reported, never hidden. Its recursion is written once,
   over blocks; the per-sample path queues the residuals (:attr:`Estimator.monitor`).

:meth:`Estimator.process` drives the same decisions over arrays (the replay, the
simulation): the same acceptance formula and rule list, the same time-policy formula, the
same gate formula over the same windows, and the one exact LTI recurrence of the observer
(:meth:`Observer.run`); a restart after a non-finite estimate re-plans the rest exactly
as the live path would. A property test holds the two equal on fuzzed samples
(test_estimator).
"""

from collections import Counter
from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Tuple

import numpy as np

from .checks import OutlierGate, Rules
from .limits import Limits
from .monitor import MonitorSettings, ResidualMonitor
from .timing import Clock, missing_before, plan, policy
from ..model.design import ObserverDesign

__all__ = ['Counts', 'EstimateBatch', 'Estimator', 'MONITOR_QUEUE']

MONITOR_QUEUE = 256  # accepted samples the monitor takes at once (Estimator.monitor)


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

        :meth:`update` queues each sample's output and estimate, and the monitor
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
        missing, self._last_seen = missing_before(ns, self._last_seen, self.limits)
        self.counts.missing += missing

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
    def update(self, sample: Dict[str, float]) -> Optional[Dict[str, float]]:
        """Estimate from one sample of plain floats: the definition (module docstring).

        Return the physical estimate, or None when the sample is skipped (counted).
        ``sample`` is not changed.
        """
        reason = self.rules.reason(sample)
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
            hits = self.gate.screen(sample)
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
        """Run :meth:`update`'s decisions over N samples: sig['t'] [s] and the arrays."""
        sig = {k: np.array(np.atleast_1d(v), dtype=float) for k, v in sig.items()}
        t = sig['t']
        valid, skipped = self.rules.screen(sig, len(t))
        events: List[Tuple[int, str]] = []
        pieces: List[Tuple[np.ndarray, Dict[str, np.ndarray], np.ndarray]] = []
        start, t_last = 0, self._last_stamp()
        while start < len(t):
            steps, _ = plan(t[start:], valid[start:], t_last, self.limits)
            runs, planned_skips = _runs(steps, start)
            restart = self._process_runs(sig, runs, pieces, skipped, events)
            # the time policy's skips stand up to a restart; past it, the plan is redone
            skipped += [sk for sk in planned_skips if restart is None or sk[0] < restart]
            if restart is None:
                break
            start, t_last = restart, None
        for _, reason in skipped:
            self._skipped(reason)
        index = np.concatenate([p[2] for p in pieces]) if pieces else np.empty(0, dtype=int)
        n = self.design.system.n
        states = np.vstack([p[0] for p in pieces]) if pieces else np.empty((0, n))
        physical = {key: np.concatenate([p[1][key] for p in pieces])
                    for key in (pieces[0][1] if pieces else ())}
        self.counts.accepted += len(index)
        return EstimateBatch(t=t[index], states=states, physical=physical, index=index,
                             skipped=sorted(skipped), events=events)

    def _process_runs(self, sig, runs, pieces: list, skipped: list, events: list
                      ) -> Optional[int]:
        """Estimate each run of used samples; return where to restart (None: all done).

        As :meth:`update`: at a non-finite estimate the sample is skipped and the
        estimate restarts at the next one.
        """
        t = sig['t']
        for fresh, label, idx in runs:
            idx = np.asarray(idx)
            if fresh:
                self._new_estimate(float(t[idx[0]]), label)
                events.append((int(idx[0]), label))
            states, phys, ok, Y, hits = self._run(sig, idx, fresh)
            bad = np.flatnonzero(~ok)
            j = int(bad[0]) if len(bad) else len(idx)
            self._gated(idx[:j + 1], hits[:j + 1], events)  # a failed one was gated too
            pieces.append((states[:j], {k: v[:j] for k, v in phys.items()}, idx[:j]))
            self._judge(t[idx[:j]], Y[:j], states[:j])
            if len(bad):
                self.observer.reset()
                skipped.append((int(idx[j]), 'nonfinite_estimate'))
                return int(idx[j]) + 1
        return None

    def _run(self, sig, idx: np.ndarray, fresh: bool):
        """Gate, measure and step one run of used samples.

        Return states, physical, ok, Y and the gate's replacements per row. ``sig`` is
        not changed: the gate works on the run's own copy, so that a restart after a
        non-finite estimate sees the original values, as :meth:`update` does.
        """
        part = {name: sig[name][idx] for name in self.required}
        if 'load_torque' in sig:
            part['load_torque'] = sig['load_torque'][idx]
        hits = self.gate.screen_run(part, fresh) if self.gate.signals \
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


def _runs(steps: list, start: int):
    """Split a plan into runs of used samples, each 'new' step starting one.

    Return the runs (fresh, event label, input indices from ``start``) and the time
    policy's skips (index, reason).
    """
    runs: List[Tuple[bool, str, List[int]]] = []
    skips: List[Tuple[int, str]] = []
    for j, st in enumerate(steps):
        if st is None:
            continue
        k = start + j
        action, label = st
        if action == 'skip':
            skips.append((k, label))
        elif action == 'new':
            runs.append((True, label, [k]))
        elif runs:
            runs[-1][2].append(k)
        else:
            runs.append((False, '', [k]))
    return runs, skips
