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
interpolating y and u linearly between samples (zero when they are linear).

``Observer.run`` processes whole arrays; ``Observer.step`` is ``run`` on one
sample: one code path, equal results.
"""

from collections import OrderedDict
from typing import Optional, Tuple

import numpy as np
from scipy.linalg import expm

from .system import OutputInjectionSystem


def foh_matrices(M: np.ndarray, dts: np.ndarray
                 ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (Phi, Gp, Gc) for each dt: the exact FOH discretisation of x' = M x + w.

    Uses one matrix exponential of the block matrix [[M, I, 0], [0, 0, I/dt],
    [0, 0, 0]] dt, whose first block row is [Phi, Gamma0, Gamma1] with
    x(dt) = Phi x0 + Gamma0 w0 + Gamma1 (w1 - w0); so Gp = Gamma0 - Gamma1 and
    Gc = Gamma1. Vectorised over the array dts.
    """
    M = np.asarray(M, dtype=float)
    n = M.shape[0]
    dts = np.atleast_1d(np.asarray(dts, dtype=float))
    E = np.zeros((len(dts), 3 * n, 3 * n))
    E[:, :n, :n] = M[None] * dts[:, None, None]
    E[:, :n, n:2 * n] = np.eye(n)[None] * dts[:, None, None]
    E[:, n:2 * n, 2 * n:] = np.eye(n)[None]
    F = expm(E)
    Phi = F[:, :n, :n]
    G0 = F[:, :n, n:2 * n]
    G1 = F[:, :n, 2 * n:]
    return Phi, G0 - G1, G1


class Observer:
    """Output-injection observer (2) for a system (1) with gain G, stepped exactly.

    The first sample initialises the estimate: measured coordinates from y
    (x0 = C^+ y), the rest from ``x0_default``. Times must increase strictly
    (the :mod:`estimator` guarantees it for live and replayed data).
    """

    def __init__(self, system: OutputInjectionSystem, G: np.ndarray,
                 x0_default: Optional[np.ndarray] = None, cache_size: int = 1024):
        """Build the observer; ``cache_size`` discretisations are kept by dt."""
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

    @property
    def initialized(self) -> bool:
        """Return whether an estimate exists."""
        return self.x is not None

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
        self._cache = OrderedDict()
        if getattr(self, '_last', None) is not None:
            y, u, tau = self._last
            self._w = self.injection(y[None], u[None], np.array([tau]))[0]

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
        """Return Phi, Gp, Gc stacks and, per step, the index of its dt (LRU-cached).

        dt is taken in whole nanoseconds, the resolution of ROS time, so that the
        float rounding of sample times neither jitters dt nor defeats the cache.
        """
        ns = np.rint(dts * 1e9)
        dts = np.where(ns >= 1, ns * 1e-9, dts)
        if len(dts) == 1:  # the live path: one sample, no unique/stack needed
            (m,) = self._cached([float(dts[0])])
            return m[0][None], m[1][None], m[2][None], np.zeros(1, dtype=int)
        uniq, inverse = np.unique(dts, return_inverse=True)
        mats = self._cached(uniq.tolist())
        return (np.stack([m[0] for m in mats]), np.stack([m[1] for m in mats]),
                np.stack([m[2] for m in mats]), inverse.reshape(-1))

    def _cached(self, dts: list) -> list:
        """Return (Phi, Gp, Gc) for each dt, computing the missing ones; LRU eviction."""
        missing = [d for d in dts if d not in self._cache]
        if missing:
            Phi, Gp, Gc = foh_matrices(self.M, np.array(missing))
            for k, d in enumerate(missing):
                self._cache[d] = (Phi[k], Gp[k], Gc[k])
        mats = [self._cache[d] for d in dts]
        for d in dts:
            self._cache.move_to_end(d)
        while len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return mats

    # ---------------------------------------------------------------- stepping
    def run(self, t: np.ndarray, Y: np.ndarray, U: np.ndarray,
            tau: Optional[np.ndarray] = None) -> np.ndarray:
        """Process N samples (strictly increasing t [s]); return the N x n estimates."""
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
            W_prev = np.vstack([self._w[None] if start == 0 else W[:1], W[start:-1]])
            # affine part of every step at once, then the sequential recurrence
            h = (np.einsum('kij,kj->ki', Gp[idx], W_prev)
                 + np.einsum('kij,kj->ki', Gc[idx], W[start:]))
            x = self.x
            for k in range(N - start):
                x = Phi[idx[k]] @ x + h[k]
                out[start + k] = x
            self.x = x
        self.t = float(t[-1])
        self._w = W[-1]
        self._last = (Y[-1].copy(), U[-1].copy(), float(tau[-1]))
        return out

    def step(self, t: float, y, u, tau: float = 0.0) -> np.ndarray:
        """Process one sample: ``run`` on arrays of length 1."""
        return self.run(np.array([t]), np.atleast_2d(y), np.atleast_2d(u), np.array([tau]))[0]
