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

"""The numpy-only linear algebra against scipy's, which the tests may import."""

from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np
import pytest
import scipy.linalg as sl
from scipy.signal import lfilter

from dcmotor_observer.model import linalg


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, (4, 4), elements=st.floats(-3, 3)),
       st.sampled_from([1e-6, 1e-2, 1.0, 30.0, 1e3]))
def test_expm_equals_scipy(A, scale):
    A = A * scale
    want = sl.expm(A)
    if not np.all(np.isfinite(want)) or np.max(np.abs(want)) > 1e250:
        return
    got = linalg.expm(A)
    # the relative condition of exp grows with ||A||: two good algorithms differ that much
    tol = 1e-12 * max(1.0, float(np.linalg.norm(A, 1)))
    assert np.linalg.norm(got - want) <= tol * max(np.linalg.norm(want), 1e-300)


def test_expm_of_a_stack_equals_one_by_one():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(7, 5, 5)) * np.array([1e-4, 0.1, 1, 5, 20, 100, 0])[:, None, None]
    stack = linalg.expm(A)
    for a, e in zip(A, stack):
        assert np.allclose(e, sl.expm(a), rtol=1e-11, atol=1e-12 * np.abs(e).max())
    assert np.all(np.isnan(linalg.expm(np.full((2, 2, 2), np.nan))))


@pytest.mark.parametrize('n', [1, 3, 5, 13])
def test_lyapunov_solvers_equal_scipy(n):
    rng = np.random.default_rng(n)
    A = rng.normal(size=(n, n))
    A /= 1.1 * np.max(np.abs(np.linalg.eigvals(A)))
    Q = rng.normal(size=(n, n))
    Q = Q @ Q.T
    X = linalg.solve_discrete_lyapunov(A, Q)
    assert np.allclose(X, sl.solve_discrete_lyapunov(A, Q), rtol=1e-9, atol=1e-12)
    Ac = rng.normal(size=(n, n)) - 3 * np.sqrt(n) * np.eye(n)
    X = linalg.solve_continuous_lyapunov(Ac, Q)
    assert np.allclose(X, sl.solve_continuous_lyapunov(Ac, Q), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize('n', [2, 4, 7])
def test_riccati_equals_scipy_and_refuses_an_undetectable_pair(n):
    rng = np.random.default_rng(10 + n)
    A = rng.normal(size=(n, n))
    B = rng.normal(size=(n, 2))
    Q = np.eye(n)
    R = np.diag([1.0, 0.1])
    X = linalg.solve_continuous_are(A, B, Q, R)
    assert np.allclose(X, sl.solve_continuous_are(A, B, Q, R), rtol=1e-8, atol=1e-10)
    with pytest.raises(np.linalg.LinAlgError):  # an unstable mode nothing reaches
        linalg.solve_continuous_are(np.diag([1.0, -1.0]), np.array([[0.0], [1.0]]),
                                    np.zeros((2, 2)), np.eye(1))


def test_balance_gives_scipys_balanced_matrix():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n = int(rng.integers(2, 7))
        M = rng.normal(size=(n, n)) * np.logspace(-4, 4, n)[:, None]
        d = linalg.balance(M)
        B, _ = sl.matrix_balance(M, permute=False)
        mine = M * d[None, :] / d[:, None]
        assert np.allclose(mine, B, rtol=1e-12)
        assert np.all(np.log2(d) == np.round(np.log2(d)))  # powers of 2: no rounding


@pytest.mark.parametrize('a', [0.0, 0.5, -0.9, 0.999999, 0.3 + 0.4j])
def test_first_order_filter_equals_lfilter(a):
    rng = np.random.default_rng(4)
    x = rng.normal(size=3001) + (1j * rng.normal(size=3001) if isinstance(a, complex) else 0)
    want, _ = lfilter([1.0], [1.0, -a], x, zi=[a * 2.5])
    got = linalg.first_order_filter(a, x, 2.5)
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))
    cols = linalg.first_order_filter(np.array([a, 0.1]), np.column_stack([x, x]),
                                     np.array([2.5, 0.0]))
    assert np.allclose(cols[:, 0], want, rtol=0, atol=1e-12 * np.max(np.abs(want)))
    assert len(linalg.first_order_filter(a, np.zeros(0))) == 0
