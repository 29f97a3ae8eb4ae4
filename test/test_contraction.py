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

"""Contraction analysis: the paper's Fig. 1, Proposition 2, Gershgorin, norms, properties."""

import math

from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays
import numpy as np
import pytest
from scipy.linalg import expm

from dcmotor_observer.model.contraction import balancing_weights, certify, gershgorin_bound, \
    log_norm, lyapunov_metric, peak_factor, proposition2, spectral_abscissa, transformed

# The paper's motivating matrix (6)
M6 = np.array([[-1.0, 20, 0, 0], [0, -2, 20, 0], [0, 0, -3, 20], [0, 0, 0, -4]])


def test_figure1_trajectory_peaks_near_141_at_1_38():
    t = np.linspace(0, 5, 5001)
    norms = [np.linalg.norm(expm(M6 * tk) @ [0, 0, 0, 1.0]) for tk in t]
    k = int(np.argmax(norms))
    assert norms[k] == pytest.approx(140.8, abs=0.2)
    assert t[k] == pytest.approx(1.38, abs=0.01)


def test_matrix6_peak_factor_is_about_144_at_1_37():
    peak, t_peak = peak_factor(M6)
    assert peak == pytest.approx(143.65, abs=0.05)
    assert t_peak == pytest.approx(1.374, abs=0.005)
    # the exact sup is at least every sampled value
    assert peak >= max(np.linalg.norm(expm(M6 * tk), 2) for tk in np.linspace(0, 4, 401))


def test_matrix6_has_real_negative_eigenvalues_but_is_no_contraction():
    cert = certify(M6)
    assert sorted(e[0] for e in cert.eigenvalues) == pytest.approx([-4, -3, -2, -1])
    assert not cert.contracting
    assert cert.log_norm > 0
    assert 'peaking' in cert.reason
    assert not cert.proposition2


def test_log_norm_is_eq10_and_bounds_the_exponential():
    rng = np.random.default_rng(1)
    for _ in range(20):
        M = rng.normal(size=(4, 4))
        mu = log_norm(M)
        assert mu == pytest.approx(np.linalg.eigvalsh((M + M.T) / 2).max())
        # Definition 1, eq. (8): mu = lim (||I + h M|| - 1) / h
        h = 1e-7
        assert (np.linalg.norm(np.eye(4) + h * M, 2) - 1) / h == pytest.approx(mu, abs=1e-4)
        for t in (0.01, 0.1, 1.0):
            assert np.linalg.norm(expm(M * t), 2) <= math.exp(mu * t) * (1 + 1e-12)


def test_gershgorin_bounds_the_log_norm():
    rng = np.random.default_rng(2)
    for _ in range(50):
        M = rng.normal(size=(3, 3))
        assert gershgorin_bound(M) >= log_norm(M) - 1e-12


def test_proposition2_conditions_and_alpha():
    M = np.array([[-5.0, 1, 1], [1, -4, 0.5], [0.5, 1, -3]])
    ok, alpha, failures = proposition2(M)
    assert ok and not failures
    # (16): alpha = max_i a_ii + sum_j |(a_ij + a_ji)/2|
    assert alpha == pytest.approx(max(-5 + 1 + 0.75, -4 + 1 + 0.75, -3 + 0.75 + 0.75))
    assert log_norm(M) <= alpha
    M[2, 2] = -1.0  # row 3 sum 1.5 > 1: (13) fails
    ok, _, failures = proposition2(M)
    assert not ok and any(f.startswith('(13)') for f in failures)


def test_weighted_norm_is_a_change_of_units():
    # ||W e|| with W = diag(w): the coupling M_12 becomes M_12 w1 / w2. Contracts in
    # the plain norm, not when state 2 is measured in units 1000 x larger (w2 = 1e-3).
    M = np.array([[-1.0, 1.5], [0.0, -1.0]])
    assert certify(M).contracting
    assert not certify(M, norm='weighted', weights=[1.0, 1e-3]).contracting
    cert = certify(M, norm='weighted', weights=[1.0, 10.0])
    assert cert.contracting
    assert cert.peak_bound == pytest.approx(10.0)


def test_lyapunov_norm_certifies_matrix6_with_a_peak_bound():
    cert = certify(M6, norm='lyapunov', max_peak=1000.0)
    assert cert.contracting and cert.rate > 0
    # the plain norm bound cond(T) must cover the true peak
    assert cert.peak_bound >= cert.peak_factor


def test_balancing_weights_balance():
    M = np.array([[-1.0, 1e4], [-1e-4, -2.0]])
    w = balancing_weights(M)
    B = transformed(M, np.diag(w))
    assert abs(B[0, 1]) == pytest.approx(abs(B[1, 0]), rel=3.0)


def test_discrete_norm_within_exp_mu_dt():
    M = np.array([[-1000.0, 0, 1], [0, -2, -0.02], [-1, 0.02, -10]])
    cert = certify(M, dt=1e-3)
    assert cert.discrete_norm <= cert.discrete_bound * (1 + 1e-12)
    assert cert.discrete_bound == pytest.approx(math.exp(cert.log_norm * 1e-3))


def test_forward_euler_breaks_the_contraction_exact_step_does_not():
    # docs/derivations.md: with g11 = 1000 and T = 2 ms, 1 - g11 T = -1
    M = np.array([[-1000.0, 0, 1], [0, -2, -0.02], [-1, 0.02, -10]])
    T = 2e-3
    assert np.linalg.norm(np.eye(3) + M * T, 2) >= 1.0
    assert np.linalg.norm(expm(M * T), 2) < 1.0


def test_bad_matrix_is_refused_by_name():
    with pytest.raises(ValueError, match='matrix: shape'):
        certify(np.ones((2, 3)))
    with pytest.raises(ValueError, match='non-finite'):
        certify(np.array([[np.nan]]))


def test_unstable_matrix():
    cert = certify(np.array([[1.0, 0], [0, -1]]))
    assert not cert.contracting and math.isinf(cert.peak_factor)
    assert lyapunov_metric(np.array([[1.0, 0], [0, -1]])) is None


@st.composite
def square(draw):
    n = draw(st.integers(1, 4))
    vals = draw(arrays(np.float64, (n, n), elements=st.floats(-30, 30, allow_nan=False)))
    return vals


@settings(max_examples=150, deadline=None)
@given(square())
def test_property_certified_spectral_contraction_never_peaks_above_one(M):
    cert = certify(M)
    if cert.contracting:
        times = np.concatenate([np.geomspace(1e-5, 10, 60)])
        norms = np.linalg.norm(expm(times[:, None, None] * M[None]), 2, axis=(1, 2))
        assert np.all(norms <= 1 + 1e-9)
        assert cert.peak_factor == 1.0


@settings(max_examples=60, deadline=None)
@given(square(), st.sampled_from(['weighted', 'lyapunov']))
def test_property_certificate_bounds_hold_in_their_norm(M, norm):
    n = M.shape[0]
    cert = certify(M, norm=norm, weights=np.linspace(1, 3, n) if norm == 'weighted' else None)
    if cert.contracting:
        T = np.array(cert.transform)
        for t in (1e-3, 0.05, 0.5, 3.0):
            E = expm(M * t)
            assert np.linalg.norm(transformed(E, T), 2) <= math.exp(cert.log_norm * t) * \
                (1 + 1e-8) + 1e-12
            assert np.linalg.norm(E, 2) <= cert.peak_bound * (1 + 1e-8) + 1e-12


@settings(max_examples=80, deadline=None)
@given(square())
def test_property_abscissa_below_log_norm(M):
    assert spectral_abscissa(M) <= log_norm(M) + 1e-9


def test_peak_factor_is_the_sup_for_bounded_marginal_semigroups():
    """[[0,0],[1,-1]]: exp(Mt) = [[1, 0], [1 - e^-t, e^-t]], norm -> sqrt(2), never inf."""
    peak, _ = peak_factor(np.array([[0.0, 0.0], [1.0, -1.0]]))
    assert peak == pytest.approx(math.sqrt(2.0), rel=1e-6)
    assert math.isinf(peak_factor(np.array([[0.0, 1.0], [0.0, 0.0]]))[0])  # a Jordan block


@settings(max_examples=80, deadline=None)
@given(arrays(np.float64, (3, 3), elements=st.floats(-5, 5)), st.floats(0.01, 2.0))
def test_property_peak_factor_is_not_below_a_dense_sample(M, margin):
    """The reported peak is the sup (within 1e-4), not a local maximum."""
    from scipy.linalg import expm
    M = M - (np.max(np.linalg.eigvals(M).real) + margin) * np.eye(3)
    peak, t_peak = peak_factor(M)
    alpha = -np.max(np.linalg.eigvals(M).real)
    ts = np.linspace(0.0, 40.0 / alpha, 3000)
    dense = np.max(np.linalg.norm(expm(ts[:, None, None] * M[None]), 2, axis=(1, 2)))
    assert peak >= dense * (1 - 1e-4)
    assert np.linalg.norm(expm(M * t_peak), 2) == pytest.approx(peak, rel=1e-9)


def test_a_stiff_contraction_is_certified_at_its_slow_rate():
    """diag(-1e13, -2): the tolerance scales with eps ||M||, not a fixed 1e-12 ||M||."""
    cert = certify(np.diag([-1e13, -2.0]))
    assert cert.contracting and cert.rate == pytest.approx(2.0)
    assert 'contracting' in cert.reason and '>= 0' not in cert.reason


def test_disturbance_bound_is_the_steady_error_and_bounds_every_input():
    """e' = M e + b d: steady |c^T M^-1 b|; certified ||c T^-1|| ||T b|| / rate bounds it."""
    from dcmotor_observer.model.contraction import disturbance_bound
    from scipy.integrate import solve_ivp
    M = np.array([[-1000.0, 1.0], [-1.0, -10.0]])
    b, c = np.array([0.0, 1.0]), np.array([0.0, 1.0])
    cert = certify(M)
    bound = disturbance_bound(M, cert.transform, b, c, cert.rate)
    assert bound.steady == pytest.approx(abs(c @ np.linalg.solve(M, b)))
    d = lambda t: np.sign(np.sin(7 * t))  # noqa: E731, a disturbance of size 1
    sol = solve_ivp(lambda t, e: M @ e + b * d(t), (0, 3), [0.0, 0.0], max_step=1e-3)
    assert np.max(np.abs(c @ sol.y)) <= bound.certified + 1e-9
    assert bound.certified >= bound.steady


# a strongly non-normal Hurwitz matrix on which LAPACK's symmetric eigensolver did not
# converge for ||exp(M t)|| at a long horizon (a fuzz of 2,050 such matrices found it)
NON_CONVERGING = [[641.8726997085349, 1246.769098427036, 4932.5333570725725, 4877.133084001627],
                  [2460.4295829985967, -112.2273577078277, 5760.278203473551,
                   2120.1442572881174],
                  [9.325029107811831, -288.08958759199464, 1801.187886671297,
                   2286.7961504604436],
                  [-294.88894286035816, 129.59912005245098, -2975.2266167257408,
                   -3170.7619715974715]]


@pytest.mark.parametrize('norm', ['spectral', 'weighted', 'lyapunov'])
def test_the_certificate_never_fails_on_a_finite_matrix(norm):
    """The matrix above: a certificate or a refusal with a reason, never LinAlgError."""
    M = np.array(NON_CONVERGING)
    assert np.max(np.linalg.eigvals(M).real) < 0
    cert = certify(M, norm)
    assert cert.reason and np.isfinite(cert.log_norm)
    assert cert.peak_bound >= 1.0


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2 ** 31 - 1))
def test_property_strongly_non_normal_hurwitz_matrices_always_get_an_answer(seed):
    """Random 4 x 4 Hurwitz matrices, off-diagonal entries up to 1e300 times the diagonal:
    each norm gives a certificate or a refusal with its reason, never a LinAlgError."""
    rng = np.random.default_rng(seed)
    n = 4
    U = np.triu(rng.normal(size=(n, n)), 1) * 10.0 ** rng.uniform(0, 300)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    M = Q @ (U - np.diag(10.0 ** rng.uniform(-3, 3, n))) @ Q.T
    if not np.all(np.isfinite(M)):
        return
    with np.errstate(all='ignore'):
        for norm in ('spectral', 'weighted', 'lyapunov'):
            cert = certify(M, norm)
            assert cert.reason
