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

"""Tuning: max_rate against the closed-form optimum, auto (noise-aware) against the KF."""

from dataclasses import replace
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from conftest import config_path
from dcmotor_observer.model.motors import make_observer_model, MotorParameters
from dcmotor_observer.model.noise import inputs_for, predict, process_discretised
from dcmotor_observer.model.tuning import auto_tune, closed_form_gains, default_bandwidth, \
    max_rate_tune, paper_design
from dcmotor_observer.params.config import build, load_config
from dcmotor_observer.sim.simulation import ModelNoise, SensorModel

CTMS = MotorParameters('armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01)
FIELD = MotorParameters('field', Rt=0.05, Lt=0.0015, Rw=100.0, Lw=1.0, Laf=0.6366, J=0.15,
                        Bv=0.004266)
SERVO = MotorParameters('armature', Rt=1.2, Lt=1e-3, J=1e-4, Bv=6e-5, K=0.039)


def test_spectral_max_rate_finds_the_least_gains_reaching_the_cap():
    """With (26), mu2 = max(-g11, a - g22, d): the best rate is -d, reached at g11 = -d,
    g22 = a - d; the tuner must find that within its 1 % tolerance."""
    d0 = paper_design(make_observer_model(CTMS))
    d = max_rate_tune(d0, dt=1e-3)
    k = CTMS.paper_coefficients()
    cap = -k['d']
    assert d.rate() == pytest.approx(cap, rel=0.011)
    g11, g22 = d.gains
    assert g11 == pytest.approx(0.99 * cap, rel=0.02)
    assert g22 == pytest.approx(k['a'] + 0.99 * cap, rel=0.02)
    assert d.certificate().contracting


def test_lyapunov_max_rate_beats_the_spectral_cap_within_its_peak_bound():
    d0 = paper_design(make_observer_model(CTMS), norm='lyapunov', max_peak=10.0)
    d = max_rate_tune(d0, dt=1e-3)
    cert = d.certificate()
    assert cert.contracting
    assert cert.rate > 5 * -CTMS.paper_coefficients()['d']
    assert cert.peak_bound_weighted <= 10.0 + 1e-9
    assert max(abs(complex(*e)) for e in cert.eigenvalues) <= default_bandwidth(1e-3) + 1e-6


def test_load_estimation_is_certified_in_the_lyapunov_norm_only():
    m = make_observer_model(CTMS)
    d = max_rate_tune(paper_design(m, norm='lyapunov', estimate_load=True), dt=1e-3)
    assert d.certificate().contracting and d.load_gain < 0
    spectral = replace(d, norm='spectral').certificate()
    assert not spectral.contracting
    assert 'certificate_norm: lyapunov' in spectral.reason


def test_closed_form_only_for_the_field_motor():
    assert len(closed_form_gains(make_observer_model(FIELD))) == 2
    with pytest.raises(ValueError, match="'closed_form' is Example 3"):
        closed_form_gains(make_observer_model(CTMS))


def test_impossible_bandwidth_is_reported():
    m = make_observer_model(CTMS)
    with pytest.raises(ValueError, match='admits no contracting gains'):
        max_rate_tune(paper_design(m), dt=1e-3, max_bandwidth=0.5)
    assert np.isfinite(default_bandwidth(1e-3))


def _servo_design():
    m = make_observer_model(SERVO, 'current_filtered')
    d = paper_design(m, norm='lyapunov', estimate_load=True)
    sensors = SensorModel(10000, 0.45)
    noise = ModelNoise(torque_rate=0.02, current_rate=0.5)
    return d, inputs_for(d, sensors, noise)


def test_auto_is_certified_at_the_minimum_rate_and_beats_every_scaled_gain():
    d0, noise = _servo_design()
    d = auto_tune(d0, noise, 1e-3, min_rate=1.0)
    cert = d.certificate()
    assert cert.contracting and cert.rate >= 1.0
    assert cert.peak_bound_weighted <= 10.0 + 1e-9
    best = predict(d.system, d.G, 1e-3, noise, 1).velocity_std
    for scale in (0.5, 0.8, 1.25, 2.0):
        other = predict(d.system, d.G * scale, 1e-3, noise, 1).velocity_std
        assert best <= other * (1 + 1e-9)


def test_auto_comes_close_to_the_discrete_kalman_filter_of_the_same_noise():
    """The sampled continuous observer cannot be better than the discrete KF of the same
    model and noise; auto must come within 10 % of it."""
    d0, noise = _servo_design()
    d = auto_tune(d0, noise, 1e-3, min_rate=1.0)
    pred = predict(d.system, d.G, 1e-3, noise, 1).velocity_std
    s = d.system
    from scipy.linalg import expm
    Ad = expm(s.A * 1e-3)
    Qd = process_discretised(s.A, noise.process, 1e-3) + 1e-20 * np.eye(s.n)
    R = np.diag(np.asarray(noise.output_std) ** 2)
    P = solve_discrete_are(Ad.T, s.C.T, Qd, R)
    L = P @ s.C.T @ np.linalg.inv(s.C @ P @ s.C.T + R)
    kf = math.sqrt(((np.eye(s.n) - L @ s.C) @ P)[1, 1])
    assert kf <= pred <= 1.1 * kf


def test_auto_needs_the_lyapunov_norm_for_a_load_state():
    d0, noise = _servo_design()
    with pytest.raises(ValueError, match='auto with observer.estimate_load needs '
                                         'certificate_norm: lyapunov'):
        auto_tune(replace(d0, norm='spectral'), noise, 1e-3)


def test_an_unreachable_minimum_rate_is_a_clear_error():
    cfg = load_config(config_path('small_servo.yaml'))
    values = dict(cfg.values, **{'observer.min_rate': 5000.0})
    with pytest.raises(ValueError, match='observer.min_rate: 5000.0 cannot be certified: it '
                                         'is beyond'):
        build(values)


def test_more_current_noise_means_the_observer_trusts_the_current_less():
    """current_filtered: the velocity's gain on the torque measurement falls as its noise
    grows, and the predicted error rises towards that of position alone."""
    m = make_observer_model(SERVO, 'current_filtered')
    d0 = paper_design(m, norm='lyapunov', estimate_load=True)
    g, err = [], []
    for sigma in (0.05, 0.5, 5.0):
        noise = inputs_for(d0, SensorModel(10000, sigma), ModelNoise(0.02, 0.5))
        d = auto_tune(d0, noise, 1e-3)
        g.append(abs(d.G[1, 1]))
        err.append(predict(d.system, d.G, 1e-3, noise, 1).velocity_std)
    assert g[0] > g[1] >= g[2]
    assert err[0] < err[1] <= err[2]


@pytest.mark.parametrize('name', ['small_servo.yaml', 'series_chiasson_mehta.yaml'])
def test_the_gradient_of_the_prediction_is_exact(name):
    """noise.variance_gradient (reverse mode through the sampled prediction) against
    central differences of noise.predict, along random directions of G."""
    from dcmotor_observer.model.noise import variance_gradient
    cfg = load_config(config_path(name))
    if name.startswith('series'):  # a noise model with process noise and a current noise
        cfg = build(dict(cfg.values, **{'model_noise.torque_rate': 1e-3,
                                        'model_noise.torque_noise': 1e-3}))
    d = cfg.design
    noise = inputs_for(d, cfg.sensors, cfg.model_noise)
    dt, v = d.dt, d.model.velocity_index
    G = np.array(d.G, dtype=float)
    value, grad = variance_gradient(d.system, G, dt, noise, v)
    assert value == pytest.approx(predict(d.system, G, dt, noise, v).velocity_std ** 2,
                                  rel=1e-9)
    rng = np.random.default_rng(1)
    for _ in range(3):
        D = rng.standard_normal(G.shape) * np.abs(G)  # each entry on its own scale
        # the servo's G spans 1e-5 .. 3e7: the prediction itself is good to ~1e-10
        # relative, so smaller steps are noise; with a step of 1 % of each entry, central,
        # differences and gradient agree to 1e-4 .. 5e-4 (a wrong term is off by far more)
        h = 1e-2

        def var(s):
            return predict(d.system, G + s * D, dt, noise, v).velocity_std ** 2
        numeric = (var(h) - var(-h)) / (2 * h)
        assert float(np.sum(grad * D)) == pytest.approx(numeric, rel=2e-3, abs=1e-12 * value)


@pytest.mark.parametrize('change,says,never', [
    ({'sensors.current_noise_std': 0.0},
     "'auto' needs the noise of every measured output, and that of motor_accel (from a "
     'current) is 0: auto weighs each measurement by its noise; declare it '
     '(sensors.current_noise_std)',
     'singular'),
    ({'observer.max_peak': 1.5, 'observer.min_rate': 100.0},
     'no gain found contracts at 100 1/s in the lyapunov norm (max_peak 1.5); lower '
     'observer.min_rate or raise observer.max_peak', 'use certificate_norm: lyapunov'),
    ({'observer.min_rate': 1000.0}, 'the best certified rate found was', 'gain_matrix'),
    ({'observer.min_rate': 30.0, 'observer.sample_period': 0.01},
     'cannot be reached at this sample period', 'gain_matrix'),
])
def test_a_refusal_of_auto_names_the_cause_and_a_change_that_works(change, says, never):
    cfg = load_config(config_path('small_servo.yaml'))
    values = dict(cfg.values, **change)
    with pytest.raises(ValueError) as e:
        build(values)
    assert says in str(e.value) and never not in str(e.value), str(e.value)


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5),
       st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.sampled_from([1e-3, 2e-4, 5e-3]),
       st.sampled_from(['full', 'current_fed', 'current_filtered']))
def test_property_auto_keeps_every_eigenvalue_within_pi_over_dt(r, lt, k, j, b, dt, model):
    """Random armature motors (the CTMS file's values, each scaled by 10^-1.5..10^1.5),
    sample periods and models: auto's gains put every eigenvalue of A - GC within pi/dt
    (docs/tuning.md), or it refuses with a reason naming the parameter."""
    cfg = load_config(config_path('ctms_pm_motor.yaml'))
    v = dict(cfg.values)
    for name, e in (('motor.armature_resistance', r), ('motor.armature_inductance', lt),
                    ('motor.torque_constant', k), ('motor.inertia', j),
                    ('motor.viscous_friction', b)):
        v[name] = v[name] * 10.0 ** e
    v.update({'observer.tuning': 'auto', 'observer.model': model,
              'observer.certificate_norm': 'lyapunov', 'observer.sample_period': dt,
              'observer.gains': [], 'observer.gain_matrix': []})
    try:
        design = build(v, strict=False).design
    except ValueError as e:
        assert 'observer.' in str(e) or 'motor.' in str(e) or 'sensors.' in str(e), str(e)
        return
    peak = float(np.max(np.abs(np.linalg.eigvals(design.error_matrix))))
    assert peak <= math.pi / dt * (1 + 1e-9), (peak * dt / math.pi, model, dt)
