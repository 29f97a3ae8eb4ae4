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

"""The residual monitor: whether the model is the one the measurements follow.

The residuals y - C x_hat of every accepted sample against their noise-predicted size
(:class:`ResidualMonitor`, its settings :class:`MonitorSettings` and what it saw
:class:`MonitorState`); the findings in words are :mod:`.report`'s. Written once, over
blocks of samples: the live path queues its samples (:attr:`.estimator.Estimator.monitor`).
"""

from dataclasses import dataclass
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from ..model.linalg import first_order_filter

BIAS_Z = 4.0  # the implied torque's significance that counts (stds of its noise spread)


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
    mean_std: the predicted std of each output's moving mean of residuals (empty: the
    mean is not judged); velocity_per_torque [rad/s per N*m]: the steady velocity error
    a constant unmodelled torque leaves.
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
    large velocity error): the same average of the signed position residual gives the
    torque it implies (``torque_per_residual`` x mean), whose spread under the noise
    alone follows from the mean's (``mean_std``); it counts when it is over
    :data:`BIAS_Z` of that spread and leaves a velocity error (``velocity_per_torque``)
    over ``ratio`` x the predicted one.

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
        # the torque the position residual's mean implies (torque_per_residual x mean),
        # and its spread from the noise; 0 per residual (a load state): never judged
        per = abs(settings.torque_per_residual)
        self.torque_std = per * float(self.mean_sigma[0]) if per > 0 and m else math.inf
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
        self._mean = 0.0  # ema of the signed position residual (the implied torque)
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
        mean = first_order_filter(1.0 - a, a * Rj[:, 0], self._mean)
        torque = self.s.torque_per_residual * mean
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
        self._ema, self._mean, self._count = ema[-1].tolist(), float(mean[-1]), int(count[-1])
        self._slow = slow[-1].tolist()
        peak = np.max(ratio, axis=1)
        newly, qualifies = self._episodes(tj, (peak > self.s.ratio) | (bias > BIAS_Z), first)
        k = int(np.argmax(peak))
        q_idx = np.flatnonzero(qualifies)
        self._record(ratio[-1], float(peak[k]), int(np.argmax(ratio[k])), int(newly.sum()),
                     float(tj[np.argmax(newly)]) if newly.any() else None,
                     float(np.sum(dtj[qualifies])),
                     float(torque[q_idx[-1]]) if len(q_idx) else None)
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
