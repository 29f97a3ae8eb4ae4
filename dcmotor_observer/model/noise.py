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

"""What noise does to the discrete observer: the predicted steady-state error and residual.

The observer (2) with gain G is stepped exactly between samples (:mod:`observer`,
first-order hold). With measured outputs y_k = C x_k + n_k, noisy inputs
u_k + nu_k and process noise w(t) (the random walks of the unmodelled torque and, for
``current_filtered``, of the motor torque), the error e = x - x_hat obeys, exactly
for the linear part (docs/tuning.md, "The error of the sampled observer"):

    e_k = Phi e_{k-1} + xi_k - Gp N v_{k-1} - Gc N v_k,     Phi = exp(M dt), M = A - GC,

with v_k = [n_k; nu_k] white (covariance V), N = [G + dg/dy, B + dg/du] how they enter
the injection, and xi_k = int exp(M s) w ds (covariance Qd, Van Loan). Then
z_k = e_k + Gc N v_k is a first-order recursion z_k = Phi z_{k-1} + xi_k - H v_{k-1},
H = (Phi Gc + Gp) N, whose stationary covariance solves a discrete Lyapunov equation;
Cov(e) = Cov(z) + Gc N V N^T Gc^T, and the a posteriori residual r_k = y_k - C x_hat_k
= C z_k + (S - C Gc N) v_k (S picks n from v).

Nothing here depends on ROS; :mod:`tuning` minimises the predicted velocity error and
:mod:`estimator`'s residual monitor compares the real residuals with the predicted ones.
"""

from dataclasses import dataclass
import math
from typing import Optional, Tuple

import numpy as np

from .linalg import expm, solve_discrete_lyapunov, spectral_radius
from .observer import generator


@dataclass(frozen=True)
class NoiseInputs:
    """The noise that reaches an observer design, in its own coordinates.

    output_std (m): std of each output's noise per sample; output_jacobian (n x m):
    dg/dy, how output noise also enters through the injection g; input_effect (n x r):
    dx'/du times each input noise's std (per sample); process (n x n): continuous
    process-noise intensity Qc.
    """

    output_std: np.ndarray
    output_jacobian: np.ndarray
    input_effect: np.ndarray
    process: np.ndarray


@dataclass(frozen=True)
class Prediction:
    """The predicted steady state: error std per state, residual std per output."""

    state_std: np.ndarray
    residual_std: np.ndarray
    velocity_index: int
    finite: bool

    @property
    def velocity_std(self) -> float:
        """Return the predicted std [rad/s] of the velocity error."""
        return float(self.state_std[self.velocity_index]) if self.finite else math.inf


def process_discretised(M: np.ndarray, Qc: np.ndarray, dt: float) -> np.ndarray:
    """Return int_0^dt exp(M s) Qc exp(M^T s) ds (Van Loan's method)."""
    n = M.shape[0]
    if not np.any(Qc):
        return np.zeros((n, n))
    E = expm(_van_loan(M, Qc, dt))
    Q = E[n:, n:].T @ E[:n, n:]
    return 0.5 * (Q + Q.T)


def _van_loan(M: np.ndarray, Qc: np.ndarray, dt: float) -> np.ndarray:
    """Return [[-M, Qc], [0, M^T]] dt, whose exponential gives the discretised Qc."""
    n = M.shape[0]
    Y = np.zeros((2 * n, 2 * n))
    Y[:n, :n] = -M * dt
    Y[:n, n:] = Qc * dt
    Y[n:, n:] = M.T * dt
    return Y


def _frechet_adjoint(X: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Return L(X^T, W), the gradient of tr(W^T exp(X)) with respect to X.

    L(X, E), the Frechet derivative of exp at X in the direction E, is the upper right
    block of exp([[X, E], [0, X]]); tr(W^T L(X, E)) = tr(L(X^T, W)^T E).
    """
    n = X.shape[0]
    B = np.zeros((2 * n, 2 * n))
    B[:n, :n] = X.T
    B[n:, n:] = X.T
    B[:n, n:] = W
    return expm(B)[:n, n:]


def _scaled_lyapunov(Phi: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Solve P = Phi P Phi^T + Q in units that make the diagonal of Q comparable."""
    d = np.sqrt(np.maximum(np.diag(Q), 0.0))
    floor = max(float(np.max(d)), 1e-300) * 1e-9
    d = np.maximum(d, floor)
    D = np.diag(1.0 / d)
    Di = np.diag(d)
    Phis, Qs = D @ Phi @ Di, D @ Q @ D
    Ps = solve_discrete_lyapunov(Phis, Qs)
    # a solve that went wrong (a nearly singular system): say so rather than trust it
    resid = np.linalg.norm(Ps - Phis @ Ps @ Phis.T - Qs)
    if not resid <= 1e-6 * max(np.linalg.norm(Qs), np.linalg.norm(Ps)) or \
            np.min(np.linalg.eigvalsh(Ps)) < -1e-9 * np.max(np.abs(Ps)):
        raise np.linalg.LinAlgError('the discrete Lyapunov equation is too ill-conditioned')
    return Di @ Ps @ Di


@dataclass(frozen=True)
class _Pass:
    """The intermediate results of one prediction (what the gradient reuses)."""

    Xf: np.ndarray  # the FOH generator times dt
    Phi: np.ndarray
    Gp: np.ndarray
    Gc: np.ndarray
    Y: np.ndarray  # Van Loan's matrix
    F: np.ndarray  # its exponential
    N: np.ndarray
    V: np.ndarray
    K: np.ndarray  # Phi Gc + Gp
    H: np.ndarray
    Pz: np.ndarray
    GcN: np.ndarray
    Pe: np.ndarray
    Rr: np.ndarray
    Qd: np.ndarray  # the discretised process noise (symmetrised)
    D: np.ndarray  # how the sample's own noise enters its residual: r = C z + D w


def _forward(system, G: np.ndarray, dt: float, noise: NoiseInputs) -> Optional[_Pass]:
    """Return the prediction's intermediate results; None when Phi is not stable."""
    n, m = system.n, system.m
    M = system.error_matrix(G)
    Xf = generator(M) * dt
    E = expm(Xf)
    Phi, Gamma0, Gamma2 = E[:n, :n], E[:n, n:2 * n], E[:n, 2 * n:]
    if not np.all(np.isfinite(Phi)) or spectral_radius(Phi) >= 1.0:
        return None
    Gc = Gamma2 / dt
    Gp = Gamma0 - Gc
    Y = _van_loan(M, noise.process, dt)
    F = expm(Y) if np.any(noise.process) else np.eye(2 * n)
    Qd = F[n:, n:].T @ F[:n, n:]
    Qd = 0.5 * (Qd + Qd.T)
    r = noise.input_effect.shape[1]
    N = np.hstack([G + noise.output_jacobian, noise.input_effect])
    V = np.zeros((m + r, m + r))
    V[:m, :m] = np.diag(np.asarray(noise.output_std, dtype=float) ** 2)
    V[m:, m:] = np.eye(r)
    K = Phi @ Gc + Gp
    H = K @ N
    Q = Qd + H @ V @ H.T
    GcN = Gc @ N
    if not np.any(Q):
        Pz = np.zeros((n, n))
    else:
        Pz = _scaled_lyapunov(Phi, Q)
    Pe = Pz + GcN @ V @ GcN.T
    S = np.hstack([np.eye(m), np.zeros((m, r))])
    D = S - system.C @ GcN
    Rr = system.C @ Pz @ system.C.T + D @ V @ D.T
    return _Pass(Xf, Phi, Gp, Gc, Y, F, N, V, K, H, Pz, GcN, Pe, Rr, Qd, D)


def _forward_quiet(system, G, dt: float, noise: NoiseInputs) -> Optional[_Pass]:
    """Return :func:`_forward`'s results, or None where it fails (an unstable Phi too)."""
    try:
        with np.errstate(all='ignore'):
            return _forward(system, np.asarray(G, dtype=float), dt, noise)
    except (np.linalg.LinAlgError, ValueError):
        return None


def predict(system, G: np.ndarray, dt: float, noise: NoiseInputs,
            velocity_index: int) -> Prediction:
    """Return the predicted steady-state error and residual of the sampled observer."""
    n, m = system.n, system.m
    f = _forward_quiet(system, G, dt, noise)
    if f is None:
        return Prediction(np.full(n, math.inf), np.full(m, math.inf), velocity_index, False)
    state = np.sqrt(np.maximum(np.diag(f.Pe), 0.0))
    resid = np.sqrt(np.maximum(np.diag(f.Rr), 0.0))
    finite = bool(np.all(np.isfinite(state)) and np.all(np.isfinite(resid)))
    return Prediction(state, resid, velocity_index, finite)


def mean_residual_std(system, G: np.ndarray, dt: float, noise: NoiseInputs,
                      alpha: float) -> np.ndarray:
    """Return the stationary std of each output's moving mean of residuals (m).

    The mean is m_k = (1 - alpha) m_(k-1) + alpha r_k, r_k = C z_k + D w_k the residual of
    the sampled observer (z_k = Phi z_(k-1) + H w_k + q_k, see :func:`predict`): the
    state [z; m] is linear in the noise, so its covariance solves one discrete Lyapunov
    equation. Residuals of an observer are correlated from sample to sample; this is the
    spread their mean really has, not r's std / sqrt(samples). Infinite where the
    prediction is.
    """
    n, m = system.n, system.m
    f = _forward_quiet(system, G, dt, noise)
    if f is None:
        return np.full(m, math.inf)
    C = system.C
    A = np.zeros((n + m, n + m))
    A[:n, :n] = f.Phi
    A[n:, :n] = alpha * C @ f.Phi
    A[n:, n:] = (1.0 - alpha) * np.eye(m)
    B = np.vstack([f.H, alpha * (C @ f.H + f.D)])
    L = np.vstack([np.eye(n), alpha * C])
    Q = B @ f.V @ B.T + L @ f.Qd @ L.T
    try:
        with np.errstate(all='ignore'):
            P = _scaled_lyapunov(A, Q)
    except (np.linalg.LinAlgError, ValueError):
        return np.full(m, math.inf)
    out = np.sqrt(np.maximum(np.diag(P)[n:], 0.0))
    return out if np.all(np.isfinite(out)) else np.full(m, math.inf)


def variance_gradient(system, G: np.ndarray, dt: float, noise: NoiseInputs,
                      index: int) -> Tuple[float, np.ndarray]:
    """Return the predicted error variance of state ``index`` and its gradient in G.

    Reverse mode through :func:`predict`'s computation (docs/tuning.md, "The gradient"):
    one more discrete Lyapunov equation (the adjoint Lam = Phi^T Lam Phi + e e^T) and the
    adjoint Frechet derivatives of the two matrix exponentials (FOH and Van Loan).
    Returns (inf, zeros) where the prediction is not finite (Phi not stable).
    """
    G = np.asarray(G, dtype=float)
    n, m = system.n, system.m
    try:
        with np.errstate(all='ignore'):
            f = _forward(system, G, dt, noise)
    except (np.linalg.LinAlgError, ValueError):
        f = None
    if f is None or not math.isfinite(f.Pe[index, index]):
        return math.inf, np.zeros_like(G)
    S = np.zeros((n, n))
    S[index, index] = 1.0
    Lam = solve_discrete_lyapunov(f.Phi.T, S)
    bH = 2.0 * Lam @ f.H @ f.V
    bGcN = 2.0 * S @ f.GcN @ f.V
    bPhi = 2.0 * Lam @ f.Phi @ f.Pz + bH @ f.N.T @ f.Gc.T
    bGc = f.Phi.T @ bH @ f.N.T + bGcN @ f.N.T
    bGp = bH @ f.N.T
    bN = f.K.T @ bH + f.Gc.T @ bGcN
    bE = np.zeros((3 * n, 3 * n))
    bE[:n, :n] = bPhi
    bE[:n, n:2 * n] = bGp  # Gp = Gamma0 - Gamma2 / dt, Gc = Gamma2 / dt
    bE[:n, 2 * n:] = (bGc - bGp) / dt
    bM = dt * _frechet_adjoint(f.Xf, bE)[:n, :n]
    if np.any(noise.process):  # Qd = F22^T F12 of Van Loan's exponential F
        bF = np.zeros((2 * n, 2 * n))
        bF[n:, n:] = f.F[:n, n:] @ Lam
        bF[:n, n:] = f.F[n:, n:] @ Lam
        bY = _frechet_adjoint(f.Y, bF)
        bM += dt * (bY[n:, n:].T - bY[:n, :n])
    grad = bN[:, :m] - bM @ system.C.T  # N = [G + dg/dy, ...], M = A - G C
    return float(f.Pe[index, index]), grad


@dataclass(frozen=True)
class Shares:
    """How each noise source adds to the predicted errors (the prediction is linear in them).

    names: the sources (``output:<name>``, ``input:<name>``, ``process:<state>``);
    velocity: each one's share of the predicted velocity error variance (sums to 1);
    residual: each one's share of each output's predicted residual variance (m rows, each
    summing to 1).
    """

    names: Tuple[str, ...]
    velocity: Tuple[float, ...]
    residual: Tuple[Tuple[float, ...], ...]

    def factor(self, ratios, tolerance: float = 0.1) -> float:
        """Return how much larger the velocity error likely is, given measured residual ratios.

        ratios: each output's residual RMS over its predicted std. Each noise source s may
        be larger than the model says, by lambda_s >= 0 (its variance times 1 + lambda_s);
        the residuals' variances then grow by A lambda (A: the residual shares) and the
        velocity error's by b . lambda (b: the velocity shares). Of every lambda that
        explains the measured residuals' excess e = max(ratio^2 - 1, 0) to within
        ``tolerance``, e (1 - tol) <= A lambda <= e (1 + tol) + tol max(e) per output (an
        output within its prediction still allows a little, in proportion to the finding),
        the largest velocity error is taken: the worst the residuals allow (a linear
        program; a source that no residual sees is left as it is). Continuous in the
        ratios; 1 when no residual exceeds its prediction. Measured on the servo with 3 to
        6 x the unmodelled torque its file declares: 1.06 to 1.10 x the velocity error's
        actual growth.
        """
        A = np.asarray(self.residual, dtype=float)
        b = np.asarray(self.velocity, dtype=float)
        rho2 = np.asarray(ratios, dtype=float) ** 2
        if A.size == 0 or not np.all(np.isfinite(rho2)):
            return math.nan
        seen = np.flatnonzero(np.any(A > 0, axis=0))
        if not len(seen):
            return 1.0
        excess = np.maximum(rho2 - 1.0, 0.0)
        lo = excess * (1.0 - tolerance)
        hi = excess * (1.0 + tolerance) + tolerance * float(np.max(excess))
        best = _lp_max(b[seen], A[:, seen], lo, hi)
        return float(math.sqrt(1.0 + best)) if math.isfinite(best) else math.nan


def _lp_max(b: np.ndarray, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """Return max b.x over x >= 0, lo <= A x <= hi (A >= 0, no zero column), or nan.

    The polytope is bounded (every x_k is held by a row of A), so the maximum is at a
    vertex: n of the 2m + n constraints tight. Every choice is solved at once (a few
    hundred n x n systems for the m <= 3 outputs and n <= 8 sources here).
    """
    import itertools
    m, n = A.shape
    rows = np.vstack([A, -A, -np.eye(n)])  # rows x <= rhs
    rhs = np.concatenate([hi, -lo, np.zeros(n)])
    combos = np.array(list(itertools.combinations(range(len(rows)), n)))
    M = rows[combos]
    ok = np.abs(np.linalg.det(M)) > 1e-12
    if not ok.any():
        return math.nan
    x = np.linalg.solve(M[ok], rhs[combos[ok]][..., None])[..., 0]
    feasible = np.all(x @ rows.T <= rhs + 1e-9 * (1.0 + np.abs(rhs)), axis=1)
    return float(np.max(x[feasible] @ b)) if feasible.any() else math.nan


def shares(system, G: np.ndarray, dt: float, noise: NoiseInputs,
           velocity_index: int) -> Optional[Shares]:
    """Return the :class:`Shares` of the prediction (None when it is not finite)."""
    n, m = system.n, system.m
    r = noise.input_effect.shape[1]
    sources = []
    for j in range(m):
        std = np.zeros(m)
        std[j] = np.asarray(noise.output_std, dtype=float)[j]
        sources.append((f'output:{system.output_names[j]}', std, np.zeros((n, r)),
                        np.zeros((n, n))))
    for j in range(r):
        E = np.zeros((n, r))
        E[:, j] = noise.input_effect[:, j]
        sources.append((f'input:{system.input_names[j]}', np.zeros(m), E, np.zeros((n, n))))
    Q = np.asarray(noise.process, dtype=float)
    diagonal = not np.any(Q - np.diag(np.diag(Q)))
    for i in range(n) if diagonal else []:
        Qi = np.zeros((n, n))
        Qi[i, i] = Q[i, i]
        sources.append((f'process:{system.state_names[i]}', np.zeros(m), np.zeros((n, r)), Qi))
    if not diagonal:
        sources.append(('process', np.zeros(m), np.zeros((n, r)), Q))
    names, vel, res = [], [], []
    for name, std, E, Qs in sources:
        if not (np.any(std) or np.any(E) or np.any(Qs)):
            continue
        part = NoiseInputs(std, noise.output_jacobian, E, Qs)
        try:
            with np.errstate(all='ignore'):
                f = _forward(system, np.asarray(G, dtype=float), dt, part)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if f is None:
            return None
        names.append(name)
        vel.append(f.Pe[velocity_index, velocity_index])
        res.append(np.diag(f.Rr))
    if not names:
        return None
    vel, res = np.asarray(vel), np.asarray(res).T  # res: m x sources
    if not (np.all(np.isfinite(vel)) and np.all(np.isfinite(res))):
        return None
    vtot, rtot = max(float(vel.sum()), 1e-300), np.maximum(res.sum(axis=1), 1e-300)
    return Shares(tuple(names), tuple((vel / vtot).tolist()),
                  tuple(tuple(row) for row in (res / rtot[:, None]).tolist()))


def inputs_for(design, sensors, model_noise, estimate_load: Optional[bool] = None) -> NoiseInputs:
    """Return the :class:`NoiseInputs` of a design from the declared sensor and model noise.

    Output noise: encoder quantisation q / sqrt(12) with sensors.position_noise_std, and
    current noise, mapped into the model's coordinates
    (:class:`~dcmotor_observer.model.motors.NoiseMaps`). Process noise: the model's own random
    walks; with a load state, the unmodelled torque as a random walk of intensity
    model_noise.torque_rate [N*m/sqrt(s)] (divided by J: the load state is an
    acceleration); a broadband unmodelled torque as white noise of intensity
    model_noise.torque_noise [N*m*sqrt(s)] on the acceleration.
    """
    model = design.model
    system = design.system
    n0 = model.system.n
    n = system.n
    out = np.asarray(model.noise.output_std(sensors), dtype=float)
    jac = np.zeros((n, system.m))
    if model.noise.output_jacobian is not None:
        jac[:n0] = model.noise.output_jacobian(sensors)
    eff = np.zeros((n, model.system.B.shape[1]))
    eff[:n0] = model.noise.input_effect(sensors)
    Q = np.zeros((n, n))
    Q[:n0, :n0] = model.noise.process(sensors, model_noise)
    load = design.estimate_load if estimate_load is None else estimate_load
    if load:
        Q[n - 1, n - 1] = (model_noise.torque_rate / model.params.J) ** 2
    v = model.velocity_index  # a broadband torque: white noise on the acceleration
    Q[v, v] += (model_noise.torque_noise / model.params.J) ** 2
    return NoiseInputs(out, jac, eff, Q)
