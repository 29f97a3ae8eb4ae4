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

"""Small dense linear algebra in numpy alone: what the observer needs at run time.

The matrices here are small (a handful of states), and importing scipy.linalg costs
0.3-0.4 s on the machines this runs on (scipy.signal over a second): more than a node's
whole start-up or a short replay may take. So the run-time path (the nodes, ``tune``,
``replay`` with certified gains from the file) uses these instead; identification and
the simulator's integrator still use scipy. Each function is checked against scipy's
in test_linalg.

* :func:`expm`: the matrix exponential by scaling and squaring with the degree-13 Padé
  approximant (Higham 2005, the method of ``scipy.linalg.expm``), for one matrix or a
  stack;
* :func:`solve_discrete_lyapunov`, :func:`solve_continuous_lyapunov`: by the Kronecker
  form (exact for the sizes here) or, for larger matrices, by doubling;
* :func:`solve_continuous_are`: the stable invariant subspace of the Hamiltonian
  matrix, polished by Newton-Kleinman steps;
* :func:`balance`: diagonal balancing by powers of 2 (LAPACK's ``dgebal``, scaling only);
* :func:`first_order_filter`: y_k = a y_(k-1) + x_k per column, in blocks by doubling
  (what ``scipy.signal.lfilter`` does for a first-order filter).
"""

import math

import numpy as np

__all__ = ['balance', 'expm', 'first_order_filter', 'solve_continuous_are',
           'solve_continuous_lyapunov', 'solve_discrete_lyapunov', 'spectral_radius']

# Padé coefficients b_0 .. b_13 and the theta thresholds of degrees 3, 5, 7, 9, 13
_B13 = (64764752532480000., 32382376266240000., 7771770303897600., 1187353796428800.,
        129060195264000., 10559470521600., 670442572800., 33522128640., 1323241920.,
        40840800., 960960., 16380., 182., 1.)
_PADE = {3: (120., 60., 12., 1.), 5: (30240., 15120., 3360., 420., 30., 1.),
         7: (17297280., 8648640., 1995840., 277200., 25200., 1512., 56., 1.),
         9: (17643225600., 8821612800., 2075673600., 302702400., 30270240., 2162160.,
             110880., 3960., 90., 1.)}
_THETA = ((3, 1.495585217958292e-2), (5, 2.539398330063230e-1), (7, 9.504178996162932e-1),
          (9, 2.097847961257068e0))
_THETA13 = 5.371920351148152


def _pade(A: np.ndarray, m: int):
    """Return (U, V) of the degree-m Padé approximant r = (V - U)^-1 (V + U)."""
    eye = np.broadcast_to(np.eye(A.shape[-1]), A.shape)
    A2 = A @ A
    if m == 13:
        b = _B13
        A4 = A2 @ A2
        A6 = A4 @ A2
        W = A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2)
        U = A @ (W + b[7] * A6 + b[5] * A4 + b[3] * A2 + b[1] * eye)
        Z = A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2)
        V = Z + b[6] * A6 + b[4] * A4 + b[2] * A2 + b[0] * eye
        return U, V
    b = _PADE[m]
    powers = [eye, A2]
    while len(powers) < (m + 1) // 2:
        powers.append(powers[-1] @ A2)
    U = A @ sum(b[2 * k + 1] * P for k, P in enumerate(powers))
    V = sum(b[2 * k] * P for k, P in enumerate(powers))
    return U, V


def _expm_one(A: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(A, 1))
    if not math.isfinite(norm):
        return np.full_like(A, np.nan)
    if norm == 0.0:
        return np.eye(A.shape[0])
    for m, theta in _THETA:
        if norm <= theta:
            U, V = _pade(A, m)
            return np.linalg.solve(V - U, V + U)
    s = max(0, int(math.ceil(math.log2(norm / _THETA13))))
    U, V = _pade(A / 2.0 ** s, 13)
    E = np.linalg.solve(V - U, V + U)
    with np.errstate(over='ignore', invalid='ignore'):  # exp beyond the floats: inf, nan
        for _ in range(s):
            E = E @ E
    return E


def _expm_stack(A: np.ndarray) -> np.ndarray:
    """Return exp of each matrix of a stack (k, n, n): degree 13, per-matrix scaling."""
    norms = np.abs(A).sum(axis=1).max(axis=1)  # the 1-norm of each matrix
    out = np.full_like(A, np.nan)
    ok = np.isfinite(norms)
    if not ok.any():
        return out
    with np.errstate(divide='ignore'):
        s = np.where(norms[ok] > _THETA13,
                     np.ceil(np.log2(np.maximum(norms[ok], 1e-300) / _THETA13)), 0.0)
    s = s.astype(int)
    As = A[ok] / (2.0 ** s)[:, None, None]
    U, V = _pade(As, 13)
    E = np.linalg.solve(V - U, V + U)
    for k in np.unique(s):  # square each group of equal scaling at once
        if k == 0:
            continue
        sel = np.flatnonzero(s == k)
        Ek = E[sel]
        with np.errstate(over='ignore', invalid='ignore'):
            for _ in range(int(k)):
                Ek = Ek @ Ek
        E[sel] = Ek
    out[ok] = E
    return out


def expm(A) -> np.ndarray:
    """Return exp(A) of a square matrix, or of each matrix of a stack (..., n, n)."""
    A = np.asarray(A, dtype=float)
    if A.ndim == 2:
        return _expm_one(A)
    flat = A.reshape(-1, A.shape[-2], A.shape[-1])
    if len(flat) == 1:
        return _expm_one(flat[0]).reshape(A.shape)
    return _expm_stack(flat).reshape(A.shape)


_KRON_MAX = 12  # up to this size the Kronecker forms (n^2 x n^2 solves) are used


def solve_discrete_lyapunov(A, Q) -> np.ndarray:
    """Return X solving X = A X A^T + Q (A stable: spectral radius below 1)."""
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = A.shape[0]
    if n <= _KRON_MAX:
        K = np.eye(n * n) - np.einsum('ij,kl->ikjl', A, A).reshape(n * n, n * n)
        X = np.linalg.solve(K, Q.reshape(-1)).reshape(n, n)
        return 0.5 * (X + X.T)
    X, Ak = Q.copy(), A.copy()
    for _ in range(64):  # doubling: X_(j+1) = X_j + A_j X_j A_j^T, A_(j+1) = A_j^2
        step = Ak @ X @ Ak.T
        X = X + step
        Ak = Ak @ Ak
        if np.linalg.norm(step) <= 1e-16 * np.linalg.norm(X):
            break
    return 0.5 * (X + X.T)


def solve_continuous_lyapunov(A, Q) -> np.ndarray:
    """Return X solving A X + X A^T = Q."""
    A = np.asarray(A, dtype=float)
    Q = np.asarray(Q, dtype=float)
    n = A.shape[0]
    eye = np.eye(n)
    K = np.einsum('ij,kl->ikjl', A, eye) + np.einsum('ij,kl->ikjl', eye, A)
    K = K.reshape(n * n, n * n)
    return np.linalg.solve(K, Q.reshape(-1)).reshape(n, n)


def solve_continuous_are(A, B, Q, R, newton_steps: int = 2) -> np.ndarray:
    """Return the stabilising X of A^T X + X A - X B R^-1 B^T X + Q = 0.

    The stable invariant subspace [U1; U2] of the Hamiltonian [[A, -B R^-1 B^T], [-Q,
    -A^T]] gives X = U2 U1^-1; Newton-Kleinman steps (one Lyapunov solve each) then
    polish it. Raises numpy.linalg.LinAlgError when no stabilising solution is found
    (the pair is not stabilisable or detectable, or R is singular).
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    Q = np.asarray(Q, dtype=float)
    R = np.atleast_2d(np.asarray(R, dtype=float))
    n = A.shape[0]
    Ri = np.linalg.inv(R)
    S = B @ Ri @ B.T
    H = np.block([[A, -S], [-Q, -A.T]])
    w, V = np.linalg.eig(H)
    stable = np.argsort(w.real)[:n]
    if not np.all(w.real[stable] < 0) or np.any(w.real[np.argsort(w.real)[n:]] <= 0):
        raise np.linalg.LinAlgError('Riccati: the Hamiltonian has eigenvalues on the '
                                    'imaginary axis (no stabilising solution)')
    U1, U2 = V[:n, stable], V[n:, stable]
    X = np.real(np.linalg.solve(U1.T, U2.T).T)
    X = 0.5 * (X + X.T)
    for _ in range(newton_steps):
        Ac = A - S @ X
        if np.max(np.linalg.eigvals(Ac).real) >= 0:
            break
        Xn = solve_continuous_lyapunov(Ac.T, -(Q + X @ S @ X))
        X = 0.5 * (Xn + Xn.T)
    if not np.all(np.isfinite(X)):
        raise np.linalg.LinAlgError('Riccati: the solution is not finite')
    return X


def balance(M, iterations: int = 100) -> np.ndarray:
    """Return d (powers of 2) with diag(d)^-1 M diag(d) balanced: rows ~ columns in norm.

    LAPACK's dgebal (3.12) scaling, without permutation, as ``scipy.linalg.matrix_balance(M,
    permute=False)`` returns it: the balanced matrix is ``M[i, j] * d[j] / d[i]``.
    """
    M = np.array(M, dtype=float)
    n = M.shape[0]
    d = np.ones(n)
    for _ in range(iterations):
        converged = True
        for i in range(n):
            col, row = M[:, i], M[i, :]
            c, r = math.sqrt(float(col @ col)), math.sqrt(float(row @ row))
            if c == 0.0 or r == 0.0 or not math.isfinite(c + r):
                continue
            s, f = c + r, 1.0
            g = r / 2.0
            while c < g and f < 1e300 and r > 1e-300:
                f, c, r, g = f * 2.0, c * 2.0, r / 2.0, g / 2.0
            g = c / 2.0
            while g >= r and r < 1e300 and f > 1e-300:
                f, c, r, g = f / 2.0, c / 2.0, r * 2.0, g / 2.0
            if c + r >= 0.95 * s:
                continue
            converged = False
            d[i] *= f
            M[i, :] /= f
            M[:, i] *= f
        if converged:
            break
    return d


def first_order_filter(a, x, z0=None) -> np.ndarray:
    """Return y with y_k = a y_(k-1) + x_k (y_(-1) = z0), per column of x (N x c).

    ``a`` is one coefficient per column (complex allowed, |a| <= 1); z0 defaults to 0.
    In blocks of L samples, y = a^i cumsum(a^-i x) within a block (L chosen per column so
    that |a|^-L stays below 1e250) and a scalar recurrence from block to block: a few
    numpy operations per block, equal to the loop to rounding (what ``scipy.signal.
    lfilter([1], [1, -a], x)`` does).
    """
    x = np.asarray(x)
    one = x.ndim == 1
    X = x[:, None] if one else x
    N, c = X.shape
    a = np.broadcast_to(np.asarray(a), (c,))
    dtype = np.result_type(X, a, float)
    y = np.empty((N, c), dtype=dtype)
    z = np.zeros(c, dtype=dtype) if z0 is None else np.broadcast_to(
        np.asarray(z0, dtype=dtype), (c,))
    for j in range(c):
        y[:, j] = _first_order_column(complex(a[j]) if np.iscomplexobj(a) else float(a[j]),
                                      X[:, j], z[j], dtype)
    return y[:, 0] if one else y


def _first_order_column(a, x: np.ndarray, z0, dtype) -> np.ndarray:
    N = len(x)
    if N == 0:
        return np.zeros(0, dtype=dtype)
    if abs(a) < 1e-300:  # y = x: the recursion has nothing to carry
        return x.astype(dtype)
    decade = -math.log10(abs(a)) if abs(a) < 1.0 else 0.0
    L = int(min(max(250.0 / max(decade, 1e-12), 1.0), 8192.0, float(N)))
    nb = -(-N // L)
    xb = np.zeros(nb * L, dtype=dtype)
    xb[:N] = x
    xb = xb.reshape(nb, L)
    k = np.arange(L, dtype=float)
    if isinstance(a, complex):  # a^i = exp(i log a)
        up = np.exp(k * np.log(a)).astype(dtype)
    else:
        up = np.exp(k * math.log(abs(a))).astype(dtype)
        if a < 0:
            up[1::2] *= -1.0
    inner = np.cumsum(xb / up, axis=1)
    inner *= up  # sum_(l<=i) a^(i-l) x_l within each block
    carry = up * a  # a^(i+1): what the last block's end adds
    aL = a ** L
    s = z0
    for b in range(nb):
        if s != 0:
            inner[b] += carry * s
        s = inner[b, -1]
        if abs(aL) < 1e-300:  # nothing reaches the next blocks
            break
    return inner.reshape(-1)[:N]


def spectral_radius(A) -> float:
    """Return max |eigenvalue| of A (inf when A is not finite)."""
    A = np.asarray(A, dtype=float)
    if not np.all(np.isfinite(A)):
        return math.inf
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def norm2(X) -> float:
    """Return the spectral norm ||X||_2 (the largest singular value), for any finite X.

    LAPACK's SVD can fail to converge on strongly non-normal matrices with entries near
    under- or overflow; X is then scaled to a largest entry of 1 and, should that fail
    too, the largest eigenvalue of X^H X is taken (accurate for the largest). X may be
    complex (eigenvectors).
    """
    X = np.asarray(X)
    X = X if np.iscomplexobj(X) else X.astype(float)
    try:
        return float(np.linalg.norm(X, 2))
    except np.linalg.LinAlgError:
        pass
    s = float(np.max(np.abs(X))) if X.size else 0.0
    if not s > 0 or not math.isfinite(s):
        return s if s == 0 else math.inf
    Xs = X / s
    try:
        return s * float(np.linalg.norm(Xs, 2))
    except np.linalg.LinAlgError:
        return s * math.sqrt(max(float(np.linalg.eigvalsh(Xs.conj().T @ Xs)[-1]), 0.0))


def cond2(X) -> float:
    """Return cond_2(X) = ||X||_2 ||X^-1||_2 (inf when X is singular), for any finite X."""
    X = np.asarray(X)
    try:
        return float(np.linalg.cond(X))
    except np.linalg.LinAlgError:
        pass
    try:
        return norm2(X) * norm2(np.linalg.inv(X))
    except np.linalg.LinAlgError:
        return math.inf
