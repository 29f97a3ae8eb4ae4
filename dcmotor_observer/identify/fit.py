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

"""Identification: the motor's data and the observer's noise model from measured samples.

Input: sample arrays (``t`` [s], ``position`` [rad], ``armature_current`` [A], and, if the
drive reports it, ``armature_voltage`` [V]; ``field_current`` for a field motor), as a
bag gives them. Nothing here needs the truth. The steps (docs/identification.md):

1. **Sensors.** The encoder quantum is the spacing of the recorded positions; the
   current noise is estimated from its second differences (robustly: the median
   absolute deviation), and outliers are those far from a running median.
2. **Mechanics, by the prediction-error method.** The model theta'' = c u(i) -
   b theta' - f+ s+(omega) + f- s-(omega) - d0 + w, with u(i) = i (armature), i^2
   (series) or iw it (field), s+/s- the forward/backward parts of a smooth sign of the
   (smoothed) velocity, a constant offset d0 and white acceleration noise w (a load that
   changes during the recording is not in this model: it biases c). For
   given (b, noise intensities) the steady-state Kalman predictor of the position is a
   linear filter, so the innovations are linear in (c, f+, f-, d0): they are solved by
   least squares inside a Nelder-Mead search over the rest, which maximises the Gaussian
   likelihood of the innovations. Unlike least squares on the noisy current and a
   differentiated position, this is not biased by the current noise (the predictor
   filters it) and needs no second derivative of a quantised position.
3. **Electrics, by output error** (only with a voltage): the current equation
   L i' = u - R i - K omega (armature; series: - K i omega) simulated from the measured
   voltage and the smoothed velocity, fitted to the measured current. It gives R, L and
   the back-EMF constant, hence J = K / c. Without a voltage R and L cannot be
   identified, and J only from a torque constant given in the seed file.
4. **The observer's noise model**, by the same likelihood on the structure it will run
   (current_filtered with a load state, or full with a load state): the random-walk
   intensities of the motor torque and the unmodelled torque, and the current noise.

Fit quality is reported on a held-out last part of the data (the innovations there,
against their predicted size), and the standard deviation of every parameter (from the
least-squares covariance and the likelihood's curvature) says which are poorly excited.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, List, Optional, Tuple
import warnings

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.optimize import minimize, minimize_scalar
from scipy.signal import butter, filtfilt, lfilter

from ..estimation.estimator import Clock, Limits, wraps
from ..model.linalg import expm
from ..model.motors import MotorParameters
from ..model.noise import process_discretised

MIN_SECONDS = 2.0
MIN_SAMPLES = 1000
SIGN_WIDTH = 0.5  # [rad/s]: the smooth sign tanh(omega / width) of the friction regressors
LOAD_SEGMENT = 2.0  # [s]: the mechanics fit lets the load step every this long
B_FLOOR = 1e-3  # [1/s]: Bv/J is searched as log10(Bv/J + B_FLOOR), so 0 is reachable


class IdentificationError(ValueError):
    """The data cannot identify the motor; the message says why and what to record."""


@dataclass
class Estimate:
    """One identified quantity: value, standard deviation (nan: unknown), unit, note."""

    value: float
    std: float = math.nan
    unit: str = ''
    note: str = ''

    @property
    def poorly_excited(self) -> bool:
        """Return whether the value is not well determined (std above 20 % of it)."""
        return math.isfinite(self.std) and abs(self.std) > 0.2 * abs(self.value)


@dataclass
class Identification:
    """What identify found: estimates by name, the fit quality, warnings, the not-identified.

    ``parameters`` maps a parameter name of the schema (``motor.inertia``, ...) to its
    value, ready for a parameter file; ``estimates`` holds the identified quantities with
    their uncertainty; ``quality`` the held-out fit.
    """

    parameters: Dict[str, object] = field(default_factory=dict)
    estimates: Dict[str, Estimate] = field(default_factory=dict)
    quality: Dict[str, float] = field(default_factory=dict)
    warnings: List[str] = field(default_factory=list)
    not_identified: List[str] = field(default_factory=list)


# --------------------------------------------------------------------------- helpers


def _robust_std(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return math.nan
    return float(1.4826 * np.median(np.abs(x - np.median(x))))


def encoder_quantum(position: np.ndarray, max_divisor: int = 256) -> Tuple[float, bool]:
    """Return (quantum [rad], quantised?) of recorded positions.

    The quantum is the largest q that divides every spacing of the distinct recorded
    values (to 1e-3 of q): a fast motor may skip counts between samples, so the smallest
    spacing is a multiple of the count; q is searched as that spacing over 1, 2, ... .
    """
    u = np.unique(position)
    if len(u) < 3:
        return math.nan, False
    d = np.diff(u)
    d = d[d > 1e-12 * max(1.0, float(np.max(np.abs(u))))]
    if len(d) == 0:
        return math.nan, False
    d0 = float(np.min(d))
    span = (u - u[0])
    for k in range(1, max_divisor + 1):
        q = d0 / k
        steps = span / q
        if np.max(np.abs(steps - np.round(steps))) < 1e-3:
            # refine q on the whole span (averages the float rounding of the positions)
            n = np.round(steps)
            q = float(np.dot(n, span) / max(np.dot(n, n), 1e-300))
            return q, True
    return d0, False


def smoothed_velocity(t: np.ndarray, position: np.ndarray, cutoff: float = 20.0) -> np.ndarray:
    """Return a zero-phase low-passed finite difference of the position [rad/s]."""
    dt = float(np.median(np.diff(t)))
    w = np.gradient(position, t)
    fc = min(cutoff, 0.4 / dt)
    b, a = butter(2, fc * 2 * dt)
    return filtfilt(b, a, w)


def median_gate(x: np.ndarray, sigma: float, threshold: float = 5.0,
                window: int = 7) -> Tuple[np.ndarray, int]:
    """Replace outliers by the median of their neighbours (a Hampel filter).

    A value is an outlier when it is further from the median of its window than
    threshold x max(sigma, 1.4826 MAD of the window): the window's own spread keeps a
    ramp or a step of the signal from being taken for outliers. Offline, so the window is
    centred (the live gate, estimator.OutlierGate, looks back only).
    """
    if not sigma > 0 or len(x) <= window:
        return x.copy(), 0
    h = window // 2
    pad = np.concatenate([np.full(h, np.nan), x, np.full(h, np.nan)])
    w = np.lib.stride_tricks.sliding_window_view(pad, window)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        med = np.nanmedian(w, axis=1)
        mad = 1.4826 * np.nanmedian(np.abs(w - med[:, None]), axis=1)
    out = np.isfinite(med) & (np.abs(x - med) > threshold * np.maximum(sigma, mad))
    y = x.copy()
    y[out] = med[out]
    return y, int(out.sum())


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


class _Predictor:
    """The steady-state Kalman predictor of a linear model, run as linear filters.

    x' = A x + B u + w (w: intensity Qc), y_k = C x_k + v_k (covariance R), inputs held
    as the mean of the two ends of each sample period. ``filters(y, U)`` returns the
    filtered outputs (I - H_y) y and the filtered inputs H_u u, so that the innovations
    are ``y_f - sum_j p_j U_f[j]`` for input weights p.
    """

    def __init__(self, A, B, C, Qc, R, dt):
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


def _segment_responses(pr: '_Predictor', N: int, starts: List[int]) -> np.ndarray:
    """Return the filtered inputs (N x m x S) of unit steps of an input at ``starts``.

    What :meth:`_Predictor.filters` gives for u_k = 1 from sample k0 on, from one step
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


def _nll(r: np.ndarray, S: np.ndarray) -> float:
    """Return the Gaussian negative log-likelihood of innovations r (N x m), covariance S."""
    N = len(r)
    sign, logdet = np.linalg.slogdet(S)
    if sign <= 0:
        return math.inf
    Si = np.linalg.inv(S)
    return 0.5 * (N * logdet + float(np.einsum('ki,ij,kj->', r, Si, r)))


def _hessian_std(f, x: np.ndarray, h: float = 1e-3) -> np.ndarray:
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


# --------------------------------------------------------------------------- the fit


@dataclass
class _Data:
    t: np.ndarray
    y: np.ndarray  # position relative to the first sample [rad]
    current: np.ndarray  # outlier-gated armature current [A]
    torque_input: np.ndarray  # u(i): i, i^2 or iw it
    field: Optional[np.ndarray]
    voltage: Optional[np.ndarray]
    w_smooth: np.ndarray
    dt: float
    q: float
    R_theta: float
    sigma_i: float
    burn: int
    train: slice
    test: slice


MAX_FILL = 20  # [samples]: a gap of at most this many is filled; longer ones split the run


def _regular(s: Dict[str, np.ndarray], result: Identification) -> Dict[str, np.ndarray]:
    """Return the samples on the drive's regular grid, and 'dt' [s], the drive's period.

    The fits step the model once per sample period, so a sample that is missing (lost,
    or dropped here for a non-finite value) must not shorten the time between its
    neighbours: its place on the grid is kept and the values there are interpolated
    linearly (a warning counts them). A gap of more than
    MAX_FILL periods splits the run; the longest part is fitted. Positions that wrap at
    +-pi (an angle reported modulo a turn) are unwrapped.
    """
    t = np.asarray(s['t'], dtype=float)
    ok = np.isfinite(t)
    back = float(np.mean(np.diff(t[ok]) < 0)) if ok.sum() > 1 else 0.0
    if back > 0.01:  # in arrival order
        raise IdentificationError(
            f'identify: {100 * back:.1f} % of the stamps step back from the one before: they '
            'jitter by more than the sample period, so when each sample was taken is not '
            'known; stamp the samples when the driver reads them, or record a steadier clock')
    sel = {k: np.asarray(v, dtype=float) for k, v in s.items() if np.ndim(v)}
    if not (ok.all() and np.all(np.diff(t) > 0)):  # (a long recording in order: no copy)
        order = np.argsort(t[ok], kind='stable')
        sel = {k: v[ok][order] for k, v in sel.items()}
        t = sel['t']
        keep = np.concatenate([[True], np.diff(t) > 0]) if len(t) else np.zeros(0, bool)
        sel = {k: v[keep] for k, v in sel.items()}
    sel = _representative(sel, result)
    t = sel['t']
    if len(t) < 2:
        return dict(sel, dt=math.nan)
    dts = np.diff(t)
    dt = float(np.median(dts))
    # the drive's period: the slope of the stamps over their sample counts (the median of
    # jittering steps is off by many times the slope's error)
    k = np.concatenate([[0.0], np.cumsum(np.maximum(np.round(dts / dt), 1.0))])
    kc = k - k.mean()
    slope = float(np.dot(kc, t - t.mean()) / np.dot(kc, kc))
    if abs(slope / dt - 1.0) < 0.01:
        dt = slope
    dt = round(dt, 9)  # stamps are whole nanoseconds
    steps = np.diff(k).astype(np.int64)
    breaks = np.flatnonzero(steps > MAX_FILL)
    if len(breaks):  # the longest stretch without a long gap
        edges = np.concatenate([[0], breaks + 1, [len(t)]])
        j = int(np.argmax(np.diff(edges)))
        a, b = int(edges[j]), int(edges[j + 1])
        result.warnings.append(
            f'the recording has {len(breaks)} gap(s) longer than {MAX_FILL} sample periods; '
            f'the fit uses its longest stretch without one, {t[b - 1] - t[a]:.3g} s of '
            f'{t[-1] - t[0]:.3g} s')
        sel = {name: v[a:b] for name, v in sel.items()}
        k = k[a:b] - k[a]
    grid = np.arange(int(k[-1]) + 1, dtype=float)
    whole = len(grid) == len(k)  # no sample missing: the grid is the samples
    out = {'t': sel['t'] if whole else np.interp(grid, k, sel['t'])}
    filled = len(grid) - len(k)
    for name, v in sel.items():
        if name == 't':
            continue
        good = np.isfinite(v)
        if whole and good.all() and not (name == 'position' and wraps(v)):
            out[name] = v
            continue
        if not good.any():
            raise IdentificationError(f'identify: every {name} sample is non-finite (NaN or '
                                      'inf): nothing to identify from')
        filled = max(filled, len(grid) - int(good.sum()))
        if name == 'position':
            if wraps(v):
                v = v.copy()
                v[good] = np.unwrap(v[good])
                result.warnings.append('the positions wrap at +-pi (an angle modulo one turn): '
                                       'unwrapped for the fit; the observer needs the '
                                       'continuous angle (unwrap it in the driver)')
        out[name] = np.interp(grid, k[good], v[good])
    if filled:
        result.warnings.append(f'{filled} of {len(grid)} samples were missing or non-finite: '
                               'filled by interpolation so that every step is one period')
    out['dt'] = dt
    return out


MAX_FIT_SECONDS = 60.0  # [s]: a longer recording is fitted on its most excited stretch


def _representative(s: Dict[str, np.ndarray],
                    result: Identification) -> Dict[str, np.ndarray]:
    """Return the samples to fit: all of them, or MAX_FIT_SECONDS of a longer recording.

    The fits cost time and memory in proportion to the samples, and a minute of a drive's
    motion holds what they need: of a longer recording (samples in stamp order), the
    stretch (tried every quarter of its length) over which the current varies most is
    fitted, and a warning says which. Views, not copies.
    """
    t = s['t']
    if not len(t) or t[-1] - t[0] <= MAX_FIT_SECONDS:
        return s
    i = np.nan_to_num(s['armature_current'])
    c1, c2 = np.concatenate([[0.0], np.cumsum(i)]), np.concatenate([[0.0], np.cumsum(i * i)])
    step = MAX_FIT_SECONDS / 4
    starts = np.searchsorted(t, np.append(np.arange(t[0], t[-1] - MAX_FIT_SECONDS, step),
                                          t[-1] - MAX_FIT_SECONDS))
    ends = np.searchsorted(t, t[starts] + MAX_FIT_SECONDS)
    n = np.maximum(ends - starts, 1)
    mean = (c1[ends] - c1[starts]) / n
    j = int(np.argmax((c2[ends] - c2[starts]) / n - mean * mean))
    a, b = int(starts[j]), int(ends[j])
    result.warnings.append(
        f'the recording is {t[-1] - t[0]:.4g} s long: the fit uses the {MAX_FIT_SECONDS:g} s '
        f'from t = {t[a] - t[0]:.4g} s on (the stretch where the current varies most; the '
        'fits take time in proportion to the samples)')
    return {k: v[a:b] for k, v in s.items()}


def _check_sign(u: np.ndarray, w: np.ndarray, dt: float) -> None:
    """Refuse a current whose sign convention is the reverse of the position's.

    The torque gain is fitted as a positive number, so a reversed current would give an
    absurd motor instead of an error: the acceleration regressed on the torque input,
    the velocity and its sign must rise with the input.
    """
    acc = np.gradient(w, dt)
    X = np.column_stack([u, w, np.sign(w), np.ones_like(u)])
    coef, *_ = np.linalg.lstsq(X, acc, rcond=None)
    r = acc - X @ coef
    cov = np.linalg.pinv(X.T @ X) * float(np.mean(r * r))
    z = coef[0] / math.sqrt(max(cov[0, 0], 1e-300))
    if z < -3:
        raise IdentificationError(
            f'identify: the motor accelerates against its current (the acceleration follows '
            f'{coef[0]:.3g} x the torque input, {abs(z):.0f} stds below 0): the current is '
            'measured with the opposite sign to the position; flip one (io.effort_scale: -1 '
            'with the current in effort) and identify again')


def _prepare(s: Dict[str, np.ndarray], kind: str, hold_out: float,
             result: Identification) -> _Data:
    for name in ('t', 'position', 'armature_current'):
        if name not in s or len(s[name]) == 0:
            raise IdentificationError(
                f'identify: the data has no {name}; identify needs the position and the '
                'armature current (io.current_source: topic or effort)')
    if kind == 'field' and 'field_current' not in s:
        raise IdentificationError('identify: a field motor needs field_current too')
    sel = _regular(s, result)
    t = sel['t']
    N = len(t)
    duration = float(t[-1] - t[0]) if N else 0.0
    if N < MIN_SAMPLES or duration < MIN_SECONDS:
        raise IdentificationError(
            f'identify: {N} samples over {duration:.3g} s is too short; record at least '
            f'{MIN_SECONDS:g} s and {MIN_SAMPLES} samples of motion (back and forth, with '
            'changing current)')
    dts = np.diff(t)
    dt = sel['dt']
    irregular = float(np.mean(np.abs(dts - dt) > 0.25 * dt))
    if irregular > 0.05:
        result.warnings.append(f'{100 * irregular:.1f} % of the sample periods differ from the '
                               f'median {dt:.6g} s by more than 25 %: the fit assumes a steady '
                               'rate')
    pos = sel['position']
    q, quantised = encoder_quantum(pos)
    span = float(np.max(pos) - np.min(pos))
    if not span > 0 or (math.isfinite(q) and span < 20 * q):
        raise IdentificationError(
            f'identify: the position hardly changes (range {span:.3g} rad); the motor must '
            'move for its mechanics to be identified: record a run with motion')
    if quantised:
        R_theta = q * q / 12.0
    else:
        # no grid: the position noise from its high-frequency content
        sig = _robust_std(np.diff(pos, 2)) / math.sqrt(6.0)
        R_theta = max(sig * sig, 1e-24)
        result.warnings.append('the positions are not on a grid (no quantised encoder); '
                               f'their noise, {math.sqrt(R_theta):.3g} rad, is used instead')
    i_raw = sel['armature_current']
    if not np.ptp(i_raw) > 0:
        raise IdentificationError(
            f'identify: armature_current reads {i_raw[0]:g} A throughout while the motor '
            'moves: a dead or disconnected current sensor (or the wrong topic) cannot '
            'identify a motor')
    sigma_i = _robust_std(np.diff(i_raw, 2)) / math.sqrt(6.0)
    i_gated, n_out = median_gate(i_raw, sigma_i)
    if n_out:
        result.warnings.append(f'{n_out} current outliers (beyond 5 noise stds from the '
                               'median of 7) were replaced by the median')
    result.quality['current_outliers'] = n_out
    field = sel.get('field_current')
    if kind == 'armature':
        u = i_gated
    elif kind == 'series':
        u = i_gated * i_gated
    else:
        field, _ = median_gate(field, _robust_std(np.diff(field, 2)) / math.sqrt(6.0))
        u = i_gated * field
    # excitation: the current's slow part (what moves the rotor) against its noise there
    b_lp, a_lp = butter(2, min(20.0, 0.4 / dt) * 2 * dt)
    slow = filtfilt(b_lp, a_lp, u)
    passed = max(sigma_i, 1e-12) * math.sqrt(2 * 20.0 * dt) * (
        1 if kind == 'armature' else 2 * float(np.sqrt(np.mean(i_gated ** 2))))
    if np.std(slow) < 3 * passed:
        result.warnings.append('the current hardly changes: the torque gain c = K/J is poorly '
                               'excited (drive the motor back and forth)')
    # the fits take the samples as regular (period dt): so does the smoothed velocity (the
    # stamps of a driver that stamps when it reads jitter; differencing them would not)
    w = smoothed_velocity(Clock(Limits(sample_period=dt, clock='regular')).times(t), pos)
    if kind != 'series':
        _check_sign(u, w, dt)
    cut = int(round((1.0 - hold_out) * N))
    burn = min(int(round(0.5 / dt)), cut // 4)
    return _Data(t=t, y=pos - pos[0], current=i_gated, torque_input=u, field=field,
                 voltage=sel.get('armature_voltage'), w_smooth=w, dt=dt,
                 q=q if quantised else math.sqrt(12 * R_theta), R_theta=R_theta,
                 sigma_i=sigma_i, burn=burn, train=slice(0, cut), test=slice(cut, N))


def _moving(d: _Data, speed: float = 3.0, margin: float = 0.03) -> np.ndarray:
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


def _mechanics(d: _Data, result: Identification) -> Dict[str, float]:
    """Fit (c, b, f+, f-, d0) and the noise of the mechanics by the prediction error.

    The torque input v = u(i) is a state that the current measures with noise (v_m =
    u(i_measured)), not an exact input: least squares on a noisy regressor is biased
    towards zero (errors in variables), a predictor that filters the measured v is not.
    States (theta, omega, v): theta' = omega, omega' = c v - b omega - f+ s+ + f- s- - d0
    + w, v' a random walk; outputs theta (quantisation noise) and v_m (noise R_v). The
    friction and offset regressors are known inputs whose weights (f+, f-, d0) are solved
    by least squares for each (c, b, noise intensities) that Nelder-Mead tries.
    """
    sp, sn = _friction_regressors(d.w_smooth)
    moves = {'forward': float(np.mean(sp > 0.5)), 'backward': float(np.mean(sn > 0.5))}
    # a constant load and asymmetric Coulomb friction act alike on a turning motor (s+ +
    # s- = 1 away from rest): the load is folded into f+ and f- rather than fitted apart
    use = [moves['forward'] > 0.02, moves['backward'] > 0.02]
    names = ['f+', 'f-']
    regress = np.column_stack([-sp, sn])[:, use]
    if not any(use):
        regress = np.zeros((len(sp), 0))
    for direction, frac in moves.items():
        if frac <= 0.02:
            result.warnings.append(f'the motor hardly turned {direction} ({100 * frac:.1f} % '
                                   f'of the time): its Coulomb friction in that direction is '
                                   "not identified and is set equal to the other direction's")
    C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    v_m = d.torque_input
    Y = np.column_stack([d.y, v_m])
    B = np.array([[0.0], [1.0], [0.0]])
    v_scale = max(float(np.std(v_m)), 1e-12)
    tr = d.train

    # searched in decades: x = log10 of (c, b + B_FLOOR, q_w, q_v, r_v)
    def model(x):
        c, b = 10.0 ** x[0], max(10.0 ** x[1] - B_FLOOR, 0.0)
        qw, qv, rv = 10.0 ** x[2], 10.0 ** x[3], 10.0 ** x[4]
        A = np.array([[0.0, 1.0, 0.0], [0.0, -b, c], [0.0, 0.0, 0.0]])
        return _Predictor(A, B, C, np.diag([0.0, qw, qv]), np.diag([d.R_theta, rv]), d.dt)

    moving = _moving(d)
    seg = int(round(LOAD_SEGMENT / d.dt))

    def load_steps(part: slice) -> List[int]:
        """Return where the load may step in a part of the data (its own sample counts)."""
        return list(range(seg, len(range(*part.indices(len(d.t)))) - seg // 2, seg))
    train_steps = load_steps(d.train)

    def design(pr, part, steps=None):
        """Return the filtered outputs and, per output, the filtered regressors (N x p)."""
        steps = train_steps if steps is None else steps
        Yf, Uf = pr.filters(Y[part], regress[part])
        X = [Uf[:, i, :] for i in range(Yf.shape[1])]
        if steps:  # the load's steps (a load that changes): offsets from these samples on
            S = _segment_responses(pr, len(Yf), steps)
            X = [np.hstack([Xi, S[:, i, :]]) for i, Xi in enumerate(X)]
        return Yf, X

    def solve(x, part, steps=None):
        try:
            pr = model(x)
        except (np.linalg.LinAlgError, ValueError):
            return None
        if not pr.rho < 1.0:
            return None
        Yf, X = design(pr, part, steps)
        k0 = d.burn if part.start == 0 else min(d.burn, len(Yf) // 4)
        keep = np.flatnonzero(moving[part][k0:]) + k0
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

    def objective(x):
        return _solved_nll(solve(x, tr)) if np.all(np.abs(x) < 18) else 1e300

    # starts: c from the ratio of acceleration to torque input (rough), b, noise decades
    a_s = np.gradient(d.w_smooth, d.t)
    b_lp, a_lp = butter(2, min(5.0, 0.4 / d.dt) * 2 * d.dt)
    vs = filtfilt(b_lp, a_lp, v_m)
    c0 = abs(float(np.dot(filtfilt(b_lp, a_lp, a_s), vs - vs.mean()) /
                   max(np.dot(vs - vs.mean(), vs - vs.mean()), 1e-300))) or 1.0
    rv0 = math.log10(max(_robust_std(np.diff(v_m, 2)) ** 2 / 6.0, 1e-18))
    qv0 = math.log10(max(v_scale ** 2, 1e-18))
    qw0 = math.log10(max((c0 * v_scale) ** 2 * d.dt, 1e-12))
    # c0 is only a rough guess (least squares on noisy data is biased): first a grid over
    # (c, b) with the noise at its rough level, then a quasi-Newton search of everything
    # from the best grid point
    grid = [np.array([math.log10(c0) + k * math.log10(2.0), math.log10(b0 + B_FLOOR),
                      qw0, qv0, rv0])
            for k in range(-3, 9) for b0 in (0.0, 0.3, 3.0, 30.0)]
    ranked = sorted(grid, key=objective)[:1]
    runs = [minimize(objective, x0, method='L-BFGS-B',
                     options={'maxiter': 60, 'eps': 1e-5}) for x0 in ranked]
    best = min(runs, key=lambda r: r.fun)
    if not best.fun < 1e299:
        raise IdentificationError('identify: no stable predictor fits the data (is the '
                                  "position really the motor's angle, in rad?)")
    x = best.x
    pr, p, r, normal = solve(x, tr)
    try:
        p_std = np.sqrt(np.maximum(np.diag(np.linalg.inv(normal)), 0.0))
    except np.linalg.LinAlgError:
        p_std = np.full(len(p), math.nan)
    x_std = _hessian_std(objective, x, h=1e-3)
    c, b = 10.0 ** x[0], max(10.0 ** x[1] - B_FLOOR, 0.0)
    ln10 = math.log(10.0)
    full = dict.fromkeys(names, math.nan)
    full_std = dict.fromkeys(names, math.nan)
    for name, v, sd in zip([n for n, u_ in zip(names, use) if u_], p, p_std):
        full[name], full_std[name] = float(v), float(sd)
    if not use[0]:
        full['f+'], full_std['f+'] = full['f-'], full_std['f-']
    if not use[1]:
        full['f-'], full_std['f-'] = full['f+'], full_std['f+']
    out = {'c': c, 'b': b, 'f+': full['f+'], 'f-': full['f-'],
           'qw': 10.0 ** x[2], 'qv': 10.0 ** x[3], 'rv': 10.0 ** x[4]}
    stds = {'c': c * ln10 * float(x_std[0]), 'b': (b + B_FLOOR) * ln10 * float(x_std[1]),
            'f+': full_std['f+'], 'f-': full_std['f-']}
    # honest uncertainty: (c, b) and the friction fitted again on the held-out part alone
    # (the noise kept); beyond what the curvature says, their difference is what the model
    # leaves out (a load that changes inside a segment, the feedback of a velocity loop)
    test_steps = load_steps(d.test)
    again = _refit_held_out(lambda z: solve(np.concatenate([z, x[2:]]), d.test, test_steps),
                            x[:2])
    if again is not None:
        z, p_t = again
        values_t = {'c': 10.0 ** z[0], 'b': max(10.0 ** z[1] - B_FLOOR, 0.0)}
        for name, v_t in zip([n for n, u_ in zip(names, use) if u_], p_t):
            values_t[name] = float(v_t)
        for name, v_t in values_t.items():  # a curvature that says nothing counts as 0
            if name in stds and math.isfinite(out[name]) and math.isfinite(v_t):
                known = stds[name] if math.isfinite(stds[name]) else 0.0
                stds[name] = math.hypot(known, (v_t - out[name]) / math.sqrt(2.0))
        result.quality['held_out_K/J_change [%]'] = 100.0 * (values_t['c'] / c - 1.0)
        for seen, other, name in ((use[0], 'f-', 'f+'), (use[1], 'f+', 'f-')):
            if not seen:  # a direction not seen is the other's value: its uncertainty too
                stds[name] = stds[other]
    # held out: the predictor runs through the fit part into the held-out part, whose
    # innovations (moving samples) are judged against their predicted size
    Yf, X = design(pr, slice(0, d.test.stop))
    r_t = (Yf[:, 0] - X[0] @ p)[d.test][moving[d.test]]
    if len(r_t):
        result.quality['mechanics_position_innovation_ratio_held_out'] = float(
            np.sqrt(np.mean(r_t ** 2) / pr.S[0, 0]))
    return {'values': out, 'std': stds}


def _solved_nll(out) -> float:
    """Return the innovations' negative log-likelihood of a mechanics solve (1e300: none)."""
    if out is None:
        return 1e300
    pr, _, r, _ = out
    v = _nll(r, pr.S)
    return v if math.isfinite(v) else 1e300


def _refit_held_out(solve_part, z0: np.ndarray):
    """Return (z, linear weights) of the mechanics fitted again on another part, or None."""
    res = minimize(lambda z: _solved_nll(solve_part(z)), z0, method='L-BFGS-B',
                   options={'maxiter': 30, 'eps': 1e-5})
    if not res.fun < 1e299:
        return None
    out = solve_part(res.x)
    return (res.x, out[1]) if out is not None else None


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


def _electrics(d: _Data, kind: str, result: Identification) -> Optional[Dict[str, float]]:
    """Fit R/L, K/L, 1/L of the current equation by output error (needs the voltage).

    The current is simulated from the measured voltage (held over each sample period, as
    a drive holds its command) and the smoothed velocity, never from the measured
    current itself. The simulated current is linear in (K/L, 1/L) and in its initial
    value, so for every R/L (and, for a series motor, K/L) they are solved by least
    squares (variable projection) and only R/L (and K/L) are searched.
    """
    if d.voltage is None:
        return None
    if kind == 'field':
        result.not_identified.append("the field motor's electrical data: identify fits only "
                                     "armature and series motors' electrics")
        return None
    i_m, u, w = d.current, d.voltage, d.w_smooth
    wbar = np.concatenate([0.5 * (w[:-1] + w[1:]), w[-1:]])

    def basis(theta, part):
        """Return the simulated-current columns [-omega part, u part, initial part]."""
        alpha = 10.0 ** theta[0]
        uu, ww = u[part], wbar[part]
        if kind == 'armature':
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

    def fit(theta, part):
        X = basis(theta, part)
        coef, *_ = np.linalg.lstsq(X, i_m[part], rcond=None)
        e = i_m[part] - X @ coef
        return coef, float(np.mean(e * e))

    def cost(theta):
        if not np.all(np.abs(theta) < 8):
            return 1e300
        return fit(theta, d.train)[1]

    if kind == 'armature':  # one nonlinear parameter: a bracketed scalar search
        grid = np.linspace(-2.0, 6.0, 33)
        k = int(np.argmin([cost(np.array([g])) for g in grid]))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        r = minimize_scalar(lambda z: cost(np.array([z])), bounds=(lo, hi), method='bounded',
                            options={'xatol': 1e-10})
        theta = np.array([r.x])
    else:
        starts = [np.array([math.log10(a0), math.log10(b0)]) for a0 in (3.0, 300.0)
                  for b0 in (0.01, 1.0)]
        best = min((minimize(cost, x0, method='Nelder-Mead',
                             options={'xatol': 1e-8, 'fatol': 0.0, 'maxiter': 600})
                    for x0 in starts), key=lambda r: r.fun)
        theta = best.x
    coef, resid = fit(theta, d.train)
    alpha = 10.0 ** theta[0]
    if kind == 'armature':
        beta, gamma = coef[0], coef[1]
    else:
        beta, gamma = 10.0 ** theta[1], coef[0]
    L = 1.0 / gamma if gamma > 0 else math.nan
    R_, K_e = alpha * L, beta * L
    # uncertainty: the curvature of the profiled likelihood in (log alpha [, log beta])
    # and the least-squares covariance of the linear part, both for the effective number
    # of independent residuals (output-error residuals are correlated: n (1 - rho)/(1 + rho)).
    # The linear part's least-squares covariance holds alpha fixed; R i and K omega are
    # nearly collinear when the current follows the speed (a viscous load), so the linear
    # part moves with alpha: its sensitivity d coef / d theta carries alpha's variance
    # into K and L (without it K's std came out a hundred times too small).
    X = basis(theta, d.train)
    e = i_m[d.train] - X @ coef
    rho = float(np.clip(np.dot(e[:-1], e[1:]) / max(np.dot(e, e), 1e-300), 0.0, 0.999))
    n = len(e) * (1 - rho) / (1 + rho)
    std_t = _hessian_std(lambda th: n * cost(th) / (2 * max(resid, 1e-300)), theta, h=1e-4)
    try:
        cov_c = resid * np.linalg.inv(X.T @ X) * len(e) / n
    except np.linalg.LinAlgError:
        cov_c = np.full((X.shape[1], X.shape[1]), math.nan)
    h = 1e-5
    D = np.column_stack([(fit(theta + h * ei, d.train)[0] - fit(theta - h * ei, d.train)[0]) /
                         (2 * h) for ei in np.eye(len(theta))])
    S_t = np.diag(std_t ** 2)
    k_t = len(theta)
    cov = np.block([[S_t, S_t @ D.T], [D @ S_t, cov_c + D @ S_t @ D.T]])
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

    X_t = basis(theta, d.test)
    coef_t, _ = np.linalg.lstsq(X_t[:, -1:], i_m[d.test] - X_t[:, :-1] @ coef[:-1],
                                rcond=None)[:2]
    test = i_m[d.test] - X_t[:, :-1] @ coef[:-1] - X_t[:, -1:] @ coef_t
    spread = max(float(np.linalg.norm(i_m[d.test] - i_m[d.test].mean())), 1e-300)
    result.quality['current_fit_held_out [%]'] = float(
        100.0 * (1.0 - np.linalg.norm(test) / spread))
    rel_std = {'R': rel(g_R), 'K': rel(g_K), 'L': rel(g_gamma)}
    return {'R': R_, 'L': L, 'K': K_e, 'rel_std': rel_std}


def _observer_noise(d: _Data, structure: str, c: float, b: float,
                    result: Identification) -> Dict[str, float]:
    """Fit the noise model of the observer structure by the innovations' likelihood.

    current_filtered: states (theta, omega, a_m, tau), outputs theta and z = c u(i). The
    fitted intensities are exactly the observer's noise model (:func:`dcmotor_observer.
    noise.inputs_for`): white torque noise on omega (model_noise.torque_noise), the random
    walks of a_m (model_noise.current_rate) and of the load tau (model_noise.torque_rate),
    the noise of z (sensors.current_noise_std) and of theta beyond its quantisation
    (sensors.position_noise_std). Otherwise (full, current_fed with a load state):
    states (theta, omega, tau), the measured torque c u(i) a known input, output theta;
    fitted: white acceleration noise, the random walk of tau and the position noise.
    Held out: each output's innovation RMS over its predicted std (about 1 when the model
    fits), in ``quality``.
    """
    floor = d.R_theta  # the quantisation: the position noise is never below it
    model = {}
    if structure == 'current_filtered':
        # the torque input u(i) measures a_m / c. c and b come from the mechanics (fitting
        # them again here, where the load state can take part of c u(i), halved K/J on a
        # servo in a velocity loop with a broadband torque: the velocity error stayed, the
        # motor data written would have been wrong)
        B = np.zeros((4, 0))
        Y = np.column_stack([d.y, d.torque_input])
        U = np.zeros((len(d.y), 0))
        u_var = max(d.sigma_i ** 2, 1e-18) if d.field is None else \
            max((d.sigma_i * float(np.mean(np.abs(d.field)))) ** 2, 1e-18)
        names = ('qw', 'qa', 'qt', 'ru', 'rp')
        model['A'] = np.array([[0, 1.0, 0, 0], [0, -b, 1.0, -1.0], [0, 0, 0, 0], [0, 0, 0, 0]])
        model['C'] = np.array([[1.0, 0, 0, 0], [0, 0, 1.0 / c, 0]])

        def parts(x):
            qw, qa, qt, ru, rp = 10.0 ** x
            return np.diag([0, qw, qa, qt]), np.diag([floor + rp, ru])
        x0 = np.array([math.log10(c * c * u_var * d.dt), math.log10(c * c * u_var * 10.0),
                       4.0, math.log10(u_var), math.log10(floor)])
        outputs = ('position', 'current')
    else:
        C = np.array([[1.0, 0, 0]])
        A = np.array([[0, 1.0, 0], [0, -b, -1.0], [0, 0, 0]])
        B = np.array([[0.0], [1.0], [0.0]])
        Y = d.y[:, None]
        U = (c * d.torque_input)[:, None]
        names = ('qw', 'qt', 'rp')
        model['A'], model['C'] = A, C

        def parts(x):
            qw, qt, rp = 10.0 ** x
            return np.diag([0, qw, qt]), np.array([[floor + rp]])
        x0 = np.array([math.log10(max((abs(c) * d.sigma_i) ** 2 * d.dt, 1e-12)), 4.0,
                       math.log10(floor)])
        outputs = ('position',)

    def innovations(x, part):
        Q, R = parts(x)
        pr = _Predictor(model['A'], B, model['C'], Q, R, d.dt)
        if not pr.rho < 1.0:
            return None, None
        Yf, Uf = pr.filters(Y[part], U[part])
        r = Yf - (Uf[:, :, 0] if U.shape[1] else 0.0)
        return pr, r

    def objective(x):
        if np.any(x < -30) or np.any(x > 18):
            return 1e300
        try:
            pr, r = innovations(x, d.train)
        except (np.linalg.LinAlgError, ValueError):
            return 1e300
        if pr is None:
            return 1e300
        v = _nll(r[d.burn:], pr.S)
        return v if math.isfinite(v) else 1e300

    best = minimize(objective, x0, method='L-BFGS-B', options={'maxiter': 80, 'eps': 1e-5})
    x = best.x
    if len(outputs) > 1:
        # the position's one-step prediction error decides how far the current is trusted
        fixed = len(x) - 1  # the position noise stays as the likelihood found it

        def position_error(xp, part):
            z = np.concatenate([xp, x[fixed:]])
            try:
                pr, r = innovations(z, part)
            except (np.linalg.LinAlgError, ValueError):
                return 1e300
            if pr is None:
                return 1e300
            e = r[d.burn:]
            ratio = float(np.mean(e[:, 1] ** 2)) / float(pr.S[1, 1])
            return math.log(float(np.mean(e[:, 0] ** 2))) + math.log(ratio) ** 2

        pem = minimize(lambda xp: position_error(xp, d.train), x[:fixed], method='Nelder-Mead',
                       options={'xatol': 1e-3, 'fatol': 1e-6, 'maxfev': 300})
        whole = slice(0, d.test.stop)

        def held(z):
            pr, r = innovations(z, whole)
            return float(np.mean(r[d.test][:, 0] ** 2)) if pr is not None else math.inf
        x_pem = np.concatenate([pem.x, x[fixed:]])
        hp, hm = held(x_pem), held(x)
        result.quality['position_error_ratio_pem_vs_ml_held_out'] = hp / hm
        if hp < hm:
            x = x_pem
    r = None
    try:  # the predictor runs through the fit part (its state at the start of the held-out
        # part is then what a running observer's is), judged on the held-out part only
        pr, r = innovations(x, slice(0, d.test.stop))
        if pr is not None:
            ratio = np.sqrt(np.mean(r[d.test] ** 2, axis=0) / np.diag(pr.S))
            for name, v in zip(outputs, ratio):
                result.quality[f'{name}_innovation_ratio_held_out'] = float(v)
    except (np.linalg.LinAlgError, ValueError):
        pass
    return {'x': dict(zip(names, 10.0 ** x)), 'innovations': r}


def _clock(d: _Data, innovations: Optional[np.ndarray], result: Identification) -> str:
    """Return limits.clock for these data: 'stamps', or 'regular' when the stamps jitter.

    The fits take the samples as regular (the period d.dt). A stamp off its regular time
    by delta_k means, if the stamp is when the position was read, a position
    theta(t_reg) + omega delta_k: the position innovations of the regular model then
    follow omega delta_k with slope 1. If the drive sampled on its clock and the stamp
    was taken later (a driver that stamps when it reads), they do not follow it (slope 0).
    The slope, by least squares on the fit part, decides; with stamps steady to within a
    tenth of the position noise it does not matter, and the stamps are kept.
    """
    if innovations is None:
        return 'stamps'
    clock = Clock(Limits(sample_period=d.dt, clock='regular'))
    delta = d.t - clock.times(d.t)
    x = (d.w_smooth * delta)[d.train][d.burn:]
    r = innovations[d.train][d.burn:, 0]
    spread = float(np.sqrt(np.mean(x * x)))
    result.quality['stamp_jitter_std [s]'] = float(np.std(np.diff(d.t)) / math.sqrt(2.0))
    if not spread > 0.1 * math.sqrt(d.R_theta + 1e-300):
        return 'stamps'
    slope = float(np.dot(x, r) / np.dot(x, x))
    result.quality['stamp_slope'] = slope
    if slope < 0.5:
        result.warnings.append(
            f'the stamps jitter ({1e6 * result.quality["stamp_jitter_std [s]"]:.3g} us) but '
            f'the positions follow a steady clock of {d.dt:g} s (slope {slope:.2f}): the '
            'observer steps by whole sample periods (limits.clock: regular)')
        return 'regular'
    return 'stamps'


def _inertia(seed: MotorParameters, c: float, elec: Optional[dict],
             result: Identification) -> Tuple[float, float, str]:
    """Return (J, the torque constant K, where J came from).

    J = K / c: K from the back-EMF constant when the voltage gave it well, else the seed's
    torque constant; without either, the seed's J (and K = c J).
    """
    kind = seed.kind
    torque_const = seed.torque_constant if kind == 'armature' else seed.Laf
    if elec is not None and not elec['K'] > 0:
        result.warnings.append(
            f"the back-EMF constant fitted from the voltage is {elec['K']:.3g} V*s/rad, not "
            'positive: the current equation does not fit the recorded voltage (a voltage that '
            'changes within a sample period, a voltage signal that is not what the drive '
            'applies, or a back-EMF too small against R i to see); R and L may be biased, and '
            "J is taken from the seed's torque constant")
    if elec is not None and elec['rel_std']['K'] < 0.2 and elec['K'] > 0:
        return elec['K'] / c, elec['K'], 'from the back-EMF constant (voltage) and c'
    if torque_const > 0:
        result.not_identified.append('the torque constant: taken from the seed file (J follows '
                                     'from it); the observer depends only on K/J, Bv/J')
        return torque_const / c, torque_const, "from the seed's torque constant and c"
    result.not_identified.append('J: no voltage and no torque constant in the seed, so J is '
                                 "the seed's and K, Bv and the friction are scaled to it; "
                                 'the observer depends only on their ratios')
    return seed.J, c * seed.J, 'kept from the seed (no voltage and no torque constant)'


def _estimates(result: Identification, d: _Data, kind: str, fit: dict, J: float,
               J_note: str, elec: Optional[dict]) -> None:
    """Fill ``result.estimates`` (value, std, unit) and warn about poorly excited ones."""
    v, sd = fit['values'], fit['std']
    c = v['c']
    rel_c = sd['c'] / abs(c) if math.isfinite(sd['c']) else math.nan
    est = result.estimates
    est['K/J'] = Estimate(c, sd['c'], '1/(A*s^2)' if kind == 'armature' else 'N*m/(A^2 kg*m^2)')
    est['Bv/J'] = Estimate(v['b'], sd['b'], '1/s')
    est['Fc+/J'] = Estimate(v['f+'], sd['f+'], 'rad/s^2')
    est['Fc-/J'] = Estimate(v['f-'], sd['f-'], 'rad/s^2')
    est['J'] = Estimate(J, J * rel_c if math.isfinite(rel_c) else math.nan, 'kg*m^2', J_note)
    est['encoder quantum'] = Estimate(d.q, math.nan, 'rad')
    est['current noise'] = Estimate(d.sigma_i, math.nan, 'A')
    if elec is not None:
        rel = elec['rel_std']
        est['R'] = Estimate(elec['R'], abs(elec['R']) * rel['R'], 'ohm')
        est['L'] = Estimate(elec['L'], abs(elec['L']) * rel['L'], 'H')
        est['K (back-EMF)'] = Estimate(elec['K'], abs(elec['K']) * rel['K'], 'V*s/rad')
    for name, e in est.items():
        if e.poorly_excited:
            result.warnings.append(f'{name} = {e.value:.4g} +- {e.std:.2g} {e.unit}: poorly '
                                   'excited (std above 20 % of the value)')


def _parameters(result: Identification, d: _Data, kind: str, structure: str, fit: dict,
                J: float, K: float, elec: Optional[dict], noise: dict) -> None:
    """Fill ``result.parameters``: the parameter file's values (SI)."""
    v = fit['values']
    p = result.parameters
    p['motor.type'] = kind
    p['motor.torque_constant' if kind == 'armature' else 'motor.mutual_inductance'] = float(K)
    p['motor.inertia'] = float(J)
    p['motor.viscous_friction'] = float(max(v['b'], 0.0) * J)
    p['motor.coulomb_friction_positive'] = float(max(v['f+'], 0.0) * J)
    p['motor.coulomb_friction_negative'] = float(max(v['f-'], 0.0) * J)
    if elec is not None:
        p['motor.armature_resistance'] = float(elec['R'])
        p['motor.armature_inductance'] = float(elec['L'])
    p['sensors.encoder_counts_per_rev'] = int(round(2 * math.pi / d.q)) if d.q > 0 else 0
    p['sensors.typical_current'] = float(max(np.sqrt(np.mean(d.current ** 2)), 1e-3))
    # sensors.typical_armature_voltage is not written: with it the field motor's predicted
    # noise is nearer the truth, but the auto tuner then picks gains whose error is larger
    # (benchmark: 2.46 against 1.41 rad/s; docs/tuning.md)
    p['observer.model'] = structure
    p['observer.estimate_load'] = True
    p['observer.tuning'] = 'auto'
    p['observer.certificate_norm'] = 'lyapunov'
    p['observer.sample_period'] = float(d.dt)
    x = noise['x']
    if structure == 'current_filtered':
        sens = 1.0 if kind == 'armature' else 2 * p['sensors.typical_current']
        p['sensors.current_noise_std'] = float(math.sqrt(x['ru']) / sens)
        p['model_noise.current_rate'] = float(math.sqrt(x['qa']) / (abs(v['c']) * sens))
    else:
        p['sensors.current_noise_std'] = float(d.sigma_i)
        p['model_noise.current_rate'] = 0.0
    p['model_noise.torque_rate'] = float(math.sqrt(x['qt']) * J)
    p['model_noise.torque_noise'] = float(math.sqrt(x['qw']) * J)
    p['sensors.position_noise_std'] = float(math.sqrt(x['rp']))
    if result.quality.get('current_outliers'):
        p['limits.current_outlier_threshold'] = 5.0


def identify(samples: Dict[str, np.ndarray], seed: MotorParameters, structure: str = 'auto',
             hold_out: float = 0.25) -> Identification:
    """Identify a motor and its observer's noise model from samples (module docstring).

    ``seed``: the motor kind, and the values kept where the data cannot tell (J without
    a torque constant or voltage, R and L without a voltage). ``structure``: the observer
    model to fit the noise for: 'current_filtered' (no voltage needed), 'full' (needs the
    voltage and the electrics), or 'auto' (full when the voltage fits, else
    current_filtered).
    """
    if not 0.05 <= hold_out <= 0.5:
        raise IdentificationError(f'--hold-out: {hold_out!r} must be in [0.05, 0.5]')
    kind = seed.kind
    result = Identification()
    d = _prepare(samples, kind, hold_out, result)
    mech = _mechanics(d, result)
    c, b = mech['values']['c'], mech['values']['b']
    if not c > 0:
        raise IdentificationError(
            f'identify: the fitted torque gain c = {c:.3g} is not positive: the current does '
            'not drive the position the way a motor does (sign convention of the current or '
            'the position? a different joint?)')
    elec = _electrics(d, kind, result)
    if elec is None:
        result.not_identified.append('R and L: no voltage in the data; the observer models '
                                     'current_filtered and current_fed need neither, and the '
                                     "simulator keeps the seed's")
    if structure == 'auto':  # a field motor's observer is the sensorless full model
        structure = 'full' if elec is not None or kind == 'field' else 'current_filtered'
    noise = _observer_noise(d, structure, c, b, result)
    fit = {'values': dict(mech['values']), 'std': dict(mech['std'])}
    J, K, J_note = _inertia(seed, c, elec, result)
    _estimates(result, d, kind, fit, J, J_note, elec)
    _parameters(result, d, kind, structure, fit, J, K, elec, noise)
    result.parameters['limits.clock'] = _clock(d, noise['innovations'], result)
    result.quality['samples'] = float(len(d.t))
    result.quality['duration [s]'] = float(d.t[-1] - d.t[0])
    return result
