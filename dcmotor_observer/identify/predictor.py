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

"""The steady-state Kalman predictor of a linear model, run as linear filters.

The mechanics and the observer-noise fits judge a model by its one-step prediction
errors (the innovations): for a time-invariant model the steady-state predictor is a
bank of linear filters of the outputs and the inputs (:class:`Predictor`), its gain from
the filter Riccati equation (:func:`filter_riccati`).
"""

import math
from typing import Dict, List, Optional, Tuple
import warnings

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.signal import lfilter

from ..model.linalg import expm
from ..model.noise import process_discretised


def filter_riccati(A: np.ndarray, C: np.ndarray, Q: np.ndarray, R: np.ndarray,
                   tol: float = 1e-13, iterations: int = 60) -> np.ndarray:
    """Return the stabilising P = A P A^T - A P C^T (C P C^T + R)^-1 C P A^T + Q.

    By the structure-preserving doubling algorithm (Chu, Fan and Lin 2005): a handful of
    small matrix products per doubling, quadratically convergent; scipy's
    solve_discrete_are (a generalised Schur decomposition) takes over if it does not
    converge.
    """
    n = A.shape[0]
    Ak = A.T.copy()
    Gk = C.T @ np.linalg.solve(R, C)
    Hk = Q.copy()
    eye = np.eye(n)
    for _ in range(iterations):
        W = np.linalg.solve(eye + Gk @ Hk, np.hstack([Ak, Gk]))
        W1, W2 = W[:, :n], W[:, n:]
        H_new = Hk + Ak.T @ Hk @ W1
        Gk = Gk + Ak @ W2 @ Ak.T
        Ak = Ak @ W1
        done = np.linalg.norm(H_new - Hk) <= tol * max(np.linalg.norm(H_new), 1e-300)
        Hk = H_new
        if done and np.all(np.isfinite(Hk)):
            return 0.5 * (Hk + Hk.T)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        return solve_discrete_are(A.T, C.T, Q, R)


class Predictor:
    """The steady-state Kalman predictor of a linear model, run as linear filters.

    x' = A x + B u + w (w: intensity Qc), y_k = C x_k + v_k (covariance R), inputs held
    as the mean of the two ends of each sample period. ``filters(y, U)`` returns the
    filtered outputs (I - H_y) y and the filtered inputs H_u u, so that the innovations
    are ``y_f - sum_j p_j U_f[j]`` for input weights p.
    """

    def __init__(self, A, B, C, Qc, R, dt):
        """Discretise the model over the sample period dt [s] and solve its steady gain."""
        n = A.shape[0]
        self.m = C.shape[0]
        E = np.zeros((2 * n, 2 * n))
        E[:n, :n] = A * dt
        E[:n, n:] = np.eye(n) * dt
        F = expm(E)
        Ad, Gam = F[:n, :n], F[:n, n:]
        Bd = Gam @ B
        Qd = process_discretised(A, Qc, dt) + 1e-300 * np.eye(n)
        # solve in units where the noise is of order one
        s = np.sqrt(np.maximum(np.diag(Qd), 1e-300))
        for i, c in enumerate(C.T):
            if np.any(c):
                s[i] = max(s[i], math.sqrt(float(np.max(np.diag(R)))))
        D, Di = np.diag(1 / s), np.diag(s)
        Ps = filter_riccati(D @ Ad @ Di, C @ Di, D @ Qd @ D, R)
        P = Di @ Ps @ Di
        self.S = C @ P @ C.T + R
        L = Ad @ P @ C.T @ np.linalg.inv(self.S)
        self.F = Ad - L @ C
        self.L, self.Bd, self.C = L, Bd, C
        self.rho = float(np.max(np.abs(np.linalg.eigvals(self.F))))
        self._tfs: Dict[tuple, tuple] = {}
        self._den: Optional[np.ndarray] = None

    def filters(self, Y: np.ndarray, U: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return (Y_f: N x m, U_f: N x m x r) as described in the class docstring."""
        N, m = Y.shape
        r = U.shape[1]  # noqa: F841 (kept for symmetry of the two halves)
        Ubar = np.vstack([0.5 * (U[:-1] + U[1:]), U[-1:]])
        Yf = Y.copy()
        for j in range(m):
            for i in range(m):
                # the predicted y_i from y_j: a one-step delay (x_k+1 uses y_k)
                num, den = self._tf(self.L[:, j], self.C[i])
                Yf[:, i] -= lfilter(num, den, Y[:, j])
        return Yf, self.input_filters(U, Ubar)

    def input_filters(self, U: np.ndarray, Ubar: Optional[np.ndarray] = None) -> np.ndarray:
        """Return U_f (N x m x r): the predicted outputs driven by the inputs alone."""
        N, r = U.shape
        m = self.m
        if Ubar is None:
            Ubar = np.vstack([0.5 * (U[:-1] + U[1:]), U[-1:]])
        Uf = np.zeros((N, m, r))
        if r:
            Bu = self.Bd[:, 0] if self.Bd.shape[1] else np.zeros(self.F.shape[0])
            for i in range(m):  # every regressor enters as the first input does
                num, den = self._tf(Bu, self.C[i])
                for k in range(r):
                    Uf[:, i, k] = lfilter(num, den, Ubar[:, k])
        return Uf

    def _tf(self, b: np.ndarray, c: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return (num, den) of the SISO transfer function c^T (zI - F)^-1 b.

        den = det(zI - F), and num = det(zI - F + b c^T) - det(zI - F) by the matrix
        determinant lemma.
        """
        key = (b.tobytes(), c.tobytes())
        if key not in self._tfs:
            den = self._den if self._den is not None else np.real(np.poly(self.F))
            self._den = den
            num = np.real(np.poly(self.F - np.outer(b, c))) - den
            self._tfs[key] = (num, den)
        return self._tfs[key]


def segment_responses(pr: Predictor, N: int, starts: List[int]) -> np.ndarray:
    """Return the filtered inputs (N x m x S) of unit steps of an input at ``starts``.

    What :meth:`Predictor.filters` gives for u_k = 1 from sample k0 on, from one step
    response, shifted (the predictor is time-invariant). The held input is the mean of
    the two ends of a period, half a step one sample before k0: half of the response
    shifted by k0 - 1, half shifted by k0.
    """
    base = 0.5 * pr.input_filters(np.ones((N, 1)))[:, :, 0]  # half a step at sample 0
    out = np.zeros((pr.m, N, len(starts)))
    for i in range(pr.m):
        for j, k0 in enumerate(starts):
            if k0 == 0:
                out[i, :, j] = 2.0 * base[:, i]
                continue
            out[i, k0 - 1:, j] += base[:N - k0 + 1, i]
            out[i, k0:, j] += base[:N - k0, i]
    return out.transpose(1, 0, 2)
