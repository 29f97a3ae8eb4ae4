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

"""The checks of a sample and the outlier gate: each rule written once, for a float or arrays.

:class:`Rules` holds the checks in their order; :meth:`Rules.passes` is the one formula of
acceptance (plain comparisons, so it takes a sample of floats, the live node's, or of
arrays, the replay's), and :meth:`Rules.reasons` names the first failed rule of each
rejected sample. :class:`OutlierGate` decides with one formula (:meth:`OutlierGate.outlier`)
over the median and spread of each current's last used values; :meth:`OutlierGate.screen`
takes one sample, :meth:`OutlierGate.screen_run` a run of them (the windows side by side).
"""

from collections import deque
from dataclasses import dataclass
import sys
from typing import Dict, List, Mapping, Optional, Sequence, Tuple
import warnings

import numpy as np

from .limits import Limits

GATE_WINDOW = 7  # values in the outlier gate's median
GATE_MIN = 3  # the gate needs at least this many
MAD_SCALE = 1.4826  # the MAD of a normal sample, in stds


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

    def fails(self, v: np.ndarray) -> np.ndarray:
        """Return where values v [the signal's unit] fail the rule."""
        if self.kind == 'nonfinite':
            return ~np.isfinite(v)
        if self.kind == 'out_of_range':
            return np.abs(v) > self.bound
        return np.abs(v) < self.bound  # near_zero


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
        # the same rules as bounds lo <= |v| <= hi per signal: NaN fails both, inf the
        # upper one (a finite number even where a limit is not), t: finite
        low = {r.signal: r.bound for r in rules if r.kind == 'near_zero'}
        high = {r.signal: min(r.bound, sys.float_info.max) for r in rules
                if r.kind == 'out_of_range'}
        high['t'] = sys.float_info.max
        self._bounds = tuple((name, low.get(name, 0.0), high[name])
                             for name in dict.fromkeys(('t',) + self.required + tuple(low)))
        self._load_bound = high['load_torque']

    def passes(self, sample: Mapping):
        """Return whether a sample passes every rule: a bool for floats, an array for arrays.

        The one formula of acceptance. A needed signal that is absent raises KeyError
        (:meth:`reasons` names it).
        """
        ok = True
        for name, lo, hi in self._bounds:
            a = abs(sample[name])
            ok = ok & (lo <= a) & (a <= hi)
        load = sample.get('load_torque')
        if load is not None:
            ok = ok & (abs(load) <= self._load_bound)
        return ok

    def reason(self, sample: Mapping[str, float]) -> Optional[str]:
        """Return the reason one sample of floats is skipped, or None (it passes)."""
        try:
            if self.passes(sample):
                return None
        except KeyError:  # a missing signal: screen names it
            pass
        return self.screen({k: np.array([v], dtype=float) for k, v in sample.items()},
                           1)[1][0][1]

    def screen(self, sig: Mapping[str, np.ndarray], N: int
               ) -> Tuple[np.ndarray, List[Tuple[int, str]]]:
        """Return which of N samples (arrays) pass, and (index, reason) of the others."""
        try:
            with np.errstate(invalid='ignore'):
                valid = np.broadcast_to(self.passes(sig), (N,)).copy()
        except KeyError:  # a needed signal is absent: every sample fails (named below)
            valid = np.zeros(N, dtype=bool)
        bad = np.flatnonzero(~valid)
        if not len(bad):
            return valid, []
        found = self.reasons({k: v[bad] for k, v in sig.items()}, len(bad))
        return valid, list(zip(bad.tolist(), found))

    def reasons(self, sig: Mapping[str, np.ndarray], N: int) -> List[Optional[str]]:
        """Return, per sample of the arrays, the first rule it fails (None: it passes)."""
        out: List[Optional[str]] = [None] * N
        bad = np.zeros(N, dtype=bool)
        with np.errstate(invalid='ignore'):
            for rule in self.rules:
                if rule.signal not in sig:
                    if rule.kind != 'missing':
                        continue  # the optional load torque
                    mask = np.ones(N, dtype=bool)
                elif rule.kind == 'missing':
                    continue
                else:
                    mask = rule.fails(sig[rule.signal])
                new = mask & ~bad
                if new.any():  # the usual case: nothing to mark
                    for k in np.flatnonzero(new):
                        out[k] = rule.reason
                    bad |= mask
        return out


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

    def outlier(self, distance, spread, count):
        """Return whether a value this distance [A] from its window's median is an outlier.

        The one formula of the gate, for floats or arrays: spread [A] is 1.4826 times the
        window's MAD, count the window's values. Within threshold x sigma a value is never
        an outlier, whatever the spread (so :meth:`screen` computes the spread only beyond).
        """
        limit = self.threshold * self.sigma
        return (count >= GATE_MIN) & (distance > limit) & (distance > self.threshold * spread)

    @staticmethod
    def _median(values: Sequence[float]) -> float:
        v = sorted(values)
        n = len(v)
        return v[n // 2] if n % 2 else (v[n // 2 - 1] + v[n // 2]) / 2

    def screen(self, sample: Dict[str, float]) -> int:
        """Replace outliers in one sample of floats (in place); return how many."""
        hits = 0
        for name in self.signals:
            h = self.history[name]
            v = sample[name]
            if len(h) >= GATE_MIN:
                med = self._median(h)
                dev = abs(v - med)
                if dev > self.threshold * self.sigma:  # else never one (see outlier)
                    spread = MAD_SCALE * self._median([abs(x - med) for x in h])
                    if self.outlier(dev, spread, len(h)):
                        sample[name] = med
                        hits += 1
            h.append(v)
        return hits

    def screen_run(self, part: Dict[str, np.ndarray], fresh: bool) -> np.ndarray:
        """Replace outliers in a run of used samples (arrays, in place), as :meth:`screen`.

        Each sample's window is the history and the run's values before it, side by side.
        ``fresh``: the run starts a new estimate (empty history). Returns the number of
        replacements per sample.
        """
        n = len(next(iter(part.values())))
        hits = np.zeros(n, dtype=int)
        if fresh:
            self.clear()
        for name in self.signals:
            h = self.history[name]
            v = np.asarray(part[name], dtype=float)
            past = np.array(list(h), dtype=float)
            full = np.concatenate([np.full(GATE_WINDOW - len(past), np.nan), past, v])
            windows = np.lib.stride_tricks.sliding_window_view(full[:-1], GATE_WINDOW)
            count = np.sum(np.isfinite(windows), axis=1)
            with np.errstate(all='ignore'), warnings.catch_warnings():
                warnings.simplefilter('ignore', RuntimeWarning)  # all-NaN: count says so
                med = np.nanmedian(windows, axis=1) if n else np.empty(0)
                spread = MAD_SCALE * (np.nanmedian(np.abs(windows - med[:, None]), axis=1)
                                      if n else np.empty(0))
            out = self.outlier(np.abs(v - med), spread, count)
            if out.any():
                col = v.copy()
                col[out] = med[out]
                part[name] = col
                hits += out
            h.extend(v[-GATE_WINDOW:].tolist())
        return hits
