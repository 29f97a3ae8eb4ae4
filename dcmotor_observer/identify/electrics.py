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

"""The electrics of a motor from its samples, by output error (needs the voltage).

The current equation L i' = u - R i - K omega (armature; series: - K i omega), simulated
from the measured voltage and the smoothed velocity, is fitted to the measured current
(:func:`electrics`): it gives R [ohm], L [H] and the back-EMF constant K [V s/rad], and
their relative standard deviations from the profiled likelihood's curvature and the
least-squares covariance of its linear part.
"""

import math
from typing import Dict, Optional

import numpy as np
from scipy.optimize import minimize, minimize_scalar
from scipy.signal import lfilter

from .data import Data
from .result import Identification
from .stats import hessian_std


def _varying_first_order(a: np.ndarray, b: np.ndarray, x0: float = 0.0) -> np.ndarray:
    """Return x with x_0 = x0, x_k = a_(k-1) x_(k-1) + b_(k-1), vectorised in blocks.

    Within a block x_k = P_k (x_start + sum_(j<k) b_j / P_(j+1)), P the running product of
    a; blocks are short enough that P stays well above the float range's floor.
    """
    n = len(a) + 1
    x = np.empty(n)
    x[0] = x0
    lam = -np.log(np.maximum(a, 1e-300))
    block = int(np.clip(30.0 / max(float(np.max(lam)), 1e-12), 1, 4096))
    k = 0
    while k < n - 1:
        e = min(k + block, n - 1)
        la = np.cumsum(lam[k:e])  # -log P at k+1 .. e
        P = np.exp(-la)
        x[k + 1:e + 1] = P * (x[k] + np.cumsum(b[k:e] * np.exp(la)))
        k = e
    return x


def electrics(d: Data, kind: str, result: Identification) -> Optional[Dict[str, object]]:
    """Fit R/L, K/L, 1/L of the current equation by output error (needs the voltage).

    The current is simulated from the measured voltage (held over each sample period, as
    a drive holds its command) and the smoothed velocity, never from the measured
    current itself. The simulated current is linear in (K/L, 1/L) and in its initial
    value, so for every R/L (and, for a series motor, K/L) they are solved by least
    squares (variable projection) and only R/L (and K/L) are searched. Returns None
    without a voltage or for a field motor, else {'R' [ohm], 'L' [H], 'K' [V s/rad],
    'rel_std': their relative standard deviations by 'R', 'K', 'L'}.
    """
    if d.voltage is None:
        return None
    if kind == 'field':
        result.not_identified.append("the field motor's electrical data: identify fits only "
                                     "armature and series motors' electrics")
        return None
    cur = _Current(d, kind)
    theta = _search(cur)
    coef, resid = cur.fit(theta, d.train)
    alpha = 10.0 ** theta[0]
    if kind == 'armature':
        beta, gamma = coef[0], coef[1]
    else:
        beta, gamma = 10.0 ** theta[1], coef[0]
    L = 1.0 / gamma if gamma > 0 else math.nan
    R_, K_e = alpha * L, beta * L
    cov = _covariance(cur, theta, coef, resid)
    _held_out_fit(cur, theta, coef, result)
    rel_std = _rel_stds(cov, kind, len(theta), beta, gamma)
    return {'R': R_, 'L': L, 'K': K_e, 'rel_std': rel_std}


class _Current:
    """The simulated current of a motor kind: its basis columns, their fit, the cost.

    theta = (log10 R/L) for an armature motor, (log10 R/L, log10 K/L) for a series one.
    """

    def __init__(self, d: Data, kind: str):
        self.d, self.kind = d, kind
        self.i_m, self.u = d.current, d.voltage
        w = d.w_smooth
        self.wbar = np.concatenate([0.5 * (w[:-1] + w[1:]), w[-1:]])

    def basis(self, theta: np.ndarray, part: slice) -> np.ndarray:
        """Return the simulated-current columns [-omega part, u part, initial part]."""
        d = self.d
        alpha = 10.0 ** theta[0]
        uu, ww = self.u[part], self.wbar[part]
        if self.kind == 'armature':
            a = math.exp(-alpha * d.dt)
            g = -math.expm1(-alpha * d.dt) / alpha
            cols = [lfilter([0.0, g], [1.0, -a], -ww), lfilter([0.0, g], [1.0, -a], uu),
                    a ** np.arange(len(uu))]
            return np.column_stack(cols)
        beta = 10.0 ** theta[1]  # series: i' = -(alpha + beta omega) i + gamma u
        lam = alpha + beta * ww[:-1]
        a = np.exp(-lam * d.dt)
        g = -np.expm1(-lam * d.dt) / lam
        x_u = _varying_first_order(a, g * uu[:-1])
        x_0 = _varying_first_order(a, np.zeros(len(a)), 1.0)
        return np.column_stack([x_u, x_0])

    def fit(self, theta: np.ndarray, part: slice):
        """Return (the linear coefficients, the mean square residual [A^2]) on a part."""
        X = self.basis(theta, part)
        coef, *_ = np.linalg.lstsq(X, self.i_m[part], rcond=None)
        e = self.i_m[part] - X @ coef
        return coef, float(np.mean(e * e))

    def cost(self, theta: np.ndarray) -> float:
        """Return the mean square residual on the fit part (1e300: out of range)."""
        if not np.all(np.abs(theta) < 8):
            return 1e300
        return self.fit(theta, self.d.train)[1]


def _search(cur: _Current) -> np.ndarray:
    """Return the theta of least cost: armature, a bracketed scalar search; series, Nelder-Mead."""
    cost = cur.cost
    if cur.kind == 'armature':  # one nonlinear parameter: a bracketed scalar search
        grid = np.linspace(-2.0, 6.0, 33)
        k = int(np.argmin([cost(np.array([g])) for g in grid]))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        r = minimize_scalar(lambda z: cost(np.array([z])), bounds=(lo, hi), method='bounded',
                            options={'xatol': 1e-10})
        return np.array([r.x])
    starts = [np.array([math.log10(a0), math.log10(b0)]) for a0 in (3.0, 300.0)
              for b0 in (0.01, 1.0)]
    best = min((minimize(cost, x0, method='Nelder-Mead',
                         options={'xatol': 1e-8, 'fatol': 0.0, 'maxiter': 600})
                for x0 in starts), key=lambda r: r.fun)
    return best.x


def _covariance(cur: _Current, theta: np.ndarray, coef: np.ndarray,
                resid: float) -> np.ndarray:
    """Return the covariance of (theta, coef) at the fit.

    The curvature of the profiled likelihood in (log alpha [, log beta]) and the
    least-squares covariance of the linear part, both for the effective number of
    independent residuals (output-error residuals are correlated: n (1 - rho)/(1 + rho)).
    The linear part's least-squares covariance holds alpha fixed; R i and K omega are
    nearly collinear when the current follows the speed (a viscous load), so the linear
    part moves with alpha: its sensitivity d coef / d theta carries alpha's variance
    into K and L (without it K's std came out a hundred times too small).
    """
    d, cost = cur.d, cur.cost
    X = cur.basis(theta, d.train)
    e = cur.i_m[d.train] - X @ coef
    rho = float(np.clip(np.dot(e[:-1], e[1:]) / max(np.dot(e, e), 1e-300), 0.0, 0.999))
    n = len(e) * (1 - rho) / (1 + rho)
    std_t = hessian_std(lambda th: n * cost(th) / (2 * max(resid, 1e-300)), theta, h=1e-4)
    try:
        cov_c = resid * np.linalg.inv(X.T @ X) * len(e) / n
    except np.linalg.LinAlgError:
        cov_c = np.full((X.shape[1], X.shape[1]), math.nan)
    h = 1e-5
    D = np.column_stack([(cur.fit(theta + h * ei, d.train)[0] -
                          cur.fit(theta - h * ei, d.train)[0]) / (2 * h)
                         for ei in np.eye(len(theta))])
    S_t = np.diag(std_t ** 2)
    return np.block([[S_t, S_t @ D.T], [D @ S_t, cov_c + D @ S_t @ D.T]])


def _rel_stds(cov: np.ndarray, kind: str, k_t: int, beta: float,
              gamma: float) -> Dict[str, float]:
    """Return the relative stds of R, K and L (the stds of their logs) from ``cov``.

    ``cov``: of (theta, coef), k_t the length of theta; armature: theta = (log alpha),
    coef = (beta, gamma, initial); series: theta = (log alpha, log beta), coef = (gamma,
    initial).
    """
    ln10 = math.log(10.0)
    g_gamma = np.zeros(len(cov))
    if kind == 'armature':  # theta = (log alpha); coef = (beta, gamma, initial)
        g_gamma[k_t + 1] = -1.0 / gamma
        g_K = g_gamma.copy()
        g_K[k_t] = 1.0 / beta if beta else math.nan
    else:  # theta = (log alpha, log beta); coef = (gamma, initial)
        g_gamma[k_t] = -1.0 / gamma
        g_K = g_gamma.copy()
        g_K[1] = ln10
    g_R = g_gamma.copy()
    g_R[0] = ln10

    def rel(g):  # the std of log(x), x = R, K or L: its relative std
        return float(np.sqrt(max(g @ cov @ g, 0.0))) if np.all(np.isfinite(g)) else math.nan

    return {'R': rel(g_R), 'K': rel(g_K), 'L': rel(g_gamma)}


def _held_out_fit(cur: _Current, theta: np.ndarray, coef: np.ndarray,
                  result: Identification) -> None:
    """Put the held-out current fit [%] in ``result.quality`` (its initial value fitted anew)."""
    d, i_m = cur.d, cur.i_m
    X_t = cur.basis(theta, d.test)
    coef_t, _ = np.linalg.lstsq(X_t[:, -1:], i_m[d.test] - X_t[:, :-1] @ coef[:-1],
                                rcond=None)[:2]
    test = i_m[d.test] - X_t[:, :-1] @ coef[:-1] - X_t[:, -1:] @ coef_t
    spread = max(float(np.linalg.norm(i_m[d.test] - i_m[d.test].mean())), 1e-300)
    result.quality['current_fit_held_out [%]'] = float(
        100.0 * (1.0 - np.linalg.norm(test) / spread))
