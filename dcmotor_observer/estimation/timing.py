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

"""The time policy, the regular clock, and the samples the stamps say are missing.

:func:`step_kind` is the one formula of the time policy (plain comparisons, for a float
or an array of stamp steps); :func:`policy` reads it for one sample, :func:`plan` for an
array (side by side up to the first skipped sample, whose stamp the next step does not
start from; one by one after it). :func:`missing_before` counts lost samples, written
once over ``xp`` (:func:`missing_samples`).
"""

import math
from typing import List, Optional, Tuple

import numpy as np

from .limits import Limits

# what a valid sample's stamp step dt means (step_kind), and what the estimator does
STEP, GAP, DUPLICATE, BACKWARDS, JUMP = range(5)
ACTIONS: Tuple[Tuple[str, Optional[str]], ...] = (
    ('step', None), ('new', 'gap_reinit'), ('skip', 'duplicate_stamp'),
    ('skip', 'backwards_stamp'), ('new', 'time_jump_reset'))
INIT = ('new', 'init')  # the first sample of an estimate


def step_kind(dt, limits: Limits):
    """Return what a stamp step dt [s] after the last used sample is: the time policy.

    STEP; GAP (dt over ``max_gap``: a new estimate); DUPLICATE (dt = 0, skipped);
    BACKWARDS (a step back shorter than ``backward_reset``, skipped); JUMP (a longer step
    back, a bag that loops: a new estimate). The kinds exclude each other, so their sum
    is the one that holds: an int for a float dt, an int array for an array.
    """
    back, reset = dt < 0, limits.backward_reset
    return ((dt > limits.max_gap) * GAP + (dt == 0) * DUPLICATE +
            (back & (-dt < reset)) * BACKWARDS + (back & (-dt >= reset)) * JUMP)


def policy(t: float, t_last: Optional[float], limits: Limits) -> Tuple[str, Optional[str]]:
    """Return what the time policy does with a valid sample at t [s] after t_last.

    ('skip', reason): 'duplicate_stamp' or 'backwards_stamp'; ('new', event): start a new
    estimate, event 'init' (no last sample), 'time_jump_reset' or 'gap_reinit';
    ('step', None): continue (see :func:`step_kind`).
    """
    return INIT if t_last is None else ACTIONS[step_kind(t - t_last, limits)]


def plan(t: np.ndarray, valid: np.ndarray, t_last: Optional[float], limits: Limits
         ) -> Tuple[List[Tuple[str, Optional[str]]], Optional[float]]:
    """Return :func:`policy` for every sample of an array (invalid ones: None) and t_last.

    Each step starts from the last sample not skipped: until the first skip that is the
    previous valid sample, so those steps are judged side by side; after it, one by one.
    """
    idx = np.flatnonzero(valid)
    out: List = [None] * len(t)
    if len(idx) == 0:
        return out, t_last
    tv = t[idx]
    prev = np.concatenate([[t_last if t_last is not None else math.nan], tv[:-1]])
    kinds = step_kind(tv - prev, limits)
    skips = np.flatnonzero((kinds == DUPLICATE) | (kinds == BACKWARDS))
    m = int(skips[0]) if len(skips) else len(idx)
    for k, kind in zip(idx[:m].tolist(), kinds[:m].tolist()):
        out[k] = ACTIONS[kind]
    if t_last is None:
        out[idx[0]] = INIT
    if m == len(idx):
        return out, float(tv[-1])
    t_last = float(tv[m - 1]) if m else t_last
    for k in idx[m:].tolist():
        tk = float(t[k])
        out[k] = policy(tk, t_last, limits)
        if out[k][0] != 'skip':
            t_last = tk
    return out, t_last


def missing_before(ns, last: Optional[int], limits: Limits) -> Tuple[int, Optional[int]]:
    """Return (samples the stamps say are missing before stamp(s) ns, the new last stamp).

    ns, last: integer nanoseconds (an int or an int array), last the latest stamp seen
    before (None: none). A step over 1.5 ``sample_period`` misses samples; steps over
    ``max_gap`` are silences, not counted; a stamp behind the last counts nothing and,
    when ``backward_reset`` behind, restarts the count from it. An array is counted side
    by side while its stamps increase, one by one otherwise.
    """
    if isinstance(ns, np.ndarray):
        if not len(ns):
            return 0, last
        full = np.asarray(ns, dtype=np.int64)
        if last is not None:
            full = np.concatenate([np.array([last], dtype=np.int64), full])
        d = np.diff(full)
        if np.all(d > 0):
            dt = d * 1e-9
            return (int(missing_samples(dt[dt <= limits.max_gap], limits.sample_period,
                                        np).sum()), int(full[-1]))
        total = 0
        for k in np.asarray(ns, dtype=np.int64).tolist():
            missing, last = missing_before(k, last, limits)
            total += missing
        return total, last
    if last is None or ns > last:
        missing = 0
        if last is not None and (ns - last) * 1e-9 <= limits.max_gap:
            missing = int(missing_samples((ns - last) * 1e-9, limits.sample_period))
        return missing, ns
    if (last - ns) * 1e-9 > limits.backward_reset:
        return 0, ns
    return 0, last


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
