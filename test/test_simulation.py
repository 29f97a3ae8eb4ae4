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

"""Simulation: the paper's error-norm claims, and the realistic plant (friction, drives)."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import config_path
from dcmotor_observer.model.motors import make_plant
from dcmotor_observer.params.config import build, load_config
from dcmotor_observer.sim.profiles import Profile
from dcmotor_observer.sim.simulation import Drive, PlantSimulator, run_plant, Scenario, \
    SensorModel, simulate

CONFIGS = ['ctms_pm_motor.yaml', 'series_chiasson_mehta.yaml', 'field_modelica.yaml',
           'modelica_separately_excited.yaml', 'ctms_current_fed.yaml']


def _run(cfg, duration=2.0, sensors=SensorModel(), design=None, load=None, dt=1e-3):
    sc = cfg.scenario(sensors=sensors)
    if load is not None:
        sc = replace(sc, load=load)
    return simulate(design or cfg.design, sc, duration, dt, cfg.limits)


@pytest.mark.parametrize('name', CONFIGS)
def test_noise_free_error_norm_ratio_never_rises_above_one(name):
    cfg = load_config(config_path(name))
    r = _run(cfg)
    assert r.certificate.contracting
    assert r.error_norm_ratio[0] == pytest.approx(1.0)
    # the continuous error never grows; the sampled run may add the O(dt^3) hold residual
    assert np.max(r.error_norm_ratio) <= 1.0 + 1e-6
    assert r.error_norm_ratio[-1] < 0.1
    assert len(r.estimate.t) == len(r.t)


def test_error_bound_exp_mu_t_holds_in_simulation():
    cfg = load_config(config_path('ctms_pm_motor.yaml'))
    r = _run(cfg, duration=1.0)
    bound = np.exp(cfg.design.certificate().log_norm * r.estimate.t)
    assert np.all(r.error_norm_ratio <= bound * (1 + 1e-4) + 1e-6)


def test_quantised_encoder_measures_multiples_of_the_count():
    cfg = load_config(config_path('ctms_pm_motor.yaml'))
    r = _run(cfg, 0.5, SensorModel(4096, 0.0))
    q = 2 * np.pi / 4096
    counts = r.measured['position'] / q
    assert np.allclose(counts, np.round(counts))


def test_load_estimation_removes_the_velocity_bias_of_an_unknown_load():
    cfg = load_config(config_path('ctms_current_fed.yaml'))
    load = Profile('step', 0.0, 0.005, 1.0, 0.5)  # 5 mN*m from t = 0.5 s
    plain = _run(cfg, 2.0, load=load)
    from dcmotor_observer.model.tuning import max_rate_tune
    d = max_rate_tune(replace(cfg.design, norm='lyapunov', estimate_load=True), dt=1e-3)
    est = _run(cfg, 2.0, load=load, design=d)
    late = plain.estimate.t > 1.5
    bias_plain = np.mean(np.abs(plain.table()['omega_hat'] - plain.table()['omega'])[late])
    bias_est = np.mean(np.abs(est.table()['omega_hat'] - est.table()['omega'])[late])
    assert bias_est < bias_plain / 100
    assert est.estimate.physical['load_torque'][-1] == pytest.approx(0.005, rel=0.01)


def test_csv_has_the_documented_columns(tmp_path):
    cfg = load_config(config_path('series_chiasson_mehta.yaml'))
    r = _run(cfg, 0.1)
    path = tmp_path / 'sim.csv'
    r.write_csv(path)
    header = path.read_text().splitlines()[0].split(',')
    for col in ('t', 'omega', 'omega_hat', 'error_norm_ratio', 'log_current',
                'log_current_hat', 'measured_armature_current'):
        assert col in header
    data = np.loadtxt(path, delimiter=',', skiprows=1)
    assert data.shape == (len(r.estimate.t), len(header))


@pytest.mark.parametrize('name', CONFIGS[:4])
def test_rk4_stepping_of_the_live_simulator_agrees_with_lsoda(name):
    cfg = load_config(config_path(name))
    sc = cfg.scenario()
    args = (sc.plant, sc.x0, sc.inputs, sc.load)
    t = np.arange(1, 501) * 1e-3
    ref = PlantSimulator(*args).advance(t)
    sim = PlantSimulator(*args)
    rk = np.array([sim.step(tk) for tk in t])
    scale = np.max(np.abs(ref), axis=0) + 1e-9
    assert np.max(np.abs(rk - ref) / scale) < 1e-5


def _servo(**motor):
    cfg = load_config(config_path('small_servo.yaml'), observer=False)
    return cfg, replace(cfg.motor, **motor)


def test_coulomb_friction_decelerates_at_its_own_rate_and_stops_for_good():
    """Coasting with no current: omega' = -(Fc + Bv omega)/J until it stops; it stays."""
    cfg, p = _servo()
    sc = Scenario(make_plant(p), (0.0, 0.0, 20.0), {}, Profile(),
                  drive=Drive('current', Profile()))
    sim = PlantSimulator(sc.plant, sc.x0, sc.inputs, sc.load, drive=sc.drive)
    sim.control(0.0, None, 1e-3)
    w = [sim.step(k * 1e-3)[2] for k in range(1, 200)]
    stop = next(k for k, v in enumerate(w) if v == 0.0)
    # without viscous friction the stop time is 20 / (Fc/J) = 57 ms; viscous shortens it
    assert 0.050 < (stop + 1) * 1e-3 < 0.060
    assert all(v == 0.0 for v in w[stop:]) and sim.stuck


def test_stiction_holds_the_rotor_until_the_torque_exceeds_the_breakaway():
    cfg, p = _servo()
    for current, moves in ((0.9 * p.Fs / p.K, False), (1.2 * p.Fs / p.K, True)):
        sc = Scenario(make_plant(p), (0.0, 0.0, 0.0), {}, Profile(),
                      drive=Drive('current', Profile('constant', current)))
        sim = PlantSimulator(sc.plant, sc.x0, sc.inputs, sc.load, drive=sc.drive)
        sim.control(0.0, None, 1e-3)
        x = sim.step(0.05)
        assert (x[2] != 0.0) == moves and (x[0] != 0.0) == moves


def test_friction_differs_by_direction():
    """Coasting from +w and -w: the stronger forward friction stops it sooner."""
    cfg, p = _servo(Fc_pos=0.04, Fc_neg=0.02)
    stops = []
    for w0 in (10.0, -10.0):
        sim = PlantSimulator(make_plant(p), (0.0, 0.0, w0), {}, Profile(),
                             drive=Drive('current', Profile()))
        sim.control(0.0, None, 1e-3)
        k = 1
        while sim.step(k * 1e-4)[2] != 0.0:
            k += 1
        stops.append(k)
    assert stops[0] < stops[1]


def test_velocity_drive_follows_its_reference_and_publishes_no_voltage():
    cfg = load_config(config_path('small_servo.yaml'), observer=False)
    run = run_plant(cfg.scenario(), 3.0, 1e-3)
    assert 'armature_voltage' not in run.measured
    ref = cfg.profile('simulator.velocity')(run.t)
    moving = (np.abs(ref) > 20) & (run.t > 0.5)  # after the start from rest
    assert np.mean(np.abs(run.true['velocity'][moving] - ref[moving])) < 2.0
    i = run.true['armature_current']
    assert np.max(np.abs(i)) <= cfg['simulator.max_current'] + 1e-9
    assert 0.5 < np.sqrt(np.mean(i ** 2)) < 2.0  # about 1 A, as the measured servo


def test_current_outliers_come_at_their_rate_and_size():
    s = SensorModel(0, 0.1, 3, outlier_probability=0.01, outlier_std=3.0)
    rng = np.random.default_rng(s.seed)
    m = s.measure({'armature_current': np.zeros(200_000)}, rng)['armature_current']
    big = np.abs(m) > 1.0
    assert 0.006 < np.mean(big) < 0.011
    assert 0.09 < np.std(m[~big]) < 0.11


def test_a_series_motor_refuses_a_velocity_drive():
    cfg = build({'motor.type': 'series', 'motor.mutual_inductance': 0.1,
                 'simulator.drive': 'velocity'}, observer=False)
    with pytest.raises(ValueError, match="simulator.drive: 'velocity' needs motor.type "
                                         'armature'):
        run_plant(cfg.scenario(), 0.1, 1e-3)


def test_an_observer_that_needs_a_voltage_refuses_a_drive_without_one():
    cfg = build({'simulator.drive': 'current'})
    with pytest.raises(ValueError, match='needs armature_voltage, which the current drive '
                                         'does not publish'):
        simulate(cfg.design, cfg.scenario(), 0.1, 1e-3)


@pytest.mark.parametrize('duration,dt,message', [
    (1e6, 1e-3, 'more than'), (1.0, 1e-12, 'more than'), (1.0, 0.0, '--dt: 0.0 must be'),
    (1.0, 1e300, 'longer than the run'), (float('inf'), 1e-3, '--duration: inf must be')])
def test_absurd_run_lengths_are_refused_before_allocating(duration, dt, message):
    cfg = load_config(config_path('ctms_pm_motor.yaml'))
    with pytest.raises(ValueError, match=message):
        run_plant(cfg.scenario(), duration, dt)
