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

"""The paper's motors: coordinate changes, error matrices (25)/(30)/(40), tuning conditions."""

import numpy as np
import pytest

from dcmotor_observer.model.contraction import certify, log_norm, symmetric_part
from dcmotor_observer.model.design import ObserverDesign
from dcmotor_observer.model.motors import field_closed_form, make_observer_model, make_plant, \
    MotorParameters

CTMS = MotorParameters('armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01)
SERIES = MotorParameters('series', Rt=7.2, Lt=0.917, J=7.046e-4, Bv=0.004, Laf=0.1236)
FIELD = MotorParameters('field', Rt=0.05, Lt=0.0015, Rw=100.0, Lw=1.0, Laf=0.6366, J=0.15,
                        Bv=0.004266)
SEPEX = MotorParameters('armature', Rt=0.05, Lt=0.0015, Rw=100.0, Lw=1.0, Laf=0.6366,
                        iw=1.0, J=0.15, Bv=0.004266)


def _random_state(p, rng):
    if p.kind == 'field':
        return np.array([rng.normal(), rng.normal(5, 2), rng.uniform(0.5, 2) *
                         rng.choice([-1, 1]), rng.normal(0, 50)])
    return np.array([rng.normal(), rng.uniform(0.2, 5) * rng.choice([-1, 1]),
                     rng.normal(0, 50)])


@pytest.mark.parametrize('p,model', [(CTMS, 'full'), (SERIES, 'full'), (FIELD, 'full'),
                                     (SEPEX, 'full'), (CTMS, 'current_fed'),
                                     (SERIES, 'current_fed'), (FIELD, 'current_fed')])
def test_coordinate_change_puts_the_plant_in_form_1(p, model):
    """ds/dt along the true plant equals A s + B u + g(Cs, u) + Z tau, for either sign of i."""
    plant = make_plant(p)
    m = make_observer_model(p, model)
    rng = np.random.default_rng(3)
    for _ in range(25):
        x = _random_state(p, rng)
        u = rng.normal(0, 50, size=len(plant.input_names))
        MZ = rng.normal(0, 0.1)
        xdot = plant.rhs(x, u, MZ)
        h = 1e-7
        sdot = (m.from_plant(x + h * xdot) - m.from_plant(x - h * xdot))[0] / (2 * h)
        sig = plant.signals(x[None], u[None])
        sig['load_torque'] = np.array([MZ])
        Y, U, tau = m.measurements(sig)
        s = m.from_plant(x)[0]
        assert np.allclose(m.system.C @ s, Y[0])
        assert np.allclose(m.system.rhs(s, U[0], tau[0]), sdot, rtol=1e-6, atol=1e-6)


def test_armature_error_matrix_is_25_and_Q_diagonal_with_26():
    m = make_observer_model(CTMS)
    k = CTMS.paper_coefficients()
    a, b, c, d = k['a'], k['b'], k['c'], k['d']
    G = np.arange(1.0, 7.0).reshape(3, 2)
    (g11, g12), (g21, g22), (g31, g32) = G
    expected = [[-g11, -g12, 1], [-g21, a - g22, b], [-g31, c - g32, d]]
    assert np.allclose(m.system.error_matrix(G), expected)
    M = m.system.error_matrix(m.gain_matrix((1000.0, 0.0)))
    assert np.allclose(symmetric_part(M), np.diag([-1000.0, a, d]))


def test_series_Q_row2_col1_is_minus_half_g12_plus_g21():
    """docs/derivations.md: the printed Q has a sign misprint; it is -(g12 + g21)/2."""
    m = make_observer_model(SERIES)
    G = np.array([[5.0, 2.0], [3.0, 7.0], [1.0, 4.0]])
    Q = symmetric_part(m.system.error_matrix(G))
    assert Q[1, 0] == pytest.approx(-(2.0 + 3.0) / 2)
    a2, c2 = SERIES.paper_coefficients()['a2'], SERIES.paper_coefficients()['c2']
    Q31 = symmetric_part(m.system.error_matrix(m.gain_matrix((200.0, 200.0))))
    assert np.allclose(Q31, np.diag([-200.0, -200.0, -c2]))
    assert a2 > 0


def test_field_error_matrix_40_and_Q_with_41():
    m = make_observer_model(FIELD)
    k = FIELD.paper_coefficients()
    a1, a2, b1, c2 = k['a1'], k['a2'], k['b1'], k['c2']
    G = np.array([[5.0, 2.0], [3.0, 7.0], [1.0, 4.0]])
    expected = [[b1 - a1 - 5, -2, -a2], [-3, -b1 - 7, 0], [-1, -4, -c2]]
    assert np.allclose(m.system.error_matrix(G), expected)
    Q = symmetric_part(m.system.error_matrix(m.gain_matrix((1000.0, 10.0))))
    assert np.allclose(Q, np.diag([b1 - a1 - 1000, -b1 - 10, -c2]))


def test_velocity_row_caps_the_certified_rate_at_minus_Bv_over_J():
    """docs/derivations.md: (A - GC)_33 = d for every G, so mu2 >= d."""
    rng = np.random.default_rng(4)
    for p in (CTMS, SERIES, FIELD):
        m = make_observer_model(p)
        d = m.system.A[2, 2]
        for _ in range(50):
            assert log_norm(m.system.error_matrix(rng.normal(0, 100, (3, 2)))) >= d - 1e-12


def _contracts(m, gains):
    return certify(m.system.error_matrix(m.gain_matrix(gains))).contracting


@pytest.mark.parametrize('eps', [1e-6, 1e-3])
def test_tuning_conditions_are_where_the_certificate_flips(eps):
    m = make_observer_model(CTMS)
    a = CTMS.paper_coefficients()['a']
    # Example 1: g11 > 0 and g22 > a
    assert _contracts(m, (eps, 0.0)) and not _contracts(m, (-eps, 0.0))
    assert _contracts(m, (1000.0, a + eps)) and not _contracts(m, (1000.0, a - eps))
    # Example 2: g11 > 0 and g22 > 0
    m = make_observer_model(SERIES)
    assert _contracts(m, (eps, 200.0)) and not _contracts(m, (-eps, 200.0))
    assert _contracts(m, (200.0, eps)) and not _contracts(m, (200.0, -eps))
    # Example 3: g11 > b1 - a1 and g22 > -b1
    m = make_observer_model(FIELD)
    k = FIELD.paper_coefficients()
    lo11, lo22 = k['b1'] - k['a1'], -k['b1']
    assert _contracts(m, (lo11 + eps, 0.0)) and not _contracts(m, (lo11 - eps, 0.0))
    assert _contracts(m, (1000.0, lo22 + eps)) and not _contracts(m, (1000.0, lo22 - eps))
    # current-fed: g1 > 0
    m = make_observer_model(CTMS, 'current_fed')
    assert _contracts(m, (eps,)) and not _contracts(m, (-eps,))


def test_failed_condition_is_named_in_the_reason():
    m = make_observer_model(CTMS)
    cert = ObserverDesign(m, gains=(-5.0, 0.0)).certificate()
    assert not cert.contracting
    assert 'g11 > 0 (off by 5)' in cert.reason


def test_example3_closed_form_double_real_root():
    g11, g22 = field_closed_form(FIELD)
    k = FIELD.paper_coefficients()
    m = make_observer_model(FIELD)
    lam = np.sort(np.linalg.eigvals(m.system.error_matrix(m.gain_matrix((g11, g22)))).real)
    root = -(k['c2'] + abs(k['a2']))
    assert lam == pytest.approx([root] * 3, rel=1e-5)
    # larger g11 splits it into two real roots, the slower towards -c2; smaller: complex
    ev = np.linalg.eigvals(m.system.error_matrix(m.gain_matrix((g11 * 1.5, g22))))
    assert np.allclose(ev.imag, 0) and max(ev.real) > root
    ev = np.linalg.eigvals(m.system.error_matrix(m.gain_matrix((g11 * 0.9, g22))))
    assert np.any(np.abs(ev.imag) > 1)
    # the paper's -72, -72, -100 pattern: g22 = 100 - b1
    _, g22 = field_closed_form(FIELD, lambda3=-100.0)
    assert g22 == pytest.approx(100.0 - k['b1'])


def test_observability_of_every_model():
    for p in (CTMS, SERIES, FIELD):
        for model in ('full', 'current_fed'):
            s = make_observer_model(p, model).system
            assert s.observability_rank() == s.n
            assert s.with_load_state().observability_rank() == s.n + 1


@pytest.mark.parametrize('kwargs,message', [
    (dict(kind='armature', Rt=-1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01),
     'motor.armature_resistance: -1.0 must be >= 0'),
    (dict(kind='armature', Rt=1.0, Lt=0.5, J=0.0, Bv=0.1, K=0.01),
     'motor.inertia: 0.0 must be > 0'),
    (dict(kind='armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1),
     'motor.torque_constant'),
    (dict(kind='dc', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1),
     "motor.type: 'dc' is not one of armature, series, field"),
    (dict(kind='field', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, Rw=1.0, Lw=0.0, Laf=0.1),
     'motor.field_inductance: 0.0 must be > 0'),
    (dict(kind='series', Rt=1.0, Lt=0.5, J=0.01, Bv=float('nan'), Laf=0.1),
     'motor.viscous_friction: nan must be a finite number'),
])
def test_bad_motor_parameters_name_field_value_and_rule(kwargs, message):
    with pytest.raises(ValueError) as e:
        MotorParameters(**kwargs)
    assert message in str(e.value)


def test_wrong_number_of_gains():
    with pytest.raises(ValueError, match=r'observer.gains: \[1.0\] has 1 values'):
        make_observer_model(CTMS).gain_matrix((1.0,))
