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

"""Discrete-time observer: exact FOH stepping, batch = step, contraction of the error map."""

import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from dcmotor_observer.model.contraction import log_norm
from dcmotor_observer.model.design import ObserverDesign
from dcmotor_observer.model.motors import make_observer_model, make_plant, MotorParameters
from dcmotor_observer.model.observer import foh_matrices, Observer

CTMS = MotorParameters('armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01)
SERIES = MotorParameters('series', Rt=7.2, Lt=0.917, J=7.046e-4, Bv=0.004, Laf=0.1236)
M = np.array([[-1000.0, 0, 1], [0, -2, -0.02], [-1, 0.02, -10]])


def test_foh_is_exact_for_piecewise_linear_input():
    rng = np.random.default_rng(5)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(1e-4, 3e-3, 40)]))
    W = rng.normal(size=(len(t), 3))
    x0 = rng.normal(size=3)

    def w(tt):
        return np.array([np.interp(tt, t, W[:, j]) for j in range(3)])

    x = x0
    out = [x0]
    for k in range(1, len(t)):
        Phi, Gp, Gc = foh_matrices(M, np.array([t[k] - t[k - 1]]))
        x = Phi[0] @ x + Gp[0] @ W[k - 1] + Gc[0] @ W[k]
        out.append(x)
    ref = solve_ivp(lambda tt, xx: M @ xx + w(tt), (0, t[-1]), x0, t_eval=t, method='Radau',
                    rtol=1e-12, atol=1e-14, max_step=2e-4)
    assert np.allclose(np.array(out), ref.y.T, atol=1e-9)


def _continuous_observer_reference(design, t_end, dt):
    """A fine solve_ivp of observer (2) fed with the continuous y(t), u(t) of the plant."""
    p = design.model.params
    plant = make_plant(p)

    def u(tt):
        return np.array([6.0 * math.sin(2 * math.pi * 1.5 * tt) + 3.0])

    x0 = np.array([0.0, 0.5, 2.0])
    sol = solve_ivp(lambda tt, x: plant.rhs(x, u(tt), 0.0), (0, t_end), x0, method='Radau',
                    rtol=1e-11, atol=1e-13, dense_output=True, max_step=1e-3)
    m = design.model
    sysm, G = design.system, design.G

    def obs_rhs(tt, xh):
        x = sol.sol(tt)
        sig = plant.signals(x[None], u(tt)[None])
        Y, U, tau = m.measurements(sig)
        return sysm.A @ xh + sysm.B @ U[0] + sysm.g(Y, U)[0] + G @ (Y[0] - sysm.C @ xh)

    sig0 = plant.signals(x0[None], u(0)[None])
    Y0, _, _ = m.measurements(sig0)
    xh0 = np.array([Y0[0, 0], Y0[0, 1], 0.0])
    t = np.arange(0, t_end + dt / 2, dt)
    ref = solve_ivp(obs_rhs, (0, t_end), xh0, t_eval=t, method='Radau', rtol=1e-11,
                    atol=1e-13, max_step=dt)
    X = sol.sol(t).T
    U = np.array([u(tt) for tt in t])
    sig = plant.signals(X, U)
    Y, Uo, tau = m.measurements(sig)
    # the inputs here are continuous signals: the first-order hold is the right model
    obs = Observer(sysm, G, x0_default=design.x0_default(), input_hold='foh')
    disc = obs.run(t, Y, Uo, tau)
    return disc, ref.y.T


@pytest.mark.parametrize('p', [CTMS, SERIES])
def test_discretisation_matches_fine_solve_ivp_and_converges_at_second_order(p):
    m = make_observer_model(p)
    design = ObserverDesign(m, gains=m.paper_gains)
    errs = []
    for dt in (2e-3, 1e-3):
        disc, ref = _continuous_observer_reference(design, 0.4, dt)
        errs.append(np.max(np.abs(disc[:, 2] - ref[:, 2])))
    assert errs[1] < 1e-3 * max(1.0, np.max(np.abs(ref[:, 2])))
    assert errs[0] / errs[1] > 3.0  # FOH: O(dt^2)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(1e-5, 0.05), min_size=2, max_size=30), st.integers(0, 2 ** 31))
def test_property_batch_equals_step_by_step(dts, seed):
    rng = np.random.default_rng(seed)
    m = make_observer_model(SERIES)
    design = ObserverDesign(m, gains=m.paper_gains)
    t = np.cumsum([0.0] + dts)
    Y = np.column_stack([rng.normal(size=len(t)), rng.normal(size=len(t))])
    U = rng.normal(0, 10, size=(len(t), 1))
    tau = rng.normal(size=len(t))
    batch = design.make_observer().run(t, Y, U, tau)
    o = design.make_observer()
    steps = np.array([o.step(t[k], Y[k], U[k], tau[k]) for k in range(len(t))])
    assert np.allclose(batch, steps, rtol=1e-12, atol=1e-12)
    # and in arbitrary chunks
    o = design.make_observer()
    cut = int(rng.integers(1, len(t)))
    chunks = np.vstack([o.run(t[:cut], Y[:cut], U[:cut], tau[:cut]),
                        o.run(t[cut:], Y[cut:], U[cut:], tau[cut:])])
    assert np.allclose(batch, chunks, rtol=1e-12, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.floats(1e-6, 1.0))
def test_property_discrete_error_map_contracts_as_exp_mu_dt(dt):
    Phi, _, _ = foh_matrices(M, np.array([dt]))
    assert np.linalg.norm(Phi[0], 2) <= math.exp(log_norm(M) * dt) * (1 + 1e-10)
    assert np.allclose(Phi[0], expm(M * dt))


def _linear_plant_error(dt):
    """Observer error on the exactly sampled linear armature plant (u linear per step)."""
    m = make_observer_model(CTMS)
    design = ObserverDesign(m, gains=m.paper_gains)
    s = design.system
    t = np.arange(0, 0.2, dt)
    U = (np.sin(t * 7) * 5)[:, None]
    Phi, Gp, Gc = foh_matrices(s.A, np.array([dt]))
    X = [np.array([0.1, 0.2, 3.0])]
    for k in range(1, len(t)):
        X.append(Phi[0] @ X[-1] + Gp[0] @ (s.B @ U[k - 1]) + Gc[0] @ (s.B @ U[k]))
    X = np.array(X)
    obs = Observer(s, design.G, x0_default=design.x0_default(), input_hold='foh')
    e = X - obs.run(t, X[:, :2], U)
    PhiM = expm(design.error_matrix * dt)
    return e, e[1:] - e[:-1] @ PhiM.T


def test_discrete_error_is_phi_e_plus_third_order_residual():
    """e_k = Phi e_{k-1} + r_k with r_k = O(dt^3): y is interpolated linearly."""
    e1, r1 = _linear_plant_error(1e-3)
    e2, r2 = _linear_plant_error(5e-4)
    assert np.max(np.abs(r1)) < 1e-5 * np.linalg.norm(e1[0])
    ratio = np.max(np.abs(r1)) / np.max(np.abs(r2))
    assert 6.0 < ratio < 10.0  # halving dt divides the local residual by about 8
    assert np.all(np.diff(np.linalg.norm(e1, axis=1)) <= 1e-9)


def test_gain_change_keeps_the_estimate():
    m = make_observer_model(CTMS)
    o = ObserverDesign(m, gains=m.paper_gains).make_observer()
    t = np.arange(0, 0.05, 1e-3)
    Y = np.column_stack([np.sin(t), np.cos(t)])
    U = np.ones((len(t), 1))
    o.run(t[:25], Y[:25], U[:25])
    before = o.x.copy()
    o.set_gain(m.gain_matrix((500.0, 10.0)))
    assert np.array_equal(o.x, before)
    x_next = o.run(t[25:26], Y[25:26], U[25:26])[0]
    assert np.linalg.norm(x_next - before) < 0.01


def test_times_must_increase():
    m = make_observer_model(CTMS)
    o = Observer(m.system, m.gain_matrix(m.paper_gains))
    o.step(1.0, [0, 0], [0])
    with pytest.raises(ValueError, match='does not follow'):
        o.step(1.0, [0, 0], [0])


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 200_000_000), st.sampled_from(['paper', 'stiff']))
def test_property_grid_discretisation_equals_expm_at_any_dt(dt_ns, case):
    """Jittered live dts: R(k grid) exp(H d) by its Taylor series equals the exact expm."""
    from dcmotor_observer.model.observer import Discretisation, foh_rows
    m = make_observer_model(CTMS)
    gains = m.paper_gains if case == 'paper' else (4e5, 3e5)  # |H| large: the exact fallback
    obs = ObserverDesign(m, gains=gains).make_observer()
    disc = Discretisation(obs.M, 16)
    exact = foh_rows(obs.M, np.array([dt_ns * 1e-9]))[0]
    # expm itself is accurate to about eps ||M dt|| (scaling and squaring): the tolerance
    tol = 1e-14 * max(1.0, np.linalg.norm(obs.M, 2) * dt_ns * 1e-9) * np.abs(exact).max()
    P, pw = disc.poly_one(dt_ns)  # the live step's form: R(dt) = sum_j d^j P_j
    for R in (disc.rows(np.array([dt_ns]))[0], P if pw is None else np.tensordot(pw, P, 1)):
        assert np.allclose(R, exact, rtol=0, atol=tol)


def test_step_one_with_jittered_stamps_equals_the_batch():
    rng = np.random.default_rng(3)
    m = make_observer_model(CTMS)
    design = ObserverDesign(m, gains=m.paper_gains)
    t = np.cumsum(np.concatenate([[0.0], 1e-3 + rng.uniform(-2e-4, 2e-4, 400)]))
    Y = np.column_stack([np.sin(t), 0.5 + 0.1 * np.cos(3 * t)])
    U = np.column_stack([6.0 + np.sin(5 * t)])
    batch = design.make_observer().run(t, Y, U)
    o = design.make_observer()
    one = np.array([o.step_one(float(t[k]), Y[k].tolist(), U[k].tolist()) for k in range(len(t))])
    assert np.allclose(batch, one, rtol=1e-12, atol=1e-12)


def test_zero_order_hold_is_exact_for_inputs_held_between_samples():
    """A digital drive holds its voltage: with input_hold zoh the noise-free error is
    Phi e plus the O(dt^3) residual of interpolating y, where foh, which ramps the held
    input between samples, leaves an O(dt^2) residual at every switch."""
    m = make_observer_model(CTMS)
    design = ObserverDesign(m, gains=m.paper_gains)
    s = design.system
    dt = 1e-3
    t = np.arange(0, 0.3, dt)
    U = np.where((t // 0.05) % 2 == 0, 12.0, -12.0)[:, None]  # a square wave, held
    Phi, Gp, Gc = foh_matrices(s.A, np.array([dt]))
    X = [np.array([0.1, 0.2, 3.0])]
    for k in range(1, len(t)):  # the true plant: u_(k-1) held over [t_(k-1), t_k]
        X.append(Phi[0] @ X[-1] + (Gp[0] + Gc[0]) @ (s.B @ U[k - 1]))
    X = np.array(X)
    PhiM = expm(design.error_matrix * dt)
    res = {}
    for hold in ('zoh', 'foh'):
        obs = Observer(s, design.G, x0_default=design.x0_default(), input_hold=hold)
        e = X - obs.run(t, X[:, :2], U)
        res[hold] = np.max(np.abs(e[1:] - e[:-1] @ PhiM.T))
    assert res['zoh'] < res['foh'] / 100
    assert make_observer_model(CTMS).input_hold == 'zoh'
    assert make_observer_model(CTMS, 'current_fed').input_hold == 'foh'
