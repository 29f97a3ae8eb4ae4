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

"""The discrete-time output-injection observer: exact stepping with variable dt.

Between samples the observer (2) is linear in x_hat,

    x_hat' = M x_hat + w(t),   M = A - G C (eq. (3)),
    w = B u + g(y, u) + G y + Z tau,

with w known at every sample. Taking w linear between samples (first-order
hold) and integrating exactly,

    x_k = Phi x_{k-1} + Gp w_{k-1} + Gc w_k,    Phi = exp(M dt),

so the estimate at t_k already uses y(t_k). The error obeys
e_k = Phi e_{k-1} + r_k: Phi = exp((A - GC) dt) keeps the certificate,
||Phi|| <= exp(mu dt) (Definition 1), and r_k = O(dt^3) is the local error of
interpolating y (and u, ``input_hold='foh'``) linearly between samples (zero when they
are linear). With ``input_hold='zoh'`` the input u_(k-1) is held over the interval, as a
digital drive holds its voltage command: w at the right end is then taken with u_(k-1).

``Observer.run`` processes whole arrays (the replay); ``Observer.step_one`` one
sample in plain floats (the live node), with the same matrices from the same cache:
equal to rounding (test_observer). The matrices come from :class:`Discretisation`:
one expm per 1 us of dt, corrected to the exact dt.
"""

from collections import OrderedDict
from itertools import repeat
from operator import mul
from typing import List, Optional, Sequence, Tuple

import numpy as np

from .linalg import expm, first_order_filter
from .system import OutputInjectionSystem


def generator(M: np.ndarray) -> np.ndarray:
    """Return H = [[M, I, 0], [0, 0, I], [0, 0, 0]]: exp(H dt)'s first block row is FOH's."""
    n = M.shape[0]
    H = np.zeros((3 * n, 3 * n))
    H[:n, :n] = M
    H[:n, n:2 * n] = np.eye(n)
    H[n:2 * n, 2 * n:] = np.eye(n)
    return H


def foh_rows(M: np.ndarray, dts: np.ndarray) -> np.ndarray:
    """Return R(dt) = [Phi, Gamma0, Gamma2] (n x 3n) for each dt, exactly (expm).

    R is the first block row of exp(H dt): x(dt) = Phi x0 + Gamma0 w0 + Gamma2 c for
    w(s) = w0 + c s, with Phi = exp(M dt), Gamma0 = int_0^dt exp(M s) ds and
    Gamma2 = int_0^dt exp(M (dt - s)) s ds.
    """
    M = np.asarray(M, dtype=float)
    n = M.shape[0]
    dts = np.atleast_1d(np.asarray(dts, dtype=float))
    return expm(generator(M)[None] * dts[:, None, None])[:, :n, :]


def split_rows(R: np.ndarray, dts: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (Phi, Gp, Gc) stacks from R stacks.

    With c = (w1 - w0) / dt: x1 = Phi x0 + Gp w0 + Gc w1, Gc = Gamma2 / dt and
    Gp = Gamma0 - Gc.
    """
    n = R.shape[1]
    Gc = R[:, :, 2 * n:] / np.asarray(dts, dtype=float)[:, None, None]
    return R[:, :, :n], R[:, :, n:2 * n] - Gc, Gc


def foh_matrices(M: np.ndarray, dts: np.ndarray
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (Phi, Gp, Gc) for each dt: the exact FOH discretisation of x' = M x + w.

    x_k = Phi x_{k-1} + Gp w_{k-1} + Gc w_k for w linear between the samples;
    computed with one matrix exponential per dt (:func:`foh_rows`).
    """
    dts = np.atleast_1d(np.asarray(dts, dtype=float))
    return split_rows(foh_rows(M, dts), dts)


GRID_NS = 1000  # dt cache grid [ns]: one exact expm per 1 us of dt
STEADY_STEPS = 64  # exact steps (a regular clock's whole periods) kept ready per sample


def _products(rows: List[list], v: list) -> list:
    """Return the matrix-vector product rows @ v in plain floats.

    sum(row_i * v) of each row, all inside C calls (no Python frame per row: this is
    the live path's step).
    """
    return list(map(sum, map(map, repeat(mul, len(rows)), rows, repeat(v, len(rows)))))


class Discretisation:
    """R(dt) for any dt [ns] from one exact expm per grid point, LRU-cached.

    Live stamps jitter, so dt is rarely the same twice and a cache of exact dts
    misses (an expm per sample). With dt = k GRID_NS + d (|d| <= GRID_NS / 2),
    R(dt) = R(k GRID_NS) exp(H d) = sum_j P_j d^j, P_j = R(k GRID_NS) H^j / j!:
    the Taylor series of exp(H d), cut at the order J where the remainder
    (|H| d)^(J+1) / (J+1)! is below 1e-16 (J <= 12; beyond that, or for dt
    below the grid, R is computed exactly: the observer keeps the exact steps it
    takes, see ``Observer.step_one``). d = 0 (a steady rate) is exact.
    """

    def __init__(self, M: np.ndarray, cache_size: int):
        """Prepare R(dt) of the error matrix M, keeping ``cache_size`` grid points."""
        self.M = M
        self.n = M.shape[0]
        self.H = generator(M)
        self.size = cache_size
        self.cache: OrderedDict = OrderedDict()  # grid point k -> P stack
        h = np.linalg.norm(self.H, 2) * GRID_NS * 0.5e-9
        self.order = None
        if h < 0.5:
            rem, order = h, 0  # rem = h^(J+1) / (J+1)!, the first term left out
            while rem >= 1e-16 and order < 12:
                order += 1
                rem *= h / (order + 1)
            self.order = order if rem < 1e-16 else None
        self.powers = None
        if self.order is not None:
            P = [np.eye(3 * self.n)]
            for j in range(1, self.order + 1):
                P.append(P[-1] @ self.H / j)
            self.powers = np.stack(P)  # H^j / j!
            self._exponents = np.arange(self.order + 1)

    def _grid(self, keys: list) -> list:
        """Return the P stacks ((J+1) x n x 3n) of grid points k, computing the missing."""
        missing = [k for k in keys if k not in self.cache]
        if missing:
            R0 = foh_rows(self.M, np.array(missing, dtype=float) * (GRID_NS * 1e-9))
            for i, k in enumerate(missing):
                self.cache[k] = np.einsum('ij,qjk->qik', R0[i], self.powers)
        out = [self.cache[k] for k in keys]
        for k in keys:
            self.cache.move_to_end(k)
        while len(self.cache) > self.size:
            self.cache.popitem(last=False)
        return out

    def poly_one(self, dt_ns: int):
        """Return (R, None) when R(dt) is a cached or exact matrix, else (P, d^j).

        P is the (J+1) x n x 3n stack of the grid point and d^j the powers of the
        offset, so that R(dt) v = sum_j d^j (P_j v): the live step multiplies
        the state vector, not the matrices.
        """
        k = (dt_ns + GRID_NS // 2) // GRID_NS
        if self.order is None or k == 0:
            return foh_rows(self.M, np.array([dt_ns * 1e-9]))[0], None
        P = self.cache.get(k)
        if P is None:
            P = self._grid([k])[0]
        else:
            self.cache.move_to_end(k)
        d = (dt_ns - k * GRID_NS) * 1e-9
        if d == 0:
            return P[0], None
        return P, d ** self._exponents

    def rows(self, dt_ns: np.ndarray) -> np.ndarray:
        """Return R (N x n x 3n) for integer dts [ns]."""
        dt_ns = np.asarray(dt_ns, dtype=np.int64)
        k = (dt_ns + GRID_NS // 2) // GRID_NS
        if self.order is None or np.any(k == 0):
            return foh_rows(self.M, dt_ns * 1e-9)
        d = (dt_ns - k * GRID_NS) * 1e-9
        uk, inv = np.unique(k, return_inverse=True)
        P = np.stack(self._grid(uk.tolist()))[inv.reshape(-1)]  # N x (J+1) x n x 3n
        pw = d[:, None] ** np.arange(self.order + 1)[None]  # d^j; 0^0 = 1
        return np.einsum('nq,nqik->nik', pw, P)


MIN_RUN = 32  # steps of one dt below which run() loops in Python
POWER_BLOCK = 64  # steps per block of the matrix-power method
MODAL_TOLERANCE = 1e-11  # the largest relative rounding error accepted from the modal method
_EPS = float(np.finfo(float).eps)


def lti_plan(Phi: np.ndarray):
    """Return how to run x_k = Phi x_(k-1) + h_k without a Python step per sample.

    ('modal', w, V, V^-1): Phi = V diag(w) V^-1 with cond(V) eps <= MODAL_TOLERANCE
    (the relative rounding error of the transformation; each mode is then one first-order
    filter); ('powers', Phi^(j+1) for j < POWER_BLOCK, [Phi^(2^i)]): a stable Phi that is
    defective or nearly so; ('loop',): not stable (spectral radius >= 1) or not finite.
    """
    Phi = np.asarray(Phi, dtype=float)
    n = Phi.shape[0]
    if not np.all(np.isfinite(Phi)):
        return ('loop',)
    w, V = np.linalg.eig(Phi)
    rho = float(np.max(np.abs(w))) if n else 0.0
    if not rho < 1.0:
        return ('loop',)
    try:
        Vinv = np.linalg.inv(V)
        cond = float(np.linalg.norm(V, 2) * np.linalg.norm(Vinv, 2))
    except np.linalg.LinAlgError:
        cond = np.inf
    if np.isfinite(cond) and cond * _EPS <= MODAL_TOLERANCE:
        if np.iscomplexobj(w) and not np.any(w.imag):
            w, V, Vinv = w.real, V.real, Vinv.real
        return ('modal', w, V, Vinv)
    squares = [Phi]
    while 2 ** len(squares) <= POWER_BLOCK:
        squares.append(squares[-1] @ squares[-1])
    stack = [Phi]
    for _ in range(POWER_BLOCK - 1):
        stack.append(Phi @ stack[-1])
    stack = np.stack(stack)
    if not (np.all(np.isfinite(stack)) and all(np.all(np.isfinite(q)) for q in squares)):
        return ('loop',)
    return ('powers', stack, squares)


def _loop(P: np.ndarray, H: np.ndarray, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    for k in range(len(H)):
        x = P @ x + H[k]
        out[k] = x
    return x


def _modal(w, V, Vinv, H: np.ndarray, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """One first-order filter per mode: z_k = w z_(k-1) + g_k, x = V z (z = V^-1 x)."""
    Z = first_order_filter(w, H @ Vinv.T, Vinv @ x)
    X = Z @ V.T
    out[:] = X.real if np.iscomplexobj(X) else X
    return out[-1].copy()


def _powers(stack, squares, H: np.ndarray, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Blocks of L steps: x_(bL+j) = Phi^(j+1) s_b + sum_(i<=j) Phi^(j-i) h_(bL+i).

    The sums within every block at once by doubling (log2 L products of the whole array),
    the block starts s_b in a loop over the blocks.
    """
    N, n = H.shape
    L = len(stack)
    nb = -(-N // L)
    Y = np.zeros((nb * L, n))
    Y[:N] = H
    Y = Y.reshape(nb, L, n)
    span = 1
    for Q in squares:
        if span >= L:
            break
        Y[:, span:] += Y[:, :-span] @ Q.T
        span *= 2
    S = np.empty((nb, n))
    s = x
    last = stack[-1]
    for b in range(nb):
        S[b] = s
        s = last @ s + Y[b, -1]
    X = np.einsum('jik,bk->bji', stack, S) + Y
    out[:] = X.reshape(nb * L, n)[:N]
    return out[-1].copy()


def recurrence(Phi: np.ndarray, idx: np.ndarray, h: np.ndarray, x: np.ndarray,
               out: np.ndarray, plans: Optional[dict] = None) -> np.ndarray:
    """Run x_k = Phi[idx[k]] x_(k-1) + h_k from x; fill out (N x n); return the last x.

    Runs of one dt of at least :data:`MIN_RUN` steps are a linear time-invariant filter,
    computed as :func:`lti_plan` says (equal to the loop to rounding, test_replay_fast);
    the rest steps in a Python loop, and so does a run whose filtered states are not all
    finite (an overflow then happens where the loop has it). ``plans`` caches lti_plan
    by Phi.
    """
    N = len(h)
    if N == 0:
        return x
    plans = {} if plans is None else plans
    cuts = np.flatnonzero(np.diff(idx)) + 1
    edges = [0] + cuts.tolist() + [N]
    for a, b in zip(edges[:-1], edges[1:]):
        P = Phi[idx[a]]
        if b - a < MIN_RUN:
            x = _loop(P, h[a:b], x, out[a:b])
            continue
        key = P.tobytes()
        plan = plans.get(key)
        if plan is None:
            if len(plans) > 64:
                plans.clear()
            plan = plans[key] = lti_plan(P)
        x0 = x
        with np.errstate(all='ignore'):
            if plan[0] == 'modal':
                x = _modal(plan[1], plan[2], plan[3], h[a:b], x0, out[a:b])
            elif plan[0] == 'powers':
                x = _powers(plan[1], plan[2], h[a:b], x0, out[a:b])
        if plan[0] == 'loop' or not np.all(np.isfinite(out[a:b])):
            x = _loop(P, h[a:b], x0, out[a:b])  # overflows where the loop has them
    return x


class Observer:
    """Output-injection observer (2) for a system (1) with gain G, stepped exactly.

    The first sample initialises the estimate: measured coordinates from y
    (x0 = C^+ y), the rest from ``x0_default``. Times must increase strictly
    (the :mod:`estimator` guarantees it for live and replayed data).
    """

    def __init__(self, system: OutputInjectionSystem, G: np.ndarray,
                 x0_default: Optional[np.ndarray] = None, cache_size: int = 1024,
                 input_hold: str = 'foh'):
        """Build the observer; ``cache_size`` discretisations are kept by dt.

        ``input_hold``: 'foh' takes the inputs u linear between samples, like the outputs
        (measured continuous signals: currents); 'zoh' holds u_(k-1) over [t_(k-1), t_k]
        (what a digital drive does with its voltage command).
        """
        if input_hold not in ('foh', 'zoh'):
            raise ValueError(f'input_hold: {input_hold!r} is not foh or zoh')
        self.zoh = input_hold == 'zoh' and system.B.shape[1] > 0
        self.system = system
        self._cache_size = cache_size
        self._x0_default = (np.zeros(system.n) if x0_default is None
                            else np.asarray(x0_default, dtype=float).copy())
        self._Cpinv = np.linalg.pinv(system.C)
        self._measured = np.abs(self._Cpinv).sum(axis=1) > 0
        self.set_gain(G)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the estimate; the next sample initialises it."""
        self.x = None
        self.t = None
        self._last = None  # (y, u, tau) of the last sample, to rebuild w on a gain change
        self._w = None

    def set_gain(self, G: np.ndarray, system: Optional[OutputInjectionSystem] = None,
                 x0_default: Optional[np.ndarray] = None) -> None:
        """Swap the gain (and the system, same size; the initial guess), keeping the estimate.

        It applies from the next sample on: the held injection w of the last
        sample is rebuilt with the new G, so the estimate does not jump.
        """
        if system is not None:
            if (system.n, system.m) != (self.system.n, self.system.m):
                raise ValueError('system: a new system must keep the numbers of states '
                                 'and outputs')
            self.system = system
        if x0_default is not None:
            self._x0_default = np.asarray(x0_default, dtype=float).copy()
        G = np.asarray(G, dtype=float)
        self.M = self.system.error_matrix(G)
        self.G = G
        self._disc = Discretisation(self.M, self._cache_size)
        s = self.system
        self._BG = np.hstack([s.B, G, s.Z]).tolist()  # w = [B G Z] [u; y; tau] + g(y, u)
        self._g_zero = s.linear
        self._steady: dict = {}  # dt [ns] -> (R rows as lists, 1/dt, None, fused): exact
        if getattr(self, '_last', None) is not None:
            y, u, tau = self._last
            self._w = self.injection(np.asarray(y, dtype=float)[None],
                                     np.asarray(u, dtype=float)[None], np.array([tau]))[0]

    def injection(self, Y: np.ndarray, U: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Return w_k = B u_k + g(y_k, u_k) + G y_k + Z tau_k for N samples (N x n)."""
        s = self.system
        return (U @ s.B.T + s.g(Y, U) + Y @ self.G.T + np.outer(tau, s.Z[:, 0]))

    def initial_state(self, y: np.ndarray) -> np.ndarray:
        """Return x0: measured coordinates from y, the others from x0_default."""
        x0 = self._x0_default.copy()
        x0[self._measured] = (self._Cpinv @ y)[self._measured]
        return x0

    def _matrices(self, dts: np.ndarray):
        """Return Phi, Gp, Gc stacks and, per step, the index of its dt.

        dt is taken in whole nanoseconds, the resolution of ROS time, so that the
        float rounding of sample times does not jitter dt.
        """
        ns = np.maximum(np.rint(np.asarray(dts, dtype=float) * 1e9), 1).astype(np.int64)
        uniq, inverse = np.unique(ns, return_inverse=True)
        Phi, Gp, Gc = split_rows(self._disc.rows(uniq), uniq * 1e-9)
        return Phi, Gp, Gc, inverse.reshape(-1)

    # ---------------------------------------------------------------- stepping
    def run(self, t: np.ndarray, Y: np.ndarray, U: np.ndarray,
            tau: Optional[np.ndarray] = None) -> np.ndarray:
        """Process N samples (strictly increasing t [s]); return the N x n estimates.

        The affine parts of all steps at once; the recurrence over runs of one sample
        period as a linear time-invariant filter (:func:`recurrence`), else step by step.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        N = len(t)
        Y = np.asarray(Y, dtype=float).reshape(N, -1)
        U = np.asarray(U, dtype=float).reshape(N, -1)
        tau = np.zeros(N) if tau is None else np.asarray(tau, dtype=float).reshape(N)
        out = np.empty((N, self.system.n))
        if N == 0:
            return out
        W = self.injection(Y, U, tau)
        start = 0
        if self.x is None:
            self.x = self.initial_state(Y[0])
            out[0] = self.x
            start = 1
        else:
            if t[0] <= self.t:
                raise ValueError(f't: {t[0]!r} does not follow the last sample time {self.t!r}')
        if N > start:
            prev_t = np.concatenate([[self.t if start == 0 else t[0]], t[start:-1]])
            dts = t[start:] - prev_t
            if np.any(dts <= 0):
                raise ValueError('t: sample times must increase strictly')
            Phi, Gp, Gc, idx = self._matrices(dts)
            if start == 0 and self._w is None:  # step_one's fused path keeps no w
                self._w = self._w_one(*self._last)
            W_prev = np.vstack([np.asarray(self._w, dtype=float)[None] if start == 0
                                else W[:1], W[start:-1]])
            W_right = W[start:]
            if self.zoh:  # the right end of each interval with the held input u_(k-1)
                U_held = np.vstack([np.asarray(self._last[1], dtype=float)[None]
                                    if start == 0 else U[:1], U[start:-1]])
                W_right = self.injection(Y[start:], U_held, tau[start:])
            # affine part of every step at once, then the sequential recurrence
            h = (np.einsum('kij,kj->ki', Gp[idx], W_prev)
                 + np.einsum('kij,kj->ki', Gc[idx], W_right))
            x = np.asarray(self.x, dtype=float)
            plans = self.__dict__.setdefault('_lti_plans', {})  # Phi bytes -> lti_plan
            self.x = recurrence(Phi, idx, h, x, out[start:], plans)
        self.t = float(t[-1])
        self._w = W[-1]
        self._last = (Y[-1].copy(), U[-1].copy(), float(tau[-1]))
        return out

    def _w_one(self, y, u, tau) -> list:
        """Return w = B u + g(y, u) + G y + Z tau of one sample, in plain floats."""
        gy = (0.0,) * self.system.n if self._g_zero else self.system.g_one(y, u)
        z = list(u) + list(y) + [tau]
        return [gi + sum(map(mul, row, z)) for gi, row in zip(gy, self._BG)]

    def step(self, t: float, y, u, tau: float = 0.0) -> np.ndarray:
        """Process one sample (arrays in, array out); see :meth:`step_one`."""
        return np.array(self.step_one(float(t), [float(v) for v in np.ravel(y)],
                                      [float(v) for v in np.ravel(u)], float(tau)))

    def _fused(self, P: np.ndarray, inv_dt: float) -> Tuple[list, float]:
        """Return the fused step matrix (lists) and the largest |z| it is used for.

        F = [Phi, Gp [B G Z], Gc [B G Z]] gives x_k = F [x, z_(k-1), z_k]: with g = 0 the
        injection is w = [B G Z] z, z = [u, y, tau], so the step x_k = Phi x + Gamma0
        w_(k-1) + Gamma2 (w_k - w_(k-1)) / dt is one product (equal to it to rounding).
        Below the limit neither w nor (w_k - w_(k-1)) / dt can overflow, so both give
        finite numbers alike; beyond it (absurd inputs) step_one takes the step through
        w, as run() does.
        """
        n = self.system.n
        BG = np.asarray(self._BG, dtype=float)
        Gc = P[:, 2 * n:] * inv_dt
        F = np.hstack([P[:, :n], (P[:, n:2 * n] - Gc) @ BG, Gc @ BG])
        scale = max(1.0, float(np.max(np.abs(BG).sum(axis=1), initial=0.0))) * max(1.0, inv_dt)
        return F.tolist(), 1e300 / scale

    def step_one(self, t: float, y: Sequence[float], u: Sequence[float],
                 tau: float = 0.0) -> list:
        """Process one sample in plain floats; return the estimate as a list.

        The live path: the same recurrence and matrices as :meth:`run`, without
        the array set-up that dominates the cost of one sample (equal to ``run``
        to rounding, see test_observer). At a steady rate with g = 0 the step is one
        product with a fused matrix (:meth:`_fused`).
        """
        s = self.system
        if self.x is None:
            w = self._w_one(y, u, tau)
            x = self.initial_state(np.asarray(y, dtype=float)).tolist()
        else:
            if not t > self.t:
                raise ValueError(f't: {t!r} does not follow the last sample time {self.t!r}')
            dt_ns = max(int(round((t - self.t) * 1e9)), 1)
            step = self._steady.get(dt_ns)
            if step is None:
                P, pw = self._disc.poly_one(dt_ns)
                if pw is None:  # a steady rate (or a few periods): R as lists, kept
                    inv = 1e9 / dt_ns
                    step = (P.tolist(), inv, None, self._fused(P, inv) if self._g_zero
                            else None)
                    if len(self._steady) >= STEADY_STEPS:
                        self._steady.clear()
                    self._steady[dt_ns] = step
                else:  # jitter: R(dt) v = sum_j d^j P_j v, in two small products
                    step = (P.reshape(-1, 3 * s.n), 1e9 / dt_ns, pw, None)
            R, inv_dt, pw, fused = step
            yp, up, taup = self._last
            if fused is not None:  # w = [B G Z] z is linear: one product, no w needed
                z = list(up) + list(yp) + [taup] + list(up if self.zoh else u) + list(y) + [tau]
                if max(map(abs, z)) < fused[1]:  # else as below (the same overflows)
                    x = _products(fused[0], list(self.x) + z)
                    self.x, self.t, self._w, self._last = x, t, None, (y, u, tau)
                    return x
            w = self._w_one(y, u, tau)
            wp = self._w if self._w is not None else self._w_one(yp, up, taup)
            wr = self._w_one(y, up, tau) if self.zoh else w
            v = list(self.x) + list(wp) + [(a - b) * inv_dt for a, b in zip(wr, wp)]
            if pw is None:
                x = _products(R, v)
            else:
                x = (pw @ (R @ v).reshape(len(pw), s.n)).tolist()
        self.x = x
        self.t = t
        self._w = w
        self._last = (y, u, tau)
        return x
