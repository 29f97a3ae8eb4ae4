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

"""identify: motor data and noise model from measured samples, and its bad-input cases."""

from dataclasses import replace
import math

import numpy as np
import pytest

from conftest import config_path
from dcmotor_observer.identify.fit import encoder_quantum, IdentificationError, identify, \
    median_gate
from dcmotor_observer.params.config import build, load_config
from dcmotor_observer.sim.simulation import run_plant


def _samples(name, seconds, seed=3, **changes):
    cfg = load_config(config_path(name), observer=False)
    if changes:
        cfg = build(dict(cfg.values, **{k.replace('__', '.'): v for k, v in changes.items()}),
                    observer=False)
    run = run_plant(cfg.scenario(sensors=replace(cfg.sensors, seed=seed)), seconds, 1e-3)
    s = {'t': run.t}
    for k in ('position', 'armature_current', 'armature_voltage', 'field_current'):
        if k in run.measured:
            s[k] = run.measured[k]
    return s, cfg.motor


def _close(e, true, rel):
    assert abs(e.value - true) <= rel * abs(true), (e, true)


def test_a_servo_with_friction_and_noisy_current_without_voltage():
    """The measured-servo case (one way only, as the recorded drives): K/J and the
    forward Coulomb friction come out within a few per cent (tolerances: 8 % and 12 %); the
    backward friction is not seen, said so, and set to the forward one; J follows from the
    seed's K."""
    s, m = _samples('small_servo.yaml', 16.0, simulator__load__amplitude=0.0)
    r = identify(s, m)
    e = r.estimates
    _close(e['K/J'], m.K / m.J, 0.08)
    _close(e['Fc+/J'], m.Fc_pos / m.J, 0.12)
    assert e['Fc-/J'].value == e['Fc+/J'].value
    assert any('hardly turned backward' in w for w in r.warnings), r.warnings
    _close(e['J'], m.J, 0.08)
    assert e['encoder quantum'].value == pytest.approx(2 * math.pi / 10000, rel=1e-6)
    assert 0.4 < e['current noise'].value < 0.6
    assert any('R and L: no voltage' in x for x in r.not_identified)
    assert r.parameters['observer.model'] == 'current_filtered'
    assert r.parameters['sensors.encoder_counts_per_rev'] == 10000
    assert 0.8 < r.quality['position_innovation_ratio_held_out'] < 1.3
    # the file it makes builds, contracts, and predicts a sensible error
    cfg = build(dict(load_config(config_path('small_servo.yaml')).values, **r.parameters))
    assert cfg.design.certificate().contracting and 0 < cfg.prediction.velocity_std < 1


def test_a_motor_with_voltage_gives_its_electrics_and_j():
    """CTMS with the voltage: R, L, the back-EMF constant and hence J, all within 1 %,
    but J (its back-EMF is 0.1 % of the voltage there: 15 %)."""
    s, m = _samples('ctms_pm_motor.yaml', 12.0)
    r = identify(s, replace(m, K=0.0, Laf=1.0, iw=1.0))  # the seed does not know K
    e = r.estimates
    _close(e['K/J'], m.K / m.J, 0.01)
    _close(e['Bv/J'], m.Bv / m.J, 0.01)
    _close(e['R'], m.Rt, 0.01)
    _close(e['L'], m.Lt, 0.01)
    _close(e['J'], m.J, 0.15)
    assert r.parameters['observer.model'] == 'full'
    assert r.quality['current_fit_held_out [%]'] > 95


def test_the_electrics_uncertainty_covers_the_error_and_a_bad_fit_is_reported():
    """CTMS: R i and K omega are nearly collinear (the current follows the speed), so K's
    std must carry R's: the errors lie within 3 std. A square wave that switches between
    samples (the drive does not hold what it reports over the period) fits a back-EMF of
    the wrong sign: reported, and J is then not taken from it."""
    s, m = _samples('ctms_pm_motor.yaml', 12.0)  # 0.5 Hz: switches on sample instants
    e = identify(s, replace(m, K=0.0, Laf=1.0, iw=1.0)).estimates
    for name, true in (('R', m.Rt), ('L', m.Lt), ('K (back-EMF)', m.K)):
        assert abs(e[name].value - true) <= 3 * e[name].std, (name, e[name], true)
    s, m = _samples('ctms_pm_motor.yaml', 12.0, simulator__voltage__frequency=0.3,
                    simulator__voltage__step_time=0.25)
    r = identify(s, m)
    assert r.estimates['K (back-EMF)'].value < 0 < r.estimates['K (back-EMF)'].std
    assert any('back-EMF constant fitted from the voltage' in w and 'not positive' in w
               for w in r.warnings), r.warnings
    assert math.isclose(r.estimates['J'].value, m.K / r.estimates['K/J'].value)


def test_a_series_motor_with_voltage():
    s, m = _samples('series_chiasson_mehta.yaml', 12.0, simulator__voltage__profile='square',
                    simulator__voltage__frequency=0.5, simulator__voltage__amplitude=10.0,
                    simulator__voltage__offset=25.0)
    e = identify(s, m).estimates
    _close(e['K/J'], m.Laf / m.J, 0.01)
    _close(e['J'], m.J, 0.02)
    _close(e['R'], m.R_total, 0.01)
    _close(e['L'], m.L_total, 0.01)


def test_bad_input_is_refused_with_the_reason_never_a_traceback():
    s, m = _samples('small_servo.yaml', 4.0)
    with pytest.raises(IdentificationError, match='too short'):
        identify({k: v[:500] for k, v in s.items()}, m)
    still = dict(s, position=np.full(len(s['t']), 1.25))
    with pytest.raises(IdentificationError, match='the position hardly changes'):
        identify(still, m)
    with pytest.raises(IdentificationError, match='the data has no armature_current'):
        identify({'t': s['t'], 'position': s['position']}, m)
    with pytest.raises(IdentificationError, match='--hold-out: 0.9 must be'):
        identify(s, m, hold_out=0.9)


def test_a_one_way_run_and_a_flat_current_are_reported():
    """Motion in one direction only: the other direction's friction is not identified."""
    s, m = _samples('small_servo.yaml', 8.0, simulator__velocity__profile='constant',
                    simulator__velocity__offset=20.0, simulator__load__amplitude=0.0)
    r = identify(s, m)
    assert any('hardly turned backward' in w for w in r.warnings)
    assert any('current hardly changes' in w or 'poorly excited' in w for w in r.warnings)


def test_encoder_quantum_from_positions_that_skip_counts():
    q = 2 * math.pi / 4096
    pos = np.cumsum(np.random.default_rng(0).integers(11, 14, 3000)) * q + 0.5
    got, quantised = encoder_quantum(pos)
    assert quantised and got == pytest.approx(q, rel=1e-9)
    assert not encoder_quantum(np.random.default_rng(1).normal(size=3000))[1]


def test_the_offline_gate_keeps_ramps_and_steps_and_removes_spikes():
    t = np.arange(2000) * 1e-3
    x = 50.0 * t + np.where(t > 1.0, 3.0, 0.0)  # a fast ramp and a step
    x_out, n = median_gate(x, 0.01)
    assert n == 0 and np.array_equal(x_out, x)
    x[700] += 1.0
    x_out, n = median_gate(x, 0.01)
    assert n == 1 and abs(x_out[700] - 50.0 * t[700]) < 0.1


def _hostile(s, case, rng):
    """Return the samples of ``s`` damaged as real recordings are."""
    s = {k: np.array(v, dtype=float) for k, v in s.items()}
    n = len(s['t'])
    if case == 'nan':  # 2 % of the currents, 5 % of the positions
        s['armature_current'][rng.random(n) < 0.02] = np.nan
        s['position'][rng.random(n) < 0.05] = np.nan
    elif case == 'lost':  # 10 % of the samples never arrived, and a 1 s silence
        keep = (rng.random(n) > 0.1) & ~((s['t'] > 5.0) & (s['t'] < 6.0))
        s = {k: v[keep] for k, v in s.items()}
    elif case == 'wrapped':
        s['position'] = (s['position'] + math.pi) % (2 * math.pi) - math.pi
    return s


@pytest.mark.parametrize('case', ['nan', 'lost', 'wrapped'])
def test_samples_a_recording_lost_are_held_out_of_the_fit_not_the_fit_out_of_the_data(case):
    """NaNs, lost samples, a silence, wrapped positions: the servo's K/J still comes out
    within 10 % of the truth, and the warnings say what was done."""
    s, m = _samples('small_servo.yaml', 12.0, simulator__load__amplitude=0.0)
    r = identify(_hostile(s, case, np.random.default_rng(5)), m)
    _close(r.estimates['K/J'], m.K / m.J, 0.10)
    said = {'nan': 'filled by interpolation', 'lost': 'longest stretch without one',
            'wrapped': 'the positions wrap at +-pi'}[case]
    assert any(said in w for w in r.warnings), r.warnings


def test_a_reversed_dead_or_jittering_current_is_refused_with_the_reason():
    s, m = _samples('small_servo.yaml', 6.0)
    with pytest.raises(IdentificationError, match='accelerates against its current'):
        identify(dict(s, armature_current=-s['armature_current']), m)
    with pytest.raises(IdentificationError, match='reads 0 A throughout while the motor moves'):
        identify(dict(s, armature_current=np.zeros_like(s['t'])), m)
    jitter = np.random.default_rng(2).uniform(-3e-3, 3e-3, len(s['t']))
    with pytest.raises(IdentificationError, match='of the stamps step back'):
        identify(dict(s, t=s['t'] + jitter), m)
    with pytest.raises(IdentificationError, match='every position sample is non-finite'):
        identify(dict(s, position=np.full_like(s['t'], np.nan)), m)


def test_a_long_recording_is_fitted_on_its_most_excited_stretch(monkeypatch):
    """identify's time grows with the samples it fits: of a recording longer than
    MAX_FIT_SECONDS, the stretch where the current varies most, and a warning says which."""
    import dcmotor_observer.identify.fit as ident
    monkeypatch.setattr(ident, 'MAX_FIT_SECONDS', 6.0)
    s, m = _samples('small_servo.yaml', 12.0, simulator__load__amplitude=0.0)
    quiet = s['t'] < 4.0  # the first third: a current that does not vary
    s['armature_current'] = np.where(quiet, np.mean(s['armature_current']),
                                     s['armature_current'])
    r = identify(s, m)
    said = [w for w in r.warnings if 'the fit uses the 6 s from t =' in w]
    assert said and r.quality['samples'] == 6000, r.warnings
    start = float(said[0].split('from t = ')[1].split(' s')[0])
    assert start >= 3.0, said  # not the quiet part
    _close(r.estimates['K/J'], m.K / m.J, 0.10)


@pytest.mark.parametrize('inertia,friction,viscous,seed', [
    (1.0, 1.0, 1.0, 3), (2.0, 1.0, 1.0, 4), (0.5, 1.0, 1.0, 5), (1.0, 2.0, 1.0, 6),
    (1.0, 0.5, 3.0, 7), (1.5, 1.5, 0.5, 9)])
def test_the_stated_uncertainties_cover_the_errors(inertia, friction, viscous, seed):
    """Six simulated servos (the shipped file's inertia, Coulomb and viscous friction
    scaled; its drive with the load torque the observer does not know; other noise
    seeds): each of K/J, Bv/J and Fc+/J is within 3 of its stated stds of the truth."""
    base = load_config(config_path('small_servo.yaml'), observer=False).values
    changes = {'motor__inertia': base['motor.inertia'] * inertia,
               'motor__viscous_friction': base['motor.viscous_friction'] * viscous}
    for name in ('coulomb_friction_positive', 'coulomb_friction_negative', 'static_friction'):
        changes[f'motor__{name}'] = base[f'motor.{name}'] * friction
    s, m = _samples('small_servo.yaml', 12.0, seed=seed, **changes)
    e = identify(s, m).estimates
    for name, true in (('K/J', m.K / m.J), ('Bv/J', m.Bv / m.J), ('Fc+/J', m.Fc_pos / m.J)):
        z = (e[name].value - true) / e[name].std
        assert abs(z) <= 3.0, (name, e[name], true, z)
