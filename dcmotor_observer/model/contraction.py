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

"""Contraction analysis of a square matrix M (the error matrix A - GC of eq. (3)).

The error norm never grows, ||exp(M t)|| <= exp(mu t) with mu < 0, when the
logarithmic norm ("damping coefficient", Definition 1) is negative:

* spectral norm, eq. (10): mu2(M) = lambda_max(Q), Q = (M + M^T) / 2  (18);
* Proposition 2, conditions (12)-(14) on M itself, with the bound alpha (16);
* the Gershgorin bound on lambda_max(Q): max_i q_ii + sum_{j != i} |q_ij|;
* a weighted norm ||W e||, W = diag(w) > 0 (a choice of units), and a
  P-norm ||e||_P = sqrt(e^T P e), P = R^T R: the log norm of R M R^-1. In the
  plain norm they bound the error by cond(R) = sqrt(cond(P)) times the
  initial error (the "peak bound").

A :class:`Certificate` holds the verdict, the certified rate, the bounds and
the reason in words. It says "contracting" only when the log norm in its
norm is negative; in the spectral norm that implies sup_t ||exp(Mt)||_2 = 1.
"""

from dataclasses import asdict, dataclass, field
import math
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .linalg import balance, cond2, expm, norm2, solve_continuous_lyapunov
from ..errors import FieldError

EPS = float(np.finfo(float).eps)
NORMS = ('spectral', 'weighted', 'lyapunov')  # the norms a certificate is stated in


def _square(M) -> np.ndarray:
    M = np.asarray(M, dtype=float)
    if M.ndim != 2 or M.shape[0] != M.shape[1] or M.shape[0] == 0:
        raise ValueError(f'matrix: shape {M.shape} is not a non-empty square matrix')
    if not np.all(np.isfinite(M)):
        raise ValueError(f'matrix: has non-finite entries: {M.tolist()}')
    return M


def symmetric_part(M) -> np.ndarray:
    """Return Q = (M + M^T) / 2, eq. (18)."""
    M = _square(M)
    return 0.5 * (M + M.T)


def log_norm(M) -> float:
    """Return the spectral-norm log norm mu2(M) = lambda_max((M + M^T)/2), eq. (10)."""
    return float(np.linalg.eigvalsh(symmetric_part(M))[-1])


def gershgorin_bound(M) -> float:
    """Return max_i (q_ii + sum_{j!=i} |q_ij|) of Q = (M + M^T)/2: a bound on mu2(M)."""
    Q = symmetric_part(M)
    off = np.abs(Q).sum(axis=1) - np.abs(np.diag(Q))
    return float(np.max(np.diag(Q) + off))


def proposition2(M) -> Tuple[bool, float, List[str]]:
    """Check Proposition 2's conditions (12)-(14) on M; return (holds, alpha (16), failures).

    (12) a_ii < 0; (13) |a_ii| > sum_{j!=i} |a_ij| (rows); (14) |a_ii| >
    sum_{j!=i} |a_ji| (columns). alpha = max_i (a_ii + sum_{j!=i} |(a_ij + a_ji)/2|).
    """
    M = _square(M)
    A = np.abs(M)
    diag = np.diag(M)
    rows = A.sum(axis=1) - np.abs(diag)
    cols = A.sum(axis=0) - np.abs(diag)
    failures = []
    for i in range(M.shape[0]):
        k = i + 1
        if not diag[i] < 0:
            failures.append(f'(12) a_{k}{k} = {diag[i]:.6g} is not < 0')
        if not abs(diag[i]) > rows[i]:
            failures.append(f'(13) |a_{k}{k}| = {abs(diag[i]):.6g} <= row sum {rows[i]:.6g}')
        if not abs(diag[i]) > cols[i]:
            failures.append(f'(14) |a_{k}{k}| = {abs(diag[i]):.6g} <= column sum {cols[i]:.6g}')
    return not failures, gershgorin_bound(M), failures


def spectral_abscissa(M) -> float:
    """Return max_i Re lambda_i(M), the asymptotic rate (gamma of eq. (5))."""
    return float(np.max(np.linalg.eigvals(_square(M)).real))


MODAL_CONDITION = 1e6  # exp(M t) = V exp(L t) V^-1 when cond(V) is below this


def exp_stack(M: np.ndarray, times) -> np.ndarray:
    """Return exp(M t) for each t of ``times`` (k x n x n).

    By the eigendecomposition M = V L V^-1 when V is well conditioned (relative error about
    cond(V) eps, below 1e-10), else by one matrix exponential per t.
    """
    times = np.asarray(times, dtype=float)
    w, V = np.linalg.eig(M)
    try:
        Vi = np.linalg.inv(V)
        cond = float(norm2(V) * norm2(Vi))
    except np.linalg.LinAlgError:
        cond = math.inf
    if cond <= MODAL_CONDITION:
        with np.errstate(over='ignore', invalid='ignore'):
            E = (V[None] * np.exp(np.outer(times, w))[:, None, :]) @ Vi
        return E.real if np.iscomplexobj(E) else E
    return expm(times[:, None, None] * M[None, :, :])


def _norms(M, times) -> np.ndarray:
    """Return ||exp(M t)||_2 for each t (the largest eigenvalue of E^T E, vectorised)."""
    E = exp_stack(M, times)
    if not np.all(np.isfinite(E)):
        return np.full(len(E), math.inf)
    # scaled to a largest entry of 1: entries near under- or overflow (a long horizon)
    # would otherwise make the eigenvalue solver fail to converge
    s = np.max(np.abs(E), axis=(1, 2))
    s = np.where(s > 0, s, 1.0)
    En = E / s[:, None, None]
    gram = np.einsum('kji,kjl->kil', En, En)
    try:
        top = np.linalg.eigvalsh(gram)[:, -1]
    except np.linalg.LinAlgError:
        top = np.array([_largest_square(e) for e in En])
    return s * np.sqrt(np.maximum(top, 0.0))


def _largest_square(E: np.ndarray) -> float:
    """Return sigma_max(E)^2, or where LAPACK does not converge its upper bound ||E||_F^2."""
    try:
        return float(np.linalg.svd(E, compute_uv=False)[0]) ** 2
    except np.linalg.LinAlgError:
        return float(np.sum(E * E))  # >= sigma_max^2: a bound that stays on the safe side


def _bounded_marginal(M: np.ndarray, tol: float) -> bool:
    """Return whether exp(Mt) stays bounded with eigenvalues on the imaginary axis.

    It does when every such eigenvalue is semisimple: its geometric multiplicity
    (n - rank(M - lambda I)) equals its algebraic one.
    """
    eig = np.linalg.eigvals(M)
    n = M.shape[0]
    for lam in eig[np.abs(eig.real) <= tol]:
        mult = int(np.sum(np.abs(eig - lam) <= 1e3 * tol))
        rank = np.linalg.matrix_rank(M - lam * np.eye(n), tol=1e3 * tol * max(1.0, n))
        if n - rank < mult:
            return False
    return True


def peak_factor(M, rtol: float = 1e-4, max_evaluations: int = 4000) -> Tuple[float, float]:
    """Return (sup_{t>=0} ||exp(M t)||_2, a time where it is reached): the worst growth.

    It is 1 (at t = 0) when mu2(M) <= 0, and infinite when exp(Mt) is unbounded (an
    eigenvalue with positive real part, or a Jordan block on the imaginary axis).
    Otherwise the sup is found by branch and bound, to the relative tolerance rtol:
    on [t_i, t_i+1] the norm is at most ||exp(M t_i)|| exp(mu2 (t - t_i)) (Definition
    1), so every interval whose bound exceeds the best value found is halved until
    none does. Past a horizon T with ||exp(MT)|| < 1 nothing larger can come:
    ||exp(M (kT + s))|| <= ||exp(MT)||^k ||exp(Ms)||. With eigenvalues on the imaginary
    axis (bounded, semisimple) the sup may only be approached: the horizon is then 40
    time constants of the slowest decaying mode. ``max_evaluations`` caps the work (the
    value is then a lower bound, within the last bound's margin).
    """
    M = _square(M)
    mu = log_norm(M)
    if mu <= 0:
        return 1.0, 0.0
    # sup_t ||exp(M t)|| is invariant under time scaling: work with M / ||M||, so that
    # matrices of any magnitude take the same path, then scale the time back.
    scale = float(norm2(M))
    M1 = M / scale
    mu1 = mu / scale
    tol = 1e-9
    eig = np.linalg.eigvals(M1)
    alpha = float(np.max(eig.real))
    if alpha > tol:
        return math.inf, math.inf
    with np.errstate(over='ignore', invalid='ignore'):
        if alpha >= -tol:  # eigenvalues on the imaginary axis
            if not _bounded_marginal(M1, tol):
                return math.inf, math.inf
            decaying = eig.real[eig.real < -tol]
            horizon = 40.0 / -float(np.max(decaying)) if len(decaying) else 40.0
        else:
            horizon = 4.0 / -alpha
            for _ in range(60):
                if _norms(M1, [horizon])[0] < 1.0:
                    break
                horizon *= 2.0
        t = np.unique(np.concatenate([[0.0], np.geomspace(1e-6 * horizon, horizon, 400),
                                      np.linspace(0.0, horizon, 200)]))
        n = _norms(M1, t)
        if not np.all(np.isfinite(n)):
            return math.inf, math.inf
        while len(t) < max_evaluations:
            best = float(np.max(n))
            bound = n[:-1] * np.exp(mu1 * np.diff(t))
            split = np.flatnonzero(bound > best * (1.0 + rtol))
            if len(split) == 0:
                break
            mid = 0.5 * (t[split] + t[split + 1])
            t = np.concatenate([t, mid])
            n = np.concatenate([n, _norms(M1, mid)])
            order = np.argsort(t)
            t, n = t[order], n[order]
    k = int(np.argmax(n))
    return float(n[k]), float(t[k]) / scale


def transformed(M, T) -> np.ndarray:
    """Return T M T^-1: M in the coordinates of the norm ||T e||."""
    T = np.asarray(T, dtype=float)
    return T @ _square(M) @ np.linalg.inv(T)


def balancing_weights(M) -> np.ndarray:
    """Return diagonal weights w (powers of 2) that balance M: automatic units.

    diag(w) M diag(w)^-1 has rows and columns of comparable norm
    (:func:`dcmotor_observer.model.linalg.balance`). For an error in (rad, A, rad/s, rad/s^2)
    this is the choice of units in which the error dynamics are least
    non-normal (docs/derivations.md, "Contraction, log norms, Gershgorin").
    """
    M = _square(M)
    with np.errstate(all='ignore'):
        scale = balance(M)
    w = 1.0 / np.asarray(scale, dtype=float)
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        return np.ones(M.shape[0])  # degenerate entries (denormals): keep the units
    return w


def peak_bound_of(T, w) -> float:
    """Return cond(R), R = T W^-1: the peak of ||W e(t)|| / ||W e(0)|| the norm ||T e|| allows."""
    return float(cond2(np.asarray(T, dtype=float) / np.asarray(w, dtype=float)))


def lyapunov_metric(M, max_peak: float = 10.0, weights: Optional[Sequence[float]] = None,
                    candidates: int = 48, hints: Sequence[np.ndarray] = (),
                    rate: Optional[float] = None) -> Optional[np.ndarray]:
    """Return T = R W whose norm ||T e|| certifies the fastest rate for M.

    W = diag(weights) fixes the units (default: :func:`balancing_weights`).
    In those units, among P = R^T R solving (Mw + s I)^T P + P (Mw + s I) = -I
    for shifts s in (0, -spectral abscissa), Mw = W M W^-1, P = I, and the ``hints``
    (transforms T found before, e.g. by the tuner or stored in a parameter file), pick the
    one with the most negative log norm whose peak bound cond(R) = sqrt(cond(P)) <=
    max_peak. Every candidate's log norm is computed exactly, so the choice is heuristic
    but the certificate is not. Returns None when M is not Hurwitz.

    ``rate`` [1/s]: pick instead, among the candidates that certify at least this rate,
    the one with the lowest peak bound (the tuner's choice: a metric with room to spare,
    which then still certifies the next gains it tries); None when none does.
    """
    M = _square(M)
    n = M.shape[0]
    w = balancing_weights(M) if weights is None else np.asarray(weights, dtype=float)
    W = np.diag(w)
    Mw = transformed(M, W)
    alpha = spectral_abscissa(M)
    best_R, best_mu = np.eye(n), log_norm(Mw)
    if alpha >= 0:
        return None if best_mu >= 0 else W
    found = [(best_R, best_mu, 1.0)]  # (R, log norm, peak bound cond(R))
    for T in hints:
        R = np.asarray(T, dtype=float) / w  # T W^-1
        if np.all(np.isfinite(R)):
            found.append((R, log_norm(transformed(Mw, R)), float(cond2(R))))
    shifts = -alpha * (1.0 - np.geomspace(1.0, 1e-3, candidates))
    for P in _shifted_lyapunov(Mw, shifts):
        P = 0.5 * (P + P.T)
        try:
            ev = np.linalg.eigvalsh(P)
            if not np.all(np.isfinite(ev)) or ev[0] <= 0 or \
                    math.sqrt(ev[-1] / ev[0]) > max_peak:
                continue
            R = np.linalg.cholesky(P / ev[0]).T
        except (np.linalg.LinAlgError, ValueError):
            continue
        found.append((R, log_norm(transformed(Mw, R)), math.sqrt(ev[-1] / ev[0])))
    found = [f for f in found if f[2] <= max_peak]
    if rate is None:
        return min(found, key=lambda f: f[1])[0] @ W
    enough = [f for f in found if -f[1] >= rate]
    return min(enough, key=lambda f: f[2])[0] @ W if enough else None


def _shifted_lyapunov(Mw: np.ndarray, shifts: np.ndarray):
    """Yield P solving (Mw + s I)^T P + P (Mw + s I) = -I for each shift s.

    From one eigendecomposition Mw = V L V^-1: P = V^-T X V^-1 with X_ij = -(V^T V)_ij /
    (l_i + l_j + 2 s), for all shifts at once. Where V is ill-conditioned, one Kronecker
    solve per shift instead. A candidate only proposes a norm: its log norm is computed
    exactly by the caller, so an inaccurate P weakens a candidate, never the certificate.
    """
    n = Mw.shape[0]
    w, V = np.linalg.eig(Mw)
    try:
        Vi = np.linalg.inv(V)
        cond = float(norm2(V) * norm2(Vi))
    except np.linalg.LinAlgError:
        cond = math.inf
    with np.errstate(all='ignore'):
        if cond <= MODAL_CONDITION:
            C = V.T @ V
            X = -C[None] / (w[:, None] + w[None, :] + 2.0 * shifts[:, None, None])
            P = np.real(Vi.T[None] @ X @ Vi[None])
            yield from P
            return
        for s in shifts:
            try:
                yield solve_continuous_lyapunov(Mw.T + s * np.eye(n), -np.eye(n))
            except np.linalg.LinAlgError:
                continue


@dataclass(frozen=True)
class Certificate:
    """The verdict of a contraction check of M in one norm.

    log_norm is mu of M in the chosen norm ||T e|| (T = I: spectral; diagonal:
    weighted; Cholesky factor of P: lyapunov); rate = -log_norm [1/s];
    peak_bound bounds ||e(t)|| / ||e(0)|| in the plain norm (cond(T) when
    contracting); peak_factor is the exact sup_t ||exp(Mt)||_2.
    """

    matrix: List[List[float]]
    norm: str
    transform: List[List[float]]
    log_norm: float
    log_norm_spectral: float
    gershgorin_bound: float
    proposition2: bool
    proposition2_alpha: float
    proposition2_failures: List[str]
    eigenvalues: List[List[float]]
    spectral_abscissa: float
    peak_factor: float
    peak_time: float
    peak_bound: float
    peak_bound_weighted: float
    contracting: bool
    rate: float
    reason: str
    dt: Optional[float] = None
    discrete_norm: Optional[float] = None
    discrete_bound: Optional[float] = None
    conditions: List[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        """Return a JSON-ready dict (inf as the string 'inf')."""
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return str(v)
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v
        return {k: clean(v) for k, v in asdict(self).items()}


def _norm_transform(M: np.ndarray, norm: str, weights, max_peak: float, transform,
                    hints: Sequence[np.ndarray]) -> np.ndarray:
    """Return T of the norm ||T e|| a certificate is stated in (see :func:`certify`)."""
    n = M.shape[0]
    if transform is not None:
        return np.asarray(transform, dtype=float)
    if norm == 'weighted':
        w = np.asarray(weights if weights is not None else np.ones(n), dtype=float)
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise FieldError('ObserverDesign.weights', np.asarray(weights).tolist(),
                             f'must be {n} finite numbers > 0')
        return np.diag(w)
    if norm == 'lyapunov':
        T = lyapunov_metric(M, max_peak=max_peak, weights=weights, hints=hints)
        if T is None:
            T = np.eye(n)
        return T
    return np.eye(n)


def _contracting_reason(where: str, mu: float, condR: float, condT: float) -> str:
    """Return the verdict of a contracting matrix, with its peak bounds when above 1."""
    reason = (f'contracting in {where}: log norm {mu:.6g} 1/s < 0, so the error norm '
              f'shrinks at least as exp({mu:.6g} t)')
    if condR > 1 + 1e-9:
        reason += (f'; relative to the weighted norm ||W e|| it never exceeds {condR:.4g} x '
                   'its initial value')
    if condT > 1 + 1e-9:
        reason += f'; in the plain norm never {condT:.4g} x'
    return reason


def _refusal_reason(where: str, mu: float, threshold: float, size: float, abscissa: float,
                    peak: float) -> str:
    """Return why a matrix is not certified: rounding, a growing mode, or peaking.

    ``size`` is ||T M T^-1||, ``threshold`` [1/s] the rounding error of its log norm.
    """
    if mu < 0:
        return (f'not certified in {where}: log norm {mu:.6g} 1/s is negative but within '
                f'the rounding error ({threshold:.3g} 1/s) of a matrix of norm '
                f'{size:.3g}')
    if abscissa >= 0:
        return (f'not contracting: an eigenvalue has real part {abscissa:.6g} >= 0, the '
                'error does not decay')
    return (f'not contracting in {where}: log norm {mu:.6g} 1/s >= 0 although the '
            f'eigenvalues decay (abscissa {abscissa:.6g}); the error can grow to '
            f'{peak:.4g} x its initial value before it decays (peaking)')


def _discrete(M: np.ndarray, T: np.ndarray, mu: float, dt: Optional[float]
              ) -> Tuple[Optional[float], Optional[float]]:
    """Return (||exp(M dt)|| in the norm ||T e||, its bound exp(mu dt)); None without dt."""
    if dt is None:
        return None, None
    Phi = transformed(expm(M * dt), T)
    return float(norm2(Phi)), (math.exp(mu * dt) if mu * dt < 700 else math.inf)


def certify(M, norm: str = 'spectral', weights: Optional[Sequence[float]] = None,
            max_peak: float = 10.0, dt: Optional[float] = None,
            transform: Optional[np.ndarray] = None, tol: float = 64 * EPS,
            hints: Sequence[np.ndarray] = ()) -> Certificate:
    """Certify (or refuse) that exp(M t) contracts in the chosen norm.

    norm: 'spectral' (eq. (10)), 'weighted' (||diag(weights) e||) or 'lyapunov'
    (a P-norm found by :func:`lyapunov_metric`, peak bound <= max_peak).
    ``transform`` overrides the norm with ||transform e||; ``hints`` are extra candidate
    transforms of the lyapunov norm (:func:`lyapunov_metric`). dt [s] adds the
    discrete map's ||exp(M dt)|| and its bound exp(mu dt) in the same norm.
    Contracting means mu < -tol * n * ||T M T^-1||: negative beyond the rounding error of
    the symmetric eigenvalue problem (about eps ||M||), so that a stiff matrix such as
    diag(-1e13, -2) is certified at -2 1/s while a log norm of -1e-15 on a matrix of norm
    1 is not.
    """
    M = _square(M)
    n = M.shape[0]
    if norm not in NORMS:
        raise FieldError('ObserverDesign.norm', norm, f'is not one of {", ".join(NORMS)}')
    T = _norm_transform(M, norm, weights, max_peak, transform, hints)
    MT = transformed(M, T)
    mu = log_norm(MT)
    mu2 = log_norm(M)
    prop, alpha, failures = proposition2(M)
    eig = np.linalg.eigvals(M)
    eig = eig[np.lexsort((eig.imag, eig.real))]
    abscissa = float(np.max(eig.real))
    peak, t_peak = peak_factor(M)
    condT = float(cond2(T))
    # the units part W of T = R W is its row-norm-free diagonal scaling
    if norm == 'lyapunov' and transform is None:
        w = balancing_weights(M) if weights is None else np.asarray(weights, dtype=float)
        condR = peak_bound_of(T, w)
    else:
        condR = 1.0 if norm != 'lyapunov' else condT
    threshold = tol * n * float(norm2(MT))
    contracting = mu < -threshold
    where = {'spectral': 'the spectral norm', 'weighted': 'the weighted norm ||W e||',
             'lyapunov': 'the P-norm ||e||_P'}[norm if transform is None else 'lyapunov']
    reason = _contracting_reason(where, mu, condR, condT) if contracting else \
        _refusal_reason(where, mu, threshold, norm2(MT), abscissa, peak)
    d_norm, d_bound = _discrete(M, T, mu, dt)
    return Certificate(
        matrix=M.tolist(), norm=norm if transform is None else 'lyapunov',
        transform=T.tolist(), log_norm=mu, log_norm_spectral=mu2,
        gershgorin_bound=gershgorin_bound(MT), proposition2=prop, proposition2_alpha=alpha,
        proposition2_failures=failures, eigenvalues=[[float(e.real), float(e.imag)] for e in eig],
        spectral_abscissa=abscissa, peak_factor=peak, peak_time=t_peak,
        peak_bound=condT if contracting else math.inf,
        peak_bound_weighted=condR if contracting else math.inf, contracting=bool(contracting),
        rate=-mu, reason=reason, dt=dt, discrete_norm=d_norm, discrete_bound=d_bound)


@dataclass(frozen=True)
class DisturbanceBound:
    """What an unmodelled input d(t), entering the error as e' = M e + b d, does to c^T e.

    steady: |c^T M^-1 b| per unit of a constant d (the exact steady error);
    certified: ||c^T T^-1|| ||T b|| / rate per unit of any |d(t)| <= 1, from the
    contraction ||T e(t)|| <= exp(-rate t) ||T e(0)||: the bound holds for every
    disturbance of that size, however it varies;
    step_peak: sup_t |c^T exp(Mt) b| per unit of an initial error b (a step in a state
    that the observer estimates, e.g. the load: exact, sampled to 1e-4).
    """

    steady: float
    certified: float
    step_peak: float


def disturbance_bound(M, T, b, c, rate: float) -> DisturbanceBound:
    """Return the :class:`DisturbanceBound` of the error matrix M in the norm ||T e||."""
    M = _square(M)
    T = np.asarray(T, dtype=float)
    b = np.asarray(b, dtype=float).reshape(-1)
    c = np.asarray(c, dtype=float).reshape(-1)
    try:
        steady = float(abs(c @ np.linalg.solve(M, b)))
    except np.linalg.LinAlgError:
        steady = math.inf
    if rate > 0:
        certified = float(np.linalg.norm(c @ np.linalg.inv(T)) * np.linalg.norm(T @ b) / rate)
    else:
        certified = math.inf
    alpha = spectral_abscissa(M)
    if alpha < 0:
        scale = float(norm2(M))
        t = np.concatenate([[0.0], np.geomspace(1e-4, 40.0 * scale / -alpha, 2000)]) / scale
        with np.errstate(all='ignore'):
            E = exp_stack(M, t) @ b
        step_peak = float(np.max(np.abs(E @ c)))
    else:
        step_peak = math.inf
    return DisturbanceBound(steady, certified, step_peak)
