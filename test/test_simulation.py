"""Simulation of each motor with its observer: the paper's error-norm claims."""

from dataclasses import replace

import numpy as np
import pytest

from conftest import config_path
from dcmotor_observer.config import load_config
from dcmotor_observer.profiles import Profile
from dcmotor_observer.simulation import SensorModel, simulate

CONFIGS = ['ctms_pm_motor.yaml', 'series_chiasson_mehta.yaml', 'field_modelica.yaml',
           'modelica_separately_excited.yaml', 'ctms_current_fed.yaml']


def _run(cfg, duration=2.0, sensors=SensorModel(), design=None, load=None, dt=1e-3):
    return simulate(design or cfg.design, cfg.plant(), cfg.plant_initial_state(),
                    cfg.plant_inputs(), load or cfg.profile('simulator.load'), duration, dt,
                    sensors, cfg.limits)


@pytest.mark.parametrize('name', CONFIGS)
def test_noise_free_error_norm_ratio_never_rises_above_one(name):
    cfg = load_config(config_path(name))
    r = _run(cfg)
    assert r.certificate.contracting
    assert r.error_norm_ratio[0] == pytest.approx(1.0)
    # the continuous error never grows; the sampled run may add the O(dt^3) FOH residual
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
    from dcmotor_observer.tuning import auto_tune
    d = auto_tune(replace(cfg.design, norm='lyapunov', estimate_load=True), dt=1e-3)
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
    from dcmotor_observer.simulation import PlantSimulator
    cfg = load_config(config_path(name))
    args = (cfg.plant(), cfg.plant_initial_state(), cfg.plant_inputs(),
            cfg.profile('simulator.load'))
    t = np.arange(1, 501) * 1e-3
    ref = PlantSimulator(*args).advance(t)
    sim = PlantSimulator(*args)
    rk = np.array([sim.step_rk4(tk) for tk in t])
    scale = np.max(np.abs(ref), axis=0) + 1e-9
    assert np.max(np.abs(rk - ref) / scale) < 1e-5
