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

"""Statistics the fits share: a robust spread, the innovations' likelihood, the curvature.

The parameters' standard deviations come from the curvature of a negative log-likelihood
(:func:`hessian_std`); the likelihood of a predictor's innovations is :func:`nll`.
"""

import math

import numpy as np


def robust_std(x: np.ndarray) -> float:
    """Return the standard deviation of x's finite values from their MAD (nan: none)."""
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return math.nan
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def nll(r: np.ndarray, S: np.ndarray) -> float:
    """Return the Gaussian negative log-likelihood of innovations r (N x m), covariance S."""
    N = len(r)
    sign, logdet = np.linalg.slogdet(S)
    if sign <= 0:
        return math.inf
    Si = np.linalg.inv(S)
    return 0.5 * (N * logdet + float(np.einsum('ki,ij,kj->', r, Si, r)))


def hessian_std(f, x: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """Return sqrt(diag(H^-1)) of f at x (a numerical Hessian): the parameters' std.

    nan where the curvature does not determine a parameter (H not positive definite: a
    flat or ill-posed direction, i.e. a poorly excited parameter).
    """
    k = len(x)
    H = np.zeros((k, k))
    for i in range(k):
        for j in range(i, k):
            ei = np.zeros(k)
            ej = np.zeros(k)
            ei[i] = h
            ej[j] = h
            H[i, j] = H[j, i] = (f(x + ei + ej) - f(x + ei - ej) - f(x - ei + ej) +
                                 f(x - ei - ej)) / (4 * h * h)
    out = np.full(k, math.nan)
    if not np.all(np.isfinite(H)):
        return out
    try:
        w, V = np.linalg.eigh(H)
    except np.linalg.LinAlgError:
        return out
    if w[0] <= 0:
        return out
    cov = (V / w) @ V.T
    return np.sqrt(np.diag(cov))
