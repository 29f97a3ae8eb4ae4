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

"""General output-injection systems, eq. (1)-(3) of the paper.

A system in output-injection form is

    x' = A x + B u + g(C x, u) + Z tau,        y = C x          (1)

and its observer (2) is

    x_hat' = A x_hat + B u + g(y, u) + Z tau + G (y - C x_hat),

so that the error e = x - x_hat obeys the linear equation

    e' = (A - G C) e                                             (3)

whatever g is, because g is evaluated at the measured y. Nothing here
imports ROS: the nodes and the offline tools build on these objects.
"""

from dataclasses import dataclass, field
import math
from typing import Callable, Sequence, Tuple

import numpy as np

# g in column form: g(y, u, xp) -> n columns. y holds the m outputs (observer coordinates),
# u the r inputs, each either an array of N samples (xp = numpy) or one float (xp = math);
# a column may be the constant 0.0. One formula serves the batch and the single-sample path.
Injection = Callable[[Sequence, Sequence, object], Sequence]


def zero_injection(n: int) -> Injection:
    """Return g = 0 for a linear system of n states (e.g. eq. (21))."""
    zeros = (0.0,) * n

    def g(y, u, xp):
        return zeros
    g.is_zero = True
    return g


@dataclass(frozen=True)
class OutputInjectionSystem:
    """x' = A x + B u + g(Cx, u) + Z tau, y = C x: the paper's form (1).

    ``g_columns`` is g in column form (see ``Injection``): ``g(Y, U)`` evaluates it
    on N x m and N x r arrays, ``g_one(y, u)`` on one sample of plain floats.
    ``Z`` is n x 1: it carries the load input tau = M_Z / J [rad/s^2] (eq. (21), (28), (37)).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Z: np.ndarray
    g_columns: Injection
    state_names: Tuple[str, ...]
    output_names: Tuple[str, ...]
    input_names: Tuple[str, ...]
    state_units: Tuple[str, ...] = field(default=())

    def __post_init__(self):
        """Check that the shapes of A, B, C, Z and the names agree."""
        A = np.asarray(self.A, dtype=float)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f'A: shape {A.shape} is not square')
        C = np.atleast_2d(np.asarray(self.C, dtype=float))
        B = np.asarray(self.B, dtype=float).reshape(n, len(self.input_names))
        Z = np.asarray(self.Z, dtype=float).reshape(n, 1)
        if C.shape[1] != n:
            raise ValueError(f'C: shape {C.shape} does not fit n = {n} states')
        if len(self.state_names) != n:
            raise ValueError(f'state_names: {len(self.state_names)} names for {n} states')
        if len(self.output_names) != C.shape[0]:
            raise ValueError(
                f'output_names: {len(self.output_names)} names for {C.shape[0]} outputs')
        if len(self.input_names) != B.shape[1]:
            raise ValueError(
                f'input_names: {len(self.input_names)} names for {B.shape[1]} inputs')
        for name, value in (('A', A), ('B', B), ('C', C), ('Z', Z)):
            if not np.all(np.isfinite(value)):
                raise ValueError(f'{name}: has a non-finite entry: {value.tolist()}')
            value.setflags(write=False)
        object.__setattr__(self, 'A', A)
        object.__setattr__(self, 'B', B)
        object.__setattr__(self, 'C', C)
        object.__setattr__(self, 'Z', Z)

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def linear(self) -> bool:
        """Return whether g = 0: the error dynamics are linear in the samples too."""
        return getattr(self.g_columns, 'is_zero', False)

    @property
    def m(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]

    def g(self, Y: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Return the injection for N samples: N x m outputs, N x r inputs -> N x n."""
        Y = np.asarray(Y, dtype=float)
        N = Y.shape[0]
        U = np.asarray(U, dtype=float).reshape(N, self.B.shape[1])
        cols = self.g_columns([Y[:, j] for j in range(Y.shape[1])],
                              [U[:, j] for j in range(U.shape[1])], np)
        out = np.empty((N, self.n))
        for i, c in enumerate(cols):
            out[:, i] = c
        return out

    def g_one(self, y: Sequence[float], u: Sequence[float]) -> Sequence[float]:
        """Return g(y, u) of one sample, in plain floats (the live path)."""
        return self.g_columns(y, u, math)

    def error_matrix(self, G: np.ndarray) -> np.ndarray:
        """Return the error matrix A - G C of eq. (3)."""
        G = np.asarray(G, dtype=float)
        if G.shape != (self.n, self.m):
            raise ValueError(f'G: shape {G.shape}, expected {(self.n, self.m)}')
        return self.A - G @ self.C

    def rhs(self, x: np.ndarray, u: np.ndarray, tau: float = 0.0) -> np.ndarray:
        """Right-hand side of (1) at one state: A x + B u + g(Cx, u) + Z tau."""
        x = np.asarray(x, dtype=float)
        u = np.atleast_1d(np.asarray(u, dtype=float))
        y = self.C @ x
        return (self.A @ x + self.B @ u + self.g(y[None, :], u[None, :])[0]
                + self.Z[:, 0] * tau)

    def observability_rank(self) -> int:
        """Rank of S = [C; CA; ...; CA^(n-1)], the test quoted after eq. (3)."""
        blocks = [self.C]
        for _ in range(self.n - 1):
            blocks.append(blocks[-1] @ self.A)
        return int(np.linalg.matrix_rank(np.vstack(blocks)))

    def with_load_state(self) -> 'OutputInjectionSystem':
        """Augment the state with a constant load tau (tau' = 0).

        x_a = [x; tau], A_a = [[A, Z], [0, 0]], C_a = [C, 0]: the load becomes
        a state the observer estimates, so an unknown constant load no longer
        biases the velocity estimate. The known-load input Z stays, so a
        measured part of the load can still be fed in.
        """
        n = self.n
        A = np.zeros((n + 1, n + 1))
        A[:n, :n] = self.A
        A[:n, n] = self.Z[:, 0]
        B = np.vstack([self.B, np.zeros((1, self.B.shape[1]))])
        C = np.hstack([self.C, np.zeros((self.m, 1))])
        Z = np.vstack([self.Z, [[0.0]]])
        g0 = self.g_columns

        def g(y, u, xp):
            return tuple(g0(y, u, xp)) + (0.0,)
        g.is_zero = self.linear

        units = self.state_units + ('rad/s^2',) if self.state_units else ()
        return OutputInjectionSystem(
            A=A, B=B, C=C, Z=Z, g_columns=g,
            state_names=self.state_names + ('load_accel',),
            output_names=self.output_names, input_names=self.input_names,
            state_units=units)
