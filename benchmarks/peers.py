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

"""Peer velocity estimators: what a user would run instead of this package.

Every peer takes the measured samples of one run (the same arrays the package's
estimator gets) and returns its velocity estimate [rad/s] at every sample:

  fd          backward finite difference of the encoder position (no hyperparameter)
  fd+lowpass  fd through a first-order low-pass; hyperparameter: the cutoff [Hz]
  ca-kf       a constant-acceleration Kalman filter on the position only (states theta,
              omega, alpha; alpha a random walk); hyperparameter: the jerk intensity q
              [rad^2/s^5]; measurement noise the encoder's quantum^2 / 12; tuned either
              against the truth or, as a user without a velocity sensor tunes it, by the
              likelihood of its innovations over (q, the position noise r)
              (:func:`constant_acceleration_nll`)
  motor-kf    a Kalman filter on a linear motor model with known inputs and a load state
              (:class:`LinearModel`); hyperparameters: the process-noise intensities of
              the velocity and of the load state

The Kalman filters are steady-state filters (the stabilising solution of the discrete
Riccati equation), discretised exactly (zero-order hold on the inputs, Van Loan for
the process noise), and return the a-posteriori estimate (the one that has seen the
sample y_k), as the package's observer does.

Hyperparameters are picked by :func:`grid_search` on log grids, against the truth of a
tuning run: the grid is extended while a pick lies on either end of it, and
:class:`EdgeError` is raised if it still does after the allowed extensions (a pick on
the edge of its grid means the peer was not tuned as well as its users would tune it).
The one exception is a score that has levelled off towards an end, flat over a decade
or more (a load noise that is best at 0 on a run without a load): any value beyond does
as well, and the pick is where the plateau ends, inside the grid.
"""

from dataclasses import dataclass, field
import itertools
import math
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.linalg import expm, solve_discrete_are
from scipy.signal import lfilter


# --------------------------------------------------------------------------- differences


def finite_difference(t: np.ndarray, position: np.ndarray) -> np.ndarray:
    """Return the backward difference of the position [rad/s] (0 at the first sample)."""
    t = np.asarray(t, dtype=float)
    th = np.asarray(position, dtype=float)
    w = np.empty_like(th)
    w[0] = 0.0
    w[1:] = np.diff(th) / np.diff(t)
    return w


def lowpass(x: np.ndarray, dt: float, cutoff_hz: float) -> np.ndarray:
    """Return x through a first-order low-pass of cutoff ``cutoff_hz`` [Hz] (pole-matched).

    y_k = a y_(k-1) + (1 - a) x_k with a = exp(-2 pi f_c dt), started at y_0 = x_0.
    """
    a = math.exp(-2.0 * math.pi * cutoff_hz * dt)
    x = np.asarray(x, dtype=float)
    y, _ = lfilter([1.0 - a], [1.0, -a], x, zi=[a * x[0]])
    return y


# --------------------------------------------------------------------------- Kalman


def discretise(A: np.ndarray, B: np.ndarray, Qc: np.ndarray, dt: float
               ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (Ad, Bd, Qd) of x' = A x + B u + w, w of intensity Qc, over dt [s].

    Ad = exp(A dt), Bd = int_0^dt exp(A s) ds B (zero-order hold), Qd =
    int_0^dt exp(A s) Qc exp(A^T s) ds (Van Loan's method).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    r = B.shape[1]
    E = np.zeros((n + r, n + r))
    E[:n, :n] = A * dt
    E[:n, n:] = B * dt
    F = expm(E)
    Ad, Bd = F[:n, :n], F[:n, n:]
    V = np.zeros((2 * n, 2 * n))
    V[:n, :n] = -A * dt
    V[:n, n:] = np.asarray(Qc, dtype=float) * dt
    V[n:, n:] = A.T * dt
    W = expm(V)
    Qd = W[n:, n:].T @ W[:n, n:]
    return Ad, Bd, 0.5 * (Qd + Qd.T)


def kalman_gain(Ad: np.ndarray, C: np.ndarray, Qd: np.ndarray, R: np.ndarray,
                covariance: bool = False):
    """Return the steady-state a-posteriori Kalman gain L = P C^T (C P C^T + R)^-1.

    ``covariance``: return (L, P) with P the prediction (a priori) error covariance.

    P is the stabilising solution of the discrete Riccati equation of the prediction
    error, solved in state units that make the noise of order one (badly scaled models
    fail otherwise); a solution whose residual or filter is not sound raises
    numpy.linalg.LinAlgError.
    """
    n = Ad.shape[0]
    C = np.atleast_2d(C)
    R = np.atleast_2d(R)
    # scale: the process noise of each state, and the measurement noise of measured ones
    s = np.sqrt(np.maximum(np.diag(Qd), 0.0))
    r = math.sqrt(float(np.max(np.diag(R))))
    for i in range(n):
        if np.any(C[:, i]):
            s[i] = max(s[i], r)
    s = np.where(s > 0, s, max(float(np.max(s)), 1e-300))
    D, Di = np.diag(1.0 / s), np.diag(s)
    As, Cs, Qs = D @ Ad @ Di, C @ Di, D @ Qd @ D
    Ps = solve_discrete_are(As.T, Cs.T, Qs, R)
    resid = As @ Ps @ As.T - As @ Ps @ Cs.T @ np.linalg.solve(
        Cs @ Ps @ Cs.T + R, Cs @ Ps @ As.T) + Qs - Ps
    if not np.all(np.isfinite(Ps)) or \
            np.linalg.norm(resid) > 1e-6 * max(np.linalg.norm(Ps), 1e-300):
        raise np.linalg.LinAlgError('the Riccati solution is not accurate')
    P = Di @ Ps @ Di
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    F = (np.eye(n) - L @ C) @ Ad
    if not np.max(np.abs(np.linalg.eigvals(F))) < 1.0:
        raise np.linalg.LinAlgError('the Kalman filter is not stable')
    return (L, P) if covariance else L


def kalman_run(Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, L: np.ndarray,
               Y: np.ndarray, U: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """Return the a-posteriori estimates x_k (N x n) of the steady-state filter.

    x_k|k-1 = Ad x_(k-1) + Bd u_(k-1) (the input held over the period), x_k = x_k|k-1 +
    L (y_k - C x_k|k-1); x_0 given. Written as x_k = F x_(k-1) + c_k with F = (I - L C) Ad
    and c_k = (I - L C) Bd u_(k-1) + L y_k, computed for all k at once.
    """
    n = Ad.shape[0]
    Y = np.asarray(Y, dtype=float).reshape(len(Y), -1)
    U = np.asarray(U, dtype=float).reshape(len(Y), -1)
    IL = np.eye(n) - L @ C
    F = IL @ Ad
    c = Y @ L.T
    if U.shape[1]:
        c[1:] += U[:-1] @ (IL @ Bd).T
    X = np.empty((len(Y), n))
    x = np.asarray(x0, dtype=float).copy()
    X[0] = x
    for k in range(1, len(Y)):
        x = F @ x + c[k]
        X[k] = x
    return X


def constant_acceleration_kf(t: np.ndarray, position: np.ndarray, quantum: float,
                             q: float) -> np.ndarray:
    """Return the velocity [rad/s] of a constant-acceleration Kalman filter on the position.

    States theta [rad], omega [rad/s], alpha [rad/s^2]; alpha' = white noise of intensity
    q [rad^2/s^5]; measured theta with the quantisation noise quantum^2 / 12 [rad^2].
    """
    dt = float(np.median(np.diff(t)))
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    Ad, Bd, Qd = discretise(A, np.zeros((3, 0)), np.diag([0.0, 0.0, q]), dt)
    L = kalman_gain(Ad, C, Qd, np.array([[quantum * quantum / 12.0]]))
    Y = np.asarray(position, dtype=float)[:, None]
    X = kalman_run(Ad, Bd, C, L, Y, np.zeros((len(Y), 0)), np.array([Y[0, 0], 0.0, 0.0]))
    return X[:, 1]


def constant_acceleration_nll(t: np.ndarray, position: np.ndarray, q: float, r: float,
                              burn: int = 500) -> float:
    """Return the Gaussian negative log-likelihood of the CA filter's innovations.

    What a user without a velocity sensor tunes by: the one-step position predictions of
    the filter with jerk intensity q [rad^2/s^5] and position noise r [rad^2], on the
    recording itself. The first ``burn`` samples (the start-up transient) are left out.
    """
    dt = float(np.median(np.diff(t)))
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    C = np.array([[1.0, 0.0, 0.0]])
    Ad, Bd, Qd = discretise(A, np.zeros((3, 0)), np.diag([0.0, 0.0, q]), dt)
    R = np.array([[r]])
    L, P = kalman_gain(Ad, C, Qd, R, covariance=True)
    S = float((C @ P @ C.T + R)[0, 0])  # the innovations' variance
    Y = np.asarray(position, dtype=float)[:, None]
    X = kalman_run(Ad, Bd, C, L, Y, np.zeros((len(Y), 0)), np.array([Y[0, 0], 0.0, 0.0]))
    pred = X[:-1] @ Ad.T  # x_(k|k-1) from x_(k-1|k-1)
    e = Y[1:, 0] - pred[:, 0]
    e = e[burn:]
    return 0.5 * float(len(e) * math.log(2 * math.pi * S) + np.sum(e * e) / S)


@dataclass(frozen=True)
class LinearModel:
    """A motor model for a Kalman filter: x' = A x + B u + w, y = C x + v.

    velocity, load: the indices of the velocity and the load state (a random walk);
    R: the measurement-noise covariance per sample (m x m); Qc_floor: the process-noise
    intensity of the other states (n x n; its rows and columns of the velocity and the
    load are replaced by the tuned intensities).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    R: np.ndarray
    velocity: int
    load: int
    Qc_floor: Optional[np.ndarray] = None

    def filter(self, t: np.ndarray, Y: np.ndarray, U: np.ndarray, q_velocity: float,
               q_load: float) -> np.ndarray:
        """Return the estimates (N x n) for velocity / load noise intensities.

        q_velocity [rad^2/s^3] on the velocity, q_load [rad^2/s^5] on the load state
        (an acceleration); the first state estimate is C^+ y_0 (the rest 0).
        """
        dt = float(np.median(np.diff(t)))
        n = self.A.shape[0]
        Qc = np.zeros((n, n)) if self.Qc_floor is None else np.array(self.Qc_floor, float)
        for i, q in ((self.velocity, q_velocity), (self.load, q_load)):
            Qc[i, :] = Qc[:, i] = 0.0
            Qc[i, i] = q
        Ad, Bd, Qd = discretise(self.A, self.B, Qc, dt)
        L = kalman_gain(Ad, self.C, Qd, self.R)
        Y = np.asarray(Y, dtype=float).reshape(len(t), -1)
        x0 = np.linalg.pinv(self.C) @ Y[0]
        return kalman_run(Ad, Bd, self.C, L, Y, U, x0)


# --------------------------------------------------------------------------- tuning


class EdgeError(RuntimeError):
    """A hyperparameter's pick lies on an end of its grid even after extending it."""


@dataclass(frozen=True)
class LogGrid:
    """A log grid of one hyperparameter: the points 10^(k / per_decade) from lo to hi.

    The points lie on one lattice whatever lo and hi are, so an extended grid repeats
    the points it had exactly (and their scores are not computed again).
    """

    name: str
    lo: float
    hi: float
    per_decade: int = 4

    def _range(self) -> Tuple[int, int]:
        return (int(math.floor(math.log10(self.lo) * self.per_decade + 1e-9)),
                int(math.ceil(math.log10(self.hi) * self.per_decade - 1e-9)))

    def values(self) -> List[float]:
        """Return the grid points, from the lattice point at or below lo to that at or above hi."""
        a, b = self._range()
        return [10.0 ** (k / self.per_decade) for k in range(a, b + 1)]

    def extended(self, side: int, points: int) -> 'LogGrid':
        """Return the grid with ``points`` more at its low (side -1) or high (+1) end."""
        a, b = self._range()
        a, b = (a - points, b) if side < 0 else (a, b + points)
        return LogGrid(self.name, 10.0 ** (a / self.per_decade), 10.0 ** (b / self.per_decade),
                       self.per_decade)


@dataclass
class Pick:
    """What :func:`grid_search` picked: values by name, its score, the final grids.

    flat: the hyperparameters whose score is flat (within the tolerance) from the pick to
    an end of the grid, by name: 'below' (any smaller value does as well: a load noise
    that is best at 0) or 'above'; the pick is then the end of that plateau.
    """

    values: Dict[str, float]
    score: float
    grids: List[LogGrid]
    evaluations: int
    flat: Dict[str, str] = field(default_factory=dict)


def _best(axes, value):
    """Return the grid point with the lowest score and that score (None, inf: none finite)."""
    best, best_v = None, math.inf
    for point in itertools.product(*axes):
        v = value(point)
        if v < best_v:
            best, best_v = point, v
    return best, best_v


def _plateau(ok: List[bool], j: int) -> Tuple[int, int]:
    """Return the first and last index of the run of ok values around index j."""
    a, b = j, j
    while a > 0 and ok[a - 1]:
        a -= 1
    while b < len(ok) - 1 and ok[b + 1]:
        b += 1
    return a, b


def grid_search(score: Callable[..., float], grids: Sequence[LogGrid],
                max_extensions: int = 4, extend_by: int = 4, flat: float = 1e-3) -> Pick:
    """Minimise ``score(*values)`` over the product of log grids; every pick interior.

    Non-finite scores (a filter that diverges, a Riccati equation without a solution)
    count as +inf. Along each axis through the best point, the *plateau* is the run of
    points scoring within a relative ``flat`` of the best. A pick is interior when its
    plateau ends inside the grid on both sides: the pick is then the best point. When a
    plateau reaches an end of the grid over at least ``extend_by`` + 1 points, the score
    has stopped changing there (a load noise that is best at 0): the pick is the inner
    end of the plateau, which is interior, and ``Pick.flat`` names it. Otherwise a
    plateau at an end means the optimum may lie beyond: that axis is extended by
    ``extend_by`` points on that side, at most ``max_extensions`` times per axis and
    side, and then :class:`EdgeError` says which pick is on which end.
    """
    grids = list(grids)
    cache: Dict[Tuple[float, ...], float] = {}
    used = {(i, side): 0 for i in range(len(grids)) for side in (-1, 1)}

    def value(point):
        if point not in cache:
            try:
                with np.errstate(all='ignore'):
                    v = float(score(*point))
            except (np.linalg.LinAlgError, ValueError, FloatingPointError):
                v = math.inf
            cache[point] = v if math.isfinite(v) else math.inf
        return cache[point]

    while True:
        axes = [g.values() for g in grids]
        best, best_v = _best(axes, value)
        if best is None:
            raise EdgeError('no point of the grid ' + ', '.join(
                f'{g.name} {g.lo:.3g}..{g.hi:.3g}' for g in grids) + ' gave a finite score')
        pick, flats, extend = list(best), {}, []
        for i, (g, ax) in enumerate(zip(grids, axes)):
            line = [value(best[:i] + (x,) + best[i + 1:]) for x in ax]
            a, b = _plateau([v <= best_v + flat * abs(best_v) for v in line],
                            ax.index(best[i]))
            for side, at_end, inner in ((-1, a == 0, b), (1, b == len(ax) - 1, a)):
                if not at_end:
                    continue
                if b - a >= extend_by and not (a == 0 and b == len(ax) - 1):
                    flats[g.name] = 'below' if side < 0 else 'above'
                    pick[i] = ax[inner]
                elif used[(i, side)] >= max_extensions:
                    raise EdgeError(
                        f'{g.name}: the pick {best[i]:.4g} is on the '
                        f'{"low" if side < 0 else "high"} end of its grid {ax[0]:.4g}..'
                        f'{ax[-1]:.4g} after {max_extensions} extensions, and the score does '
                        'not level off there: the peer is not tuned (widen the grid or fix '
                        'the peer)')
                else:
                    extend.append((i, side))
        if not extend:
            pick = tuple(pick)
            return Pick({g.name: v for g, v in zip(grids, pick)}, value(pick), grids,
                        len(cache), flats)
        for i, side in extend:
            used[(i, side)] += 1
            grids[i] = grids[i].extended(side, extend_by)
