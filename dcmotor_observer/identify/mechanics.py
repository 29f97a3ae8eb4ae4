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

"""The mechanics of a motor from its samples, by the prediction-error method.

The model theta'' = c u(i) - b theta' - f+ s+(omega) + f- s-(omega) + w (u(i) the torque
input, s+/s- the forward/backward parts of a smooth sign of the smoothed velocity, w
white acceleration noise, a load that steps every LOAD_SEGMENT seconds): for given (c, b,
noise intensities) the steady-state Kalman predictor of the position and the torque
input is a linear filter, so the innovations are linear in the friction and load
weights, solved by least squares inside a search over the rest that maximises the
Gaussian likelihood of the innovations (:func:`mechanics`). Its uncertainties: the
likelihood's curvature, the least-squares covariance, and the change of a fit again on
the held-out part.
"""

import math
from typing import Dict, List, Optional, Tuple

import numpy as np
from scipy.optimize import minimize
from scipy.signal import butter, filtfilt

from .data import Data
from .predictor import Predictor, segment_responses
from .result import Identification, IdentificationError
from .stats import hessian_std, nll, robust_std

SIGN_WIDTH = 0.5  # [rad/s]: the smooth sign tanh(omega / width) of the friction regressors
LOAD_SEGMENT = 2.0  # [s]: the mechanics fit lets the load step every this long
B_FLOOR = 1e-3  # [1/s]: Bv/J is searched as log10(Bv/J + B_FLOOR), so 0 is reachable
NAMES = ('f+', 'f-')  # the friction weights, forward and backward [rad/s^2]


def _moving(d: Data, speed: float = 3.0, margin: float = 0.03) -> np.ndarray:
    """Return which samples the mechanics are judged on: turning, not near a standstill.

    At rest the rotor may stick (static friction, not in the model): samples with
    |omega| below ``speed`` [rad/s], and ``margin`` [s] around them, are left out of the
    likelihood (the predictor still runs through them).
    """
    slow = np.abs(d.w_smooth) < speed
    k = max(1, int(round(margin / d.dt)))
    near = np.convolve(slow.astype(float), np.ones(2 * k + 1), mode='same') > 0
    if np.mean(~near) < 0.2:
        return np.ones(len(slow), dtype=bool)  # hardly any motion: judge every sample
    return ~near


def _friction_regressors(w: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    s = np.tanh(w / SIGN_WIDTH)
    return np.maximum(s, 0.0), np.maximum(-s, 0.0)


def mechanics(d: Data, result: Identification) -> Dict[str, Dict[str, float]]:
    """Fit (c, b, f+, f-) and the noise of the mechanics by the prediction error.

    The torque input v = u(i) is a state that the current measures with noise (v_m =
    u(i_measured)), not an exact input: least squares on a noisy regressor is biased
    towards zero (errors in variables), a predictor that filters the measured v is not.
    States (theta, omega, v): theta' = omega, omega' = c v - b omega - f+ s+ + f- s- + w,
    v' a random walk; outputs theta (quantisation noise) and v_m (noise R_v). The
    friction and load regressors are known inputs whose weights are solved by least
    squares for each (c, b, noise intensities) that the search tries. Returns
    {'values': c [1/(A s^2) or its kind's unit], b [1/s], f+, f- [rad/s^2], qw, qv, rv
    (the noise intensities), 'std': the standard deviations of c, b, f+ and f-}.
    """
    use, regress = _directions(d, result)
    fit = _Mechanics(d, regress)
    x = _search(fit, _starts(d))
    pr, p, _, normal = fit.solve(x, d.train)
    out, stds = _values(fit, x, use, p, normal)
    _held_out_refit(fit, x, use, out, stds, result)
    # held out: the predictor runs through the fit part into the held-out part, whose
    # innovations (moving samples) are judged against their predicted size
    Yf, X = fit.design(pr, slice(0, d.test.stop))
    r_t = (Yf[:, 0] - X[0] @ p)[d.test][fit.moving[d.test]]
    if len(r_t):
        result.quality['mechanics_position_innovation_ratio_held_out'] = float(
            np.sqrt(np.mean(r_t ** 2) / pr.S[0, 0]))
    return {'values': out, 'std': stds}


def _directions(d: Data, result: Identification) -> Tuple[List[bool], np.ndarray]:
    """Return (which of NAMES the motion identifies, their regressors -s+, s- (N x used)).

    A direction the motor hardly turned in (2 % of the samples or less) is not fitted: a
    warning says so, and its friction is later set to the other direction's.
    """
    sp, sn = _friction_regressors(d.w_smooth)
    moves = {'forward': float(np.mean(sp > 0.5)), 'backward': float(np.mean(sn > 0.5))}
    # a constant load and asymmetric Coulomb friction act alike on a turning motor (s+ +
    # s- = 1 away from rest): the load is folded into f+ and f- rather than fitted apart
    use = [moves['forward'] > 0.02, moves['backward'] > 0.02]
    regress = np.column_stack([-sp, sn])[:, use]
    if not any(use):
        regress = np.zeros((len(sp), 0))
    for direction, frac in moves.items():
        if frac <= 0.02:
            result.warnings.append(f'the motor hardly turned {direction} ({100 * frac:.1f} % '
                                   f'of the time): its Coulomb friction in that direction is '
                                   "not identified and is set equal to the other direction's")
    return use, regress


class _Mechanics:
    """The prediction-error problem: the predictor of a parameter point, and its solve.

    A point x is searched in decades: x = log10 of (c, b + B_FLOOR, q_w, q_v, r_v).
    """

    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    B = np.array([[0.0], [1.0], [0.0]])

    def __init__(self, d: Data, regress: np.ndarray):
        self.d = d
        self.regress = regress
        self.Y = np.column_stack([d.y, d.torque_input])
        self.moving = _moving(d)
        self.seg = int(round(LOAD_SEGMENT / d.dt))
        self.train_steps = self.load_steps(d.train)

    def load_steps(self, part: slice) -> List[int]:
        """Return where the load may step in a part of the data (its own sample counts)."""
        seg = self.seg
        return list(range(seg, len(range(*part.indices(len(self.d.t)))) - seg // 2, seg))

    def model(self, x: np.ndarray) -> Predictor:
        """Return the predictor of the point x."""
        d = self.d
        c, b = 10.0 ** x[0], max(10.0 ** x[1] - B_FLOOR, 0.0)
        qw, qv, rv = 10.0 ** x[2], 10.0 ** x[3], 10.0 ** x[4]
        A = np.array([[0.0, 1.0, 0.0], [0.0, -b, c], [0.0, 0.0, 0.0]])
        return Predictor(A, self.B, self.C, np.diag([0.0, qw, qv]), np.diag([d.R_theta, rv]),
                         d.dt)

    def design(self, pr: Predictor, part: slice, steps: Optional[List[int]] = None):
        """Return the filtered outputs and, per output, the filtered regressors (N x p)."""
        steps = self.train_steps if steps is None else steps
        Yf, Uf = pr.filters(self.Y[part], self.regress[part])
        X = [Uf[:, i, :] for i in range(Yf.shape[1])]
        if steps:  # the load's steps (a load that changes): offsets from these samples on
            S = segment_responses(pr, len(Yf), steps)
            X = [np.hstack([Xi, S[:, i, :]]) for i, Xi in enumerate(X)]
        return Yf, X

    def solve(self, x: np.ndarray, part: slice, steps: Optional[List[int]] = None):
        """Return (predictor, weights, innovations, normal matrix) of x on a part, or None.

        None: no stable predictor, or a singular innovation covariance or normal matrix.
        The innovations are of the moving samples after the predictor settled.
        """
        try:
            pr = self.model(x)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not pr.rho < 1.0:
            return None
        Yf, X = self.design(pr, part, steps)
        d = self.d
        k0 = d.burn if part.start == 0 else min(d.burn, len(Yf) // 4)
        keep = np.flatnonzero(self.moving[part][k0:]) + k0
        y0, y1 = Yf[keep, 0], Yf[keep, 1]
        X0, X1 = X[0][keep], X[1][keep]
        try:  # whitening: r^T S^-1 r = |Wh r|^2 (S not positive definite: not a candidate)
            Wh = np.linalg.cholesky(np.linalg.inv(pr.S)).T
        except np.linalg.LinAlgError:
            return None
        A1, A2 = Wh[0, 0] * X0 + Wh[0, 1] * X1, Wh[1, 1] * X1
        b1, b2 = Wh[0, 0] * y0 + Wh[0, 1] * y1, Wh[1, 1] * y1
        normal = A1.T @ A1 + A2.T @ A2
        try:
            p = np.linalg.solve(normal + 1e-12 * np.eye(len(normal)), A1.T @ b1 + A2.T @ b2) \
                if len(normal) else np.zeros(0)
        except np.linalg.LinAlgError:
            return None
        r = np.column_stack([y0 - X0 @ p, y1 - X1 @ p])
        return pr, p, r, normal

    def objective(self, x: np.ndarray) -> float:
        """Return the negative log-likelihood of x on the fit part (1e300: out of range)."""
        return _solved_nll(self.solve(x, self.d.train)) if np.all(np.abs(x) < 18) else 1e300


def _starts(d: Data) -> List[np.ndarray]:
    """Return the grid of starting points over (c, b), the noise at its rough level.

    c from the ratio of the (low-passed) acceleration to the torque input: only a rough
    guess, as least squares on noisy data is biased; it is tried from 1/8 to 256 times.
    """
    v_m = d.torque_input
    v_scale = max(float(np.std(v_m)), 1e-12)
    a_s = np.gradient(d.w_smooth, d.t)
    b_lp, a_lp = butter(2, min(5.0, 0.4 / d.dt) * 2 * d.dt)
    vs = filtfilt(b_lp, a_lp, v_m)
    c0 = abs(float(np.dot(filtfilt(b_lp, a_lp, a_s), vs - vs.mean()) /
                   max(np.dot(vs - vs.mean(), vs - vs.mean()), 1e-300))) or 1.0
    rv0 = math.log10(max(robust_std(np.diff(v_m, 2)) ** 2 / 6.0, 1e-18))
    qv0 = math.log10(max(v_scale ** 2, 1e-18))
    qw0 = math.log10(max((c0 * v_scale) ** 2 * d.dt, 1e-12))
    return [np.array([math.log10(c0) + k * math.log10(2.0), math.log10(b0 + B_FLOOR),
                      qw0, qv0, rv0])
            for k in range(-3, 9) for b0 in (0.0, 0.3, 3.0, 30.0)]


def _search(fit: _Mechanics, grid: List[np.ndarray]) -> np.ndarray:
    """Return the point of least negative log-likelihood: the grid's best, then L-BFGS-B."""
    ranked = sorted(grid, key=fit.objective)[:1]
    runs = [minimize(fit.objective, x0, method='L-BFGS-B',
                     options={'maxiter': 60, 'eps': 1e-5}) for x0 in ranked]
    best = min(runs, key=lambda r: r.fun)
    if not best.fun < 1e299:
        raise IdentificationError('identify: no stable predictor fits the data (is the '
                                  "position really the motor's angle, in rad?)")
    return best.x


def _values(fit: _Mechanics, x: np.ndarray, use: List[bool], p: np.ndarray,
            normal: np.ndarray) -> Tuple[Dict[str, float], Dict[str, float]]:
    """Return (values, stds) of the point x and its weights p (module docstring).

    The stds: of c and b from the likelihood's curvature, of the friction from the
    least-squares covariance; a direction not seen takes the other's value and std.
    """
    try:
        p_std = np.sqrt(np.maximum(np.diag(np.linalg.inv(normal)), 0.0))
    except np.linalg.LinAlgError:
        p_std = np.full(len(p), math.nan)
    x_std = hessian_std(fit.objective, x, h=1e-3)
    c, b = 10.0 ** x[0], max(10.0 ** x[1] - B_FLOOR, 0.0)
    ln10 = math.log(10.0)
    full = dict.fromkeys(NAMES, math.nan)
    full_std = dict.fromkeys(NAMES, math.nan)
    for name, v, sd in zip([n for n, u_ in zip(NAMES, use) if u_], p, p_std):
        full[name], full_std[name] = float(v), float(sd)
    if not use[0]:
        full['f+'], full_std['f+'] = full['f-'], full_std['f-']
    if not use[1]:
        full['f-'], full_std['f-'] = full['f+'], full_std['f+']
    out = {'c': c, 'b': b, 'f+': full['f+'], 'f-': full['f-'],
           'qw': 10.0 ** x[2], 'qv': 10.0 ** x[3], 'rv': 10.0 ** x[4]}
    stds = {'c': c * ln10 * float(x_std[0]), 'b': (b + B_FLOOR) * ln10 * float(x_std[1]),
            'f+': full_std['f+'], 'f-': full_std['f-']}
    return out, stds


def _held_out_refit(fit: _Mechanics, x: np.ndarray, use: List[bool], out: Dict[str, float],
                    stds: Dict[str, float], result: Identification) -> None:
    """Widen ``stds`` by the change of (c, b) and the friction fitted on the held-out part.

    Honest uncertainty: the held-out part fitted again alone (the noise kept); beyond what
    the curvature says, the difference is what the model leaves out (a load that changes
    inside a segment, the feedback of a velocity loop).
    """
    d = fit.d
    test_steps = fit.load_steps(d.test)
    again = _refit_held_out(
        lambda z: fit.solve(np.concatenate([z, x[2:]]), d.test, test_steps), x[:2])
    if again is None:
        return
    z, p_t = again
    values_t = {'c': 10.0 ** z[0], 'b': max(10.0 ** z[1] - B_FLOOR, 0.0)}
    for name, v_t in zip([n for n, u_ in zip(NAMES, use) if u_], p_t):
        values_t[name] = float(v_t)
    for name, v_t in values_t.items():  # a curvature that says nothing counts as 0
        if name in stds and math.isfinite(out[name]) and math.isfinite(v_t):
            known = stds[name] if math.isfinite(stds[name]) else 0.0
            stds[name] = math.hypot(known, (v_t - out[name]) / math.sqrt(2.0))
    result.quality['held_out_K/J_change [%]'] = 100.0 * (values_t['c'] / out['c'] - 1.0)
    for seen, other, name in ((use[0], 'f-', 'f+'), (use[1], 'f+', 'f-')):
        if not seen:  # a direction not seen is the other's value: its uncertainty too
            stds[name] = stds[other]


def _solved_nll(out) -> float:
    """Return the innovations' negative log-likelihood of a mechanics solve (1e300: none)."""
    if out is None:
        return 1e300
    pr, _, r, _ = out
    v = nll(r, pr.S)
    return v if math.isfinite(v) else 1e300


def _refit_held_out(solve_part, z0: np.ndarray):
    """Return (z, linear weights) of the mechanics fitted again on another part, or None."""
    res = minimize(lambda z: _solved_nll(solve_part(z)), z0, method='L-BFGS-B',
                   options={'maxiter': 30, 'eps': 1e-5})
    if not res.fun < 1e299:
        return None
    out = solve_part(res.x)
    return (res.x, out[1]) if out is not None else None
