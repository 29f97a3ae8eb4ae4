"""Tuning: the automatic tuner against the closed-form optimum, and in the P-norm."""

from dataclasses import replace

import numpy as np
import pytest

from dcmotor_observer.motors import make_observer_model, MotorParameters
from dcmotor_observer.tuning import auto_tune, closed_form_gains, default_bandwidth, \
    paper_design

CTMS = MotorParameters('armature', Rt=1.0, Lt=0.5, J=0.01, Bv=0.1, K=0.01)
FIELD = MotorParameters('field', Rt=0.05, Lt=0.0015, Rw=100.0, Lw=1.0, Laf=0.6366, J=0.15,
                        Bv=0.004266)


def test_spectral_auto_tune_finds_the_least_gains_reaching_the_cap():
    """With (26), mu2 = max(-g11, a - g22, d): the best rate is -d, reached at g11 = -d,
    g22 = a - d; the tuner must find that within its 1 % tolerance."""
    d0 = paper_design(make_observer_model(CTMS))
    d = auto_tune(d0, dt=1e-3)
    k = CTMS.paper_coefficients()
    cap = -k['d']
    assert d.rate() == pytest.approx(cap, rel=0.011)
    g11, g22 = d.gains
    assert g11 == pytest.approx(0.99 * cap, rel=0.02)
    assert g22 == pytest.approx(k['a'] + 0.99 * cap, rel=0.02)
    assert d.certificate().contracting


def test_lyapunov_auto_tune_beats_the_spectral_cap_within_its_peak_bound():
    d0 = paper_design(make_observer_model(CTMS), norm='lyapunov', max_peak=10.0)
    d = auto_tune(d0, dt=1e-3)
    cert = d.certificate()
    assert cert.contracting
    assert cert.rate > 5 * -CTMS.paper_coefficients()['d']
    assert cert.peak_bound_weighted <= 10.0 + 1e-9
    # the bandwidth bound holds
    assert max(abs(complex(*e)) for e in cert.eigenvalues) <= default_bandwidth(1e-3) + 1e-6


def test_load_estimation_is_certified_in_the_lyapunov_norm_only():
    m = make_observer_model(CTMS)
    d = auto_tune(paper_design(m, norm='lyapunov', estimate_load=True), dt=1e-3)
    assert d.certificate().contracting and d.load_gain < 0
    spectral = replace(d, norm='spectral').certificate()
    assert not spectral.contracting
    assert 'certificate_norm: lyapunov' in spectral.reason


def test_closed_form_only_for_the_field_motor():
    assert len(closed_form_gains(make_observer_model(FIELD))) == 2
    with pytest.raises(ValueError, match='closed_form is Example 3'):
        closed_form_gains(make_observer_model(CTMS))


def test_impossible_bandwidth_is_reported():
    m = make_observer_model(CTMS)
    with pytest.raises(ValueError, match='no contracting gains within the bandwidth'):
        auto_tune(paper_design(m), dt=1e-3, max_bandwidth=0.5)
    assert np.isfinite(default_bandwidth(1e-3))
