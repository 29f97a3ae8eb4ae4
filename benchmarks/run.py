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

"""Benchmarks: accuracy and speed against what users would use instead; writes BENCHMARKS.md.

    python benchmarks/run.py [--quick] [--no-live] [--no-joints] [--no-replay-speed]
                             [--out BENCHMARKS.md] [--json OUT]

--quick (CI) uses short runs: it proves the scripts work, its numbers are not the ones to
quote. The live-node part is benchmarks/live.py (three processes per run; it needs rclpy;
--no-live skips it), then benchmarks/joints.py (six joints in one node against one joint
and six nodes; rclpy) and benchmarks/replay_speed.py (a 600 s bag), each alone. Speed is
reported as ratios measured side by side (machines are noisy).

Accuracy. Every scenario is a *tuning run* and a separate *test run* of the same motor,
sampled every 1 ms: the tuning run has another noise seed and another reference or
voltage profile (of the same kind), and its load step comes at another time. Scores are
the velocity RMSE and max |error| [rad/s] of the test run after t = 0.5 s.

  package     what a user runs: ``identify`` on the tuning run's measured samples only
              (position, current, and the voltage where the drive reports it; no truth),
              its parameters overlaid on the config's values as ``identify_bag`` does,
              ``build`` (tuning auto), and the Estimator on the test run. Reported beside
              it: its noise-predicted velocity std and the peak of ||T e(t)|| / ||T e(0)||
              in its certificate's norm (T from the certificate; e from the true states
              in its coordinates, the true load state being the torque per inertia its
              model lacks: load, Coulomb friction and the identified parameters' error)
  paper       reference: the paper's gains (observer.tuning: paper) on the true motor
  fd          backward finite difference of the encoder
  fd+lowpass  fd through a first-order low-pass; cutoff [Hz] on a log grid
  ca-kf       constant-acceleration Kalman filter on the position only; jerk intensity q
              on a log grid; measurement noise quantum^2 / 12
  motor-kf    Kalman filter on the true motor's model with a load state: the current as
              the input (no voltage: the servo), or the package's ``full`` form (voltage
              as input, position and current measured; the field motor's sensorless form);
              velocity and load noise intensities on a 2-D log grid
  motor-kf (identified)  the same filter on the motor data identify gave the package: what
              a user without the true motor data would run (the motor-kf above is a bound)

The peers (fd+lowpass, ca-kf, both motor-kf) are tuned on the tuning run against its truth,
the most generous tuning they can get; a grid is extended while its pick is on an end,
and the script exits non-zero if a pick is still on an end (benchmarks/peers.py).
Diagnostics, to tell what limits the package: the same pipeline with the true motor
parameters in place of the identified ones; with its model-noise intensities tuned on
the tuning run's truth as the peers are (full mode only); and a discrete steady-state
Kalman filter on the package's own identified model and noise (the sampled continuous
observer and its certificate against an unconstrained discrete filter with the same
information). --only and --no-speed are for development (the report is then partial).
"""

import argparse
from dataclasses import dataclass, replace
import datetime
import json
import math
import os
import platform
import sys
import tempfile
import time
from typing import Dict, List, Optional


HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
from dcmotor_observer.entry import bound_threads  # noqa: E402 (before numpy loads)
bound_threads()

import numpy as np  # noqa: E402, I100
import peers  # noqa: E402
from scipy.linalg import expm  # noqa: E402

from dcmotor_observer.commands.identify_bag import seed_values  # noqa: E402
from dcmotor_observer.estimation.checks import OutlierGate  # noqa: E402
from dcmotor_observer.estimation.estimator import Estimator  # noqa: E402
from dcmotor_observer.identify.fit import identify  # noqa: E402
from dcmotor_observer.model.motors import make_observer_model  # noqa: E402
from dcmotor_observer.model.noise import inputs_for  # noqa: E402
from dcmotor_observer.model.observer import Observer  # noqa: E402
from dcmotor_observer.params.config import build, load_config  # noqa: E402
from dcmotor_observer.sim.simulation import run_plant  # noqa: E402

DT = 1e-3  # [s]
SETTLE = 0.5  # [s]: errors before this are the initial transient, not scored
IDENTIFY_SIGNALS = ('position', 'armature_current', 'armature_voltage', 'field_current')
DROPPED = ('observer.gains', 'observer.gain_matrix', 'observer.velocity_gain',
           'observer.load_gain')  # identify_bag drops them: the tuning sets the gains
PEERS = ('fd', 'fd+lowpass', 'ca-kf', 'ca-kf (likelihood)', 'motor-kf',
         'motor-kf (identified)')
# the peers a user with a real motor can run: everything but a filter given the true motor
SAME_INFORMATION = ('fd', 'fd+lowpass', 'ca-kf', 'ca-kf (likelihood)', 'motor-kf (identified)')
METHODS = ('package', 'paper') + PEERS


@dataclass(frozen=True)
class Scenario:
    """One benchmark scenario: a config file and the changes of its two runs.

    test, tune: simulator.* parameter changes of the test and the tuning run;
    sensorless: the observer gets no encoder (the tuning run's position still goes to
    identify, as on a commissioning run with an encoder).
    """

    name: str
    config: str
    test: Dict[str, object]
    tune: Dict[str, object]
    sensorless: bool = False


def scenarios(duration: float) -> List[Scenario]:
    """Return the scenarios for runs of ``duration`` [s] (load steps within the run)."""
    late = min(6.0, 0.6 * duration)  # the tuning runs' load steps [s]

    def step(amplitude, at):
        return {'simulator.load.profile': 'step', 'simulator.load.amplitude': amplitude,
                'simulator.load.offset': 0.0, 'simulator.load.step_time': at}
    ctms_tune = {'simulator.seed': 2, 'simulator.voltage.amplitude': 10.0,
                 'simulator.voltage.frequency': 0.3, 'simulator.voltage.step_time': 0.25}
    servo_tune = {'simulator.seed': 2, 'simulator.velocity.offset': 120.0,
                  'simulator.velocity.amplitude': 80.0, 'simulator.velocity.frequency': 0.3,
                  'simulator.load.step_time': late}
    return [
        Scenario('servo (small_servo.yaml as shipped)', 'small_servo.yaml',
                 {'simulator.seed': 1}, servo_tune),
        Scenario('servo, cross-condition (identified turning forward, tested backward, '
                 'another speed and load)', 'small_servo.yaml',
                 {'simulator.seed': 3, 'simulator.velocity.offset': -100.0,
                  'simulator.velocity.amplitude': 60.0, 'simulator.velocity.frequency': 0.35,
                  'simulator.load.amplitude': -0.01,
                  'simulator.load.step_time': min(6.0, 0.3 * duration)}, servo_tune),
        Scenario('CTMS, nominal', 'ctms_pm_motor.yaml', {'simulator.seed': 1}, ctms_tune),
        Scenario('CTMS, load step 5 mN*m', 'ctms_pm_motor.yaml',
                 {'simulator.seed': 1, **step(0.005, 1.0)}, {**ctms_tune, **step(0.005, late)}),
        Scenario('series, load step 20 mN*m', 'series_chiasson_mehta.yaml',
                 {'simulator.seed': 1, **step(0.02, min(3.0, 0.5 * duration))},
                 {'simulator.seed': 2, 'simulator.voltage.offset': 15.0,
                  'simulator.voltage.amplitude': 25.0, 'simulator.voltage.step_time': 1.5,
                  **step(0.02, late)}),
        Scenario('field, sensorless', 'field_modelica.yaml', {'simulator.seed': 1},
                 {'simulator.seed': 2, 'simulator.field_voltage.amplitude': 15.0,
                  'simulator.field_voltage.frequency': 0.3}, sensorless=True),
    ]


# --------------------------------------------------------------------------- metrics


def _metrics(run, w_hat) -> dict:
    """Return the RMSE and max |error| [rad/s] after SETTLE (skipped samples left out)."""
    late = run.t > SETTLE
    e = (np.asarray(w_hat) - run.true['velocity'])[late]
    ok = np.isfinite(e)
    if not ok.any():
        return {'rmse': math.nan, 'max': math.nan, 'skipped': int(len(e))}
    return {'rmse': float(np.sqrt(np.mean(e[ok] ** 2))), 'max': float(np.max(np.abs(e[ok]))),
            'skipped': int(np.sum(~ok))}


def _true_acceleration(motor, run) -> np.ndarray:
    """Return the true omega' [rad/s^2] of the plant at the samples (friction included)."""
    X = run.X
    w = X[:, -1]
    torque = motor.torque(X[:, 1], X[:, 2] if motor.kind == 'field' else None)
    friction = np.where(w > 0, motor.Fc_pos, np.where(w < 0, -motor.Fc_neg, 0.0))
    a = (torque - motor.Bv * w - run.true['load_torque'] - friction) / motor.J
    if motor.has_coulomb_friction:
        a[w == 0.0] = 0.0  # the simulator holds a stuck rotor at exactly 0
    return a


def true_states(design, run, motor) -> np.ndarray:
    """Return the true states in the design's coordinates (N x n).

    The load state's truth is the torque per inertia the design's model lacks: from
    omega' = f(s, u) + Z_v tau of its model (f: the velocity row of A s + B u + g(C s, u)),
    tau = (omega'_true - f(s_true, u_true)) / Z_v, which holds the load, the Coulomb
    friction and the error of the model's parameters.
    """
    model = design.model
    S = model.from_plant(run.X)
    if not design.estimate_load:
        return S
    sys0 = model.system
    _, U, _ = model.measurements({k: run.true[k] for k in model.signals})
    Y = S @ sys0.C.T
    v = model.velocity_index
    f = S @ sys0.A[v] + U @ sys0.B[v] + sys0.g(Y, U)[:, v]
    tau = (_true_acceleration(motor, run) - f) / sys0.Z[v, 0]
    return np.column_stack([S, tau])


def _peak(design, S_hat, S) -> float:
    """Return max ||T e(t)|| / ||T e(0)|| in the design's certificate norm."""
    T = np.asarray(design.certificate().transform, dtype=float)
    err = np.linalg.norm((S - S_hat) @ T.T, axis=1)
    return float(np.max(err) / err[0]) if err[0] > 0 else math.nan


# --------------------------------------------------------------------------- the package


def _estimate(cfg, run, motor) -> dict:
    """Run the Estimator of a built config on a run; return its scores."""
    d = cfg.design
    sig = {k: run.measured[k] for k in d.model.signals}
    est = Estimator(d, cfg.limits, cfg.monitor, cfg.sensors.current_noise_std).process(
        {'t': run.stamps, **sig})
    w = np.full(len(run.t), np.nan)
    w[est.index] = est.physical['velocity']
    out = _metrics(run, w)
    S = true_states(d, run, motor)[est.index]
    out['peak'] = _peak(d, est.states, S)
    out['predicted_std'] = float(cfg.prediction.velocity_std)
    out['certificate'] = d.certificate().reason
    return out


def identified_values(base, run) -> tuple:
    """Return (values, identification): identify on a run's measured samples, overlaid.

    As ``identify_bag``: the seed's values that differ from the defaults, without the
    gains, overlaid with what identify found (it sets tuning auto).
    """
    samples = {k: run.measured[k] for k in IDENTIFY_SIGNALS if k in run.measured}
    samples['t'] = run.stamps  # what the driver stamped (identify finds out if they jitter)
    result = identify(samples, base.motor, structure='auto')
    values = seed_values(base)
    for k in DROPPED:
        values.pop(k, None)
    values.update(result.parameters)
    return values, result


def _true_motor_values(values, base) -> dict:
    """Return identified values with every motor.* parameter set back to the true one."""
    out = {k: v for k, v in values.items() if not k.startswith('motor.')}
    out.update({k: v for k, v in base.values.items() if k.startswith('motor.')})
    return out


def noise_tuned_on_truth(values: dict, base, tune, test) -> dict:
    """Return the package's scores with its model-noise intensities tuned on the truth.

    A diagnostic: identify's values with model_noise.torque_rate (and current_rate, for
    current_filtered) scaled by factors picked on the tuning run against its truth, as
    the peers are; tells the noise model identify fits from the structure it fits it in.
    """
    names = ['model_noise.torque_rate']
    if values.get('observer.model') == 'current_filtered' and \
            values.get('model_noise.current_rate', 0.0) > 0:
        names.append('model_noise.current_rate')

    def configured(*scales):
        v = dict(values)
        for name, f in zip(names, scales):
            v[name] = values[name] * f
        return build(v)

    def score(*scales):
        return _estimate(configured(*scales), tune, base.motor)['rmse']

    try:
        pick = peers.grid_search(score, [peers.LogGrid(n.split('.')[1] + ' scale', 0.1, 10.0, 2)
                                         for n in names], max_extensions=2, extend_by=2)
    except peers.EdgeError as e:
        return {'rmse': math.nan, 'max': math.nan, 'failed': f'not tuned: {e}'}
    out = _estimate(configured(*pick.values.values()), test, base.motor)
    out['scales'] = pick.values
    return out


def _paper_values(base) -> dict:
    return dict(base.values, **{'observer.tuning': 'paper', 'observer.estimate_load': False,
                                'observer.gains': [], 'observer.gain_matrix': []})


def _gated(cfg, run) -> Dict[str, np.ndarray]:
    """Return the design's measured signals of a run, currents through the package's gate."""
    d = cfg.design
    sig = {k: np.array(run.measured[k], dtype=float) for k in d.model.signals}
    gate = OutlierGate([k for k in sig if k.endswith('current')],
                       cfg.limits.current_outlier_threshold, cfg.sensors.current_noise_std)
    if gate.signals:
        gate.screen_run(sig, True)
    return sig


def injection_noise(system, Y: np.ndarray, U: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Return the process-noise intensity (n x n) that output noise makes through g(y, u).

    The output-injection form evaluates g at the measured outputs, so their noise (per
    sample covariance R, diagonal) enters the dynamics as dg/dy v: intensity
    mean_k (dg/dy R dg/dy^T) dt, dg/dy by differences at the run's samples. Zero when g
    does not depend on y.
    """
    n = system.n
    g0 = system.g(Y, U)
    Q = np.zeros((n, n))
    for j in range(system.m):
        h = 1e-6 * max(float(np.sqrt(np.mean(Y[:, j] ** 2))), 1e-6)
        Yh = Y.copy()
        Yh[:, j] += h
        D = (system.g(Yh, U) - g0) / h
        D = D[np.all(np.isfinite(D), axis=1)]
        if len(D):
            Q += R[j, j] * (D.T @ D) / len(D) * DT
    return 0.5 * (Q + Q.T)


def kf_on_package_model(cfg, run) -> np.ndarray:
    """Return the velocity of a discrete KF on the package's own model and noise model.

    The design's system (identified motor, load state), its noise inputs (sensors and
    model noise as identified; input noise std s per sample as intensity s^2 dt; output
    noise through g, :func:`injection_noise`), the injection g(y, u) a known input, the
    currents through the package's outlier gate.
    """
    d = cfg.design
    s = d.system
    noise = inputs_for(d, cfg.sensors, cfg.model_noise)
    E = noise.input_effect
    R = np.diag(np.maximum(np.asarray(noise.output_std, dtype=float) ** 2, 1e-30))
    Y, U, _ = d.model.measurements(_gated(cfg, run))
    Qc = noise.process + E @ E.T * DT + injection_noise(s, Y, U, R)
    Ueff = np.hstack([U, s.g(Y, U)])
    A = np.asarray(s.A)
    Ad, Bd, Qd = peers.discretise(A, np.hstack([s.B, np.eye(s.n)]), Qc, DT)
    L = peers.kalman_gain(Ad, s.C, Qd, R)
    X = peers.kalman_run(Ad, Bd, s.C, L, Y, Ueff, np.linalg.pinv(s.C) @ Y[0])
    return X[:, d.model.velocity_index]


# --------------------------------------------------------------------------- the peers


def motor_kf_model(motor, sensors, run, voltage: bool):
    """Return (observer model, peers.LinearModel) of the motor-kf on the true motor.

    With a voltage (and for the field motor) the package's ``full`` form, else the
    current as the input (``current_fed``), with a load state; the injection g(y, u)
    and the inputs are known inputs. Measurement noise: the encoder's quantum^2 / 12 and
    the current noise mapped into the form's coordinates at the run's measured currents;
    besides the two tuned intensities, the output noise that enters through g
    (:func:`injection_noise`) is process noise.
    """
    om = make_observer_model(motor, 'full' if voltage or motor.kind == 'field'
                             else 'current_fed')
    s = om.system.with_load_state()
    var_i = sensors.current_noise_std ** 2
    m = run.measured
    r = []
    for name in s.output_names:
        if name == 'position':
            r.append(sensors.quantum() ** 2 / 12.0)
        elif name == 'log_current':  # ln|i|: noise sigma / |i|
            r.append(var_i * float(np.mean(1.0 / np.maximum(m['armature_current'] ** 2,
                                                            1e-6))))
        elif name == 'current_ratio':  # it / iw
            it, iw = m['armature_current'], m['field_current']
            r.append(var_i * float(np.mean((1.0 + (it / iw) ** 2) / iw ** 2)))
        else:
            r.append(var_i)
    R = np.diag(np.maximum(r, 1e-30))
    Y, U, _ = om.measurements({k: m[k] for k in om.signals})
    lm = peers.LinearModel(A=np.asarray(s.A), B=np.hstack([s.B, np.eye(s.n)]),
                           C=np.asarray(s.C), R=R, velocity=om.velocity_index, load=s.n - 1,
                           Qc_floor=injection_noise(s, Y, U, R))
    return om, lm


def _motor_kf_velocity(om, lm, run, q_velocity, q_load):
    s = om.system.with_load_state()
    Y, U, _ = om.measurements({k: run.measured[k] for k in om.signals})
    X = lm.filter(run.t, Y, np.hstack([U, s.g(Y, U)]), q_velocity, q_load)
    return X[:, om.velocity_index]


def _pick_record(pick: peers.Pick, unit: Dict[str, str]) -> dict:
    return {name: {'value': v, 'lo': g.values()[0], 'hi': g.values()[-1],
                   'points': len(g.values()), 'unit': unit.get(name, ''),
                   'flat': pick.flat.get(name, '')}
            for (name, v), g in zip(pick.values.items(), pick.grids)}


def run_peers(scn: Scenario, base, tune, test, identified=None) -> tuple:
    """Tune the peers on the tuning run (against its truth) and score them on the test run.

    identified: the Config built from identify's values (the package's own motor data);
    then the motor-kf also runs on it, as 'motor-kf (identified)'.
    """
    res, picks = {}, {}

    def score(f):
        return lambda *p: _metrics(tune, f(tune, *p))['rmse']

    if not scn.sensorless:
        q = base.sensors.quantum()
        res['fd'] = _metrics(test, peers.finite_difference(test.t, test.measured['position']))

        def lp(run, fc):
            return peers.lowpass(peers.finite_difference(run.t, run.measured['position']),
                                 DT, fc)

        p = peers.grid_search(score(lp), [peers.LogGrid('cutoff', 1.0, 300.0, 4)])
        res['fd+lowpass'] = {**_metrics(test, lp(test, *p.values.values())),
                             'tuning_rmse': p.score}
        picks['fd+lowpass'] = _pick_record(p, {'cutoff': 'Hz'})

        def ca(run, qj):
            return peers.constant_acceleration_kf(run.t, run.measured['position'], q, qj)

        p = peers.grid_search(score(ca), [peers.LogGrid('q', 1e2, 1e10, 4)])
        res['ca-kf'] = {**_metrics(test, ca(test, *p.values.values())), 'tuning_rmse': p.score}
        picks['ca-kf'] = _pick_record(p, {'q': 'rad^2/s^5'})

        def ca_nll(qj, r):
            return peers.constant_acceleration_nll(tune.t, tune.measured['position'], qj, r)

        coarse = peers.grid_search(ca_nll, [peers.LogGrid('q', 1e2, 1e10, 1),
                                            peers.LogGrid('r', q * q / 1200, q * q / 1.2, 1)])
        qc, rc = coarse.values['q'], coarse.values['r']
        fine = peers.grid_search(ca_nll, [peers.LogGrid('q', qc / 10, qc * 10, 4),
                                          peers.LogGrid('r', rc / 10, rc * 10, 4)])
        qf, rf = fine.values['q'], fine.values['r']

        def ca_r(run, qj=qf, r=rf):
            return peers.constant_acceleration_kf(run.t, run.measured['position'],
                                                  math.sqrt(12.0 * r), qj)
        res['ca-kf (likelihood)'] = {**_metrics(test, ca_r(test)),
                                     'tuning_rmse': _metrics(tune, ca_r(tune))['rmse']}
        picks['ca-kf (likelihood)'] = _pick_record(fine, {'q': 'rad^2/s^5', 'r': 'rad^2'})
    voltage = 'armature_voltage' in tune.measured
    sources = [('motor-kf', base)]
    if identified is not None:
        sources.append(('motor-kf (identified)', identified))
    for name, cfg in sources:
        om, lm = motor_kf_model(cfg.motor, cfg.sensors, tune, voltage)

        def mk(run, qw, ql, om=om, lm=lm):
            return _motor_kf_velocity(om, lm, run, qw, ql)

        coarse = peers.grid_search(score(mk), [peers.LogGrid('q_velocity', 1e-5, 1e5, 1),
                                               peers.LogGrid('q_load', 1e-2, 1e10, 1)])
        qw, ql = coarse.values['q_velocity'], coarse.values['q_load']
        fine = peers.grid_search(score(mk), [peers.LogGrid('q_velocity', qw / 10, qw * 10, 4),
                                             peers.LogGrid('q_load', ql / 10, ql * 10, 4)])
        res[name] = {**_metrics(test, mk(test, *fine.values.values())),
                     'tuning_rmse': fine.score, 'model': om.name}
        picks[name] = _pick_record(fine, {'q_velocity': 'rad^2/s^3', 'q_load': 'rad^2/s^5'})
        picks[name]['coarse'] = _pick_record(coarse, {})
    return res, picks


# --------------------------------------------------------------------------- the table


def _identified_summary(result, motor) -> dict:
    e = result.estimates
    true = {'K/J': (motor.torque_constant if motor.kind == 'armature' else motor.Laf) / motor.J,
            'Bv/J': motor.Bv / motor.J, 'J': motor.J}
    out = {}
    for k, v in true.items():
        if k in e:
            out[k] = {'value': e[k].value, 'true': v,
                      'error_pct': 100.0 * (e[k].value - v) / v if v else math.nan}
    out['current noise'] = {'value': e['current noise'].value}
    return out


def _limits(row: dict) -> str:
    """Return what the diagnostics say limits the package in a scenario (RMSE ratios)."""
    r = row['results']
    if 'failed' in r['package']:
        return 'the package failed: ' + r['package']['failed']
    pkg = r['package']['rmse']
    best = r[row['best_peer']]['rmse']
    d = row['diagnostics']

    def rmse(name):
        return d.get(name, {}).get('rmse', math.nan)

    notes = []
    if rmse('package, true motor') < 0.9 * pkg:
        notes.append("the identified parameters' error (with the true motor parameters: "
                     f'{rmse("package, true motor"):.3g})')
    if rmse('package, noise tuned on truth') < 0.9 * pkg:
        notes.append('the noise model identify fits (with its intensities tuned on the truth, '
                     f'as the peers are: {rmse("package, noise tuned on truth"):.3g})')
    if rmse('discrete KF, package model') < 0.9 * pkg:
        notes.append('the sampled continuous observer under its certificate (a discrete KF '
                     f'on the same identified model and noise: '
                     f'{rmse("discrete KF, package model"):.3g})')
    pred = r['package']['predicted_std']
    if pkg > 1.3 * pred:
        notes.append(f'the noise model misses the run: the RMSE is {pkg / pred:.2g} x the '
                     'noise-predicted std')
    variants = (pkg, rmse('package, true motor'), rmse('package, noise tuned on truth'))
    reach = min(x for x in variants if math.isfinite(x))
    if reach > best:
        notes.append(f'the model structure: none of the variants above reaches the peer '
                     f'(best {reach:.3g}), which {_peer_edge(row["best_peer"])}')
    return '; '.join(notes)


def _peer_edge(peer: str) -> str:
    return {'motor-kf': 'has the true motor data and no identification',
            'motor-kf (identified)': 'is a Kalman filter on the same identified motor, its '
                                     'noise intensities tuned on the truth',
            'ca-kf': 'uses the position only (the package also weighs the noisy current)',
            'fd+lowpass': 'uses the position only',
            'fd': 'uses the position only'}.get(peer, '')


def accuracy(quick: bool, only: Optional[str] = None) -> list:
    """Return the accuracy rows, one per scenario (``only``: those whose name has it)."""
    duration = 4.0 if quick else 20.0
    rows = []
    for scn in scenarios(duration):
        if only and only not in scn.name:
            continue
        t0 = time.perf_counter()
        base = load_config(os.path.join(ROOT, 'config', scn.config))
        runs = {}
        for which, changes in (('test', scn.test), ('tune', scn.tune)):
            cfg_run = build(dict(base.values, **changes), observer=False)
            runs[which] = run_plant(cfg_run.scenario(), duration, DT)
        test, tune = runs['test'], runs['tune']
        res, diag = {}, {}
        result = cfg = None
        try:
            values, result = identified_values(base, tune)
            cfg = build(values)
            res['package'] = _estimate(cfg, test, base.motor)
            res['package']['model'] = cfg.design.model.name
            diag['package, true motor'] = _estimate(build(_true_motor_values(values, base)),
                                                    test, base.motor)
            diag['discrete KF, package model'] = _metrics(test, kf_on_package_model(cfg, test))
            if not quick:
                diag['package, noise tuned on truth'] = noise_tuned_on_truth(values, base, tune,
                                                                             test)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
            # a failure of the package is a result (reported), not a crash of the benchmark
            res['package'] = {'rmse': math.nan, 'max': math.nan, 'predicted_std': math.nan,
                              'peak': math.nan, 'model': '-',
                              'failed': f'{type(e).__name__}: {e}'}
            print(f'  accuracy: {scn.name}: the package failed: {e!r}', file=sys.stderr)
        res['paper'] = _estimate(build(_paper_values(base)), test, base.motor)
        peer_res, picks = run_peers(scn, base, tune, test, cfg)
        res.update(peer_res)
        best = min((m for m in PEERS if m in res), key=lambda m: res[m]['rmse'])
        same = min((m for m in SAME_INFORMATION if m in res), key=lambda m: res[m]['rmse'])
        row = {'scenario': scn.name, 'config': scn.config, 'duration': duration,
               'test_changes': scn.test, 'tune_changes': scn.tune,
               'results': res, 'picks': picks, 'diagnostics': diag,
               'identified': _identified_summary(result, base.motor) if result else {},
               'identify_warnings': list(result.warnings) if result else [],
               'best_peer': best, 'ratio': res['package']['rmse'] / res[best]['rmse']
               if math.isfinite(res['package']['rmse']) else math.inf,
               'best_same_information': same,
               'ratio_same_information': res['package']['rmse'] / res[same]['rmse']
               if math.isfinite(res['package']['rmse']) else math.inf,
               'seconds': time.perf_counter() - t0}
        row['limits'] = _limits(row)
        rows.append(row)
        print(f'  accuracy: {scn.name}: package {res["package"]["rmse"]:.3g}, best peer '
              f'{best} {res[best]["rmse"]:.3g} ({row["seconds"]:.0f} s)', file=sys.stderr)
    return rows


def _timeit(fn, n):
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n


def speed(quick: bool) -> dict:
    """Return the speed measurements (seconds per sample and ratios)."""
    from filterpy.kalman import KalmanFilter
    cfg = load_config(os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'))
    design = cfg.design
    n_steps = 2000 if quick else 20000
    obs = design.make_observer()
    y, u = np.array([0.1, 0.2]), np.array([1.0])
    yl, ul = y.tolist(), u.tolist()
    clock = [0]

    def ours(n):  # the live path: Observer.step_one, plain floats
        for _ in range(n):
            clock[0] += 1
            obs.step_one(1e-3 * clock[0], yl, ul)

    def ours_batch(n):
        t = 1e-3 * np.arange(n)
        Observer(design.system, design.G).run(t, np.tile(y, (n, 1)), np.tile(u, (n, 1)))
    kf = KalmanFilter(dim_x=3, dim_z=2)
    kf.F = expm(design.system.A * 1e-3)
    kf.H = design.system.C
    kf.Q *= 1e-3
    kf.R *= 1e-4

    def filterpy_kf(n):
        for _ in range(n):
            kf.predict()
            kf.update(y)
    rounds = []
    for _ in range(3):  # interleaved, side by side
        rounds.append((_timeit(ours, n_steps), _timeit(filterpy_kf, n_steps),
                       _timeit(ours_batch, n_steps * 10)))
    o, f, b = (min(r[i] for r in rounds) for i in range(3))
    out = {'step (step_one) [us]': o * 1e6, 'filterpy predict+update [us]': f * 1e6,
           'batch per sample [us]': b * 1e6, 'filterpy / step': f / o,
           'filterpy / batch': f / b}
    # replay throughput: end to end (decode, estimate, write) and compute only
    from dcmotor_observer.commands.record import record
    from dcmotor_observer.commands.replay import replay
    seconds = 5.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        bag = os.path.join(tmp, 'bag')
        record(os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'), seconds, bag)
        t0 = time.perf_counter()
        s = replay(bag, os.path.join(tmp, 'out'), None, plots=False, progress=False)
        e2e = time.perf_counter() - t0
        from dcmotor_observer.io.bag import BagReader
        t0 = time.perf_counter()
        n_read = sum(1 for m in BagReader(bag).messages() if m.decode() is not None)
        read = time.perf_counter() - t0
        run = run_plant(cfg.scenario(sensors=replace(cfg.sensors, seed=1)), seconds,
                        1e-3)
        sig = {k: v for k, v in run.measured.items() if k in design.model.signals}
        t0 = time.perf_counter()
        Estimator(design).process({'t': run.t, **sig})
        comp = time.perf_counter() - t0
    out.update({'replay samples': s['samples_estimated'],
                'replay messages read (4 per sample) + written (3 per sample)':
                    n_read + 3 * s['samples_estimated'],
                'replay end-to-end [samples/s]': s['samples_estimated'] / e2e,
                'per-message read + decode (BagReader.messages), time / replay end-to-end':
                    read / e2e,
                'estimator compute only (Estimator.process) [samples/s]': len(run.t) / comp,
                'estimator compute only, share of end-to-end':
                    (s['samples_estimated'] / (len(run.t) / comp)) / e2e})
    return out


def tuning_speed(quick: bool) -> dict:
    """Return the tuning and start-up costs a user waits for, measured here.

    Per joint of every shipped config, the CPU seconds of building its observer with the
    tuner (stored gains removed) and with its gains stored in the file (tune --write);
    identify of a servo bag (wall), and replay of a second bag with the identified file
    in a fresh process (wall, start-up and the stored gains' re-check included).
    """
    import glob
    import statistics
    import subprocess
    from dcmotor_observer.commands.record import record
    from dcmotor_observer.model.tuning import clear_cache
    from dcmotor_observer.params import paramfile
    from dcmotor_observer.params.config import build_joints, tuned_values
    rounds = 1 if quick else 3
    per_config = {}
    # the process's first tuning imports what the tuner needs (scipy.optimize): not timed
    warm = paramfile.load(os.path.join(ROOT, 'config', 'small_servo.yaml'), 'observer')
    build_joints({k: v for k, v in warm.items() if '.tuned_' not in k}, strict=False)
    for path in sorted(glob.glob(os.path.join(ROOT, 'config', '*.yaml'))):
        params = paramfile.load(path, 'observer')
        cold = {k: v for k, v in params.items() if '.tuned_' not in k}  # no stored gains
        times = []
        for _ in range(rounds):
            clear_cache()  # each round tunes (the cache serves a process's repeats)
            t0 = time.process_time()
            cfgs = build_joints(cold, strict=False)
            times.append((time.process_time() - t0) / len(cfgs))
        auto = []
        forced = dict(cold, **{k: 'auto' for k in cold
                               if k == 'observer.tuning' or k.endswith('.observer.tuning')})
        forced.setdefault('observer.tuning', 'auto')
        for _ in range(rounds):
            clear_cache()
            t0 = time.process_time()
            try:
                build_joints(forced, strict=False)
            except ValueError:  # auto cannot certify this model in its norm: not timed
                auto = [math.nan]
                break
            auto.append((time.process_time() - t0) / len(cfgs))
        stored = dict(cold)
        multi = len(cfgs) > 1
        for joint, c in cfgs.items():
            for k, v in tuned_values(c.design, c.values).items():
                stored[f'{joint}.{k}' if multi else k] = v
        warm = []
        for _ in range(rounds):
            clear_cache()
            t0 = time.process_time()
            build_joints(stored, strict=False)
            warm.append((time.process_time() - t0) / len(cfgs))
        per_config[os.path.basename(path)] = {
            'joints': len(cfgs), 'tuning': next(iter(cfgs.values()))['observer.tuning'],
            'build, tuned [s CPU/joint]': statistics.median(times),
            'build, auto tuning [s CPU/joint]': statistics.median(auto),
            'build, stored gains [s CPU/joint]': statistics.median(warm)}
    out = {'configs': per_config}
    seconds = 5.0 if quick else 20.0
    servo = os.path.join(ROOT, 'config', 'small_servo.yaml')
    with tempfile.TemporaryDirectory() as tmp:
        train, test = os.path.join(tmp, 'train'), os.path.join(tmp, 'test')
        record(servo, seconds, train)
        record(servo, seconds, test)
        ident = os.path.join(tmp, 'servo.yaml')

        def cli(*args):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, '-m', 'dcmotor_observer', *args],
                               capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f'{args[0]} failed: {r.stderr[-2000:]}')
            return time.perf_counter() - t0
        out['identify [s wall]'] = cli('identify', train, '--config', servo, '--out', ident)
        out['replay, fresh process, identified file [s wall]'] = cli(
            'replay', test, '--config', ident, '--out', os.path.join(tmp, 'r'), '--no-plots')
        out['bag [s]'] = seconds
    return out


def tuning_markdown(t: dict) -> list:
    """Return the lines of the tuning and start-up section."""
    lines = ['', '## Tuning and start-up', '',
             f'CPU seconds per joint of building the observer of each shipped config '
             f'(`build_joints`, median of {"1 run" if t.get("quick") else "3 runs"}): as '
             'shipped with no stored gains (its own tuning), with observer.tuning: auto (the '
             'certified noise-optimal search), and with the gains stored in the file (`tune '
             'FILE --write FILE`, `identify`: the certificate is re-checked, not searched).',
             '', '| config | joints | tuning | as shipped [s CPU/joint] | auto [s CPU/joint] | '
             'stored gains [s CPU/joint] |', '|---|---|---|---|---|---|']
    for name, r in t['configs'].items():
        lines.append(f'| {name} | {r["joints"]} | {r["tuning"]} | '
                     f'{r["build, tuned [s CPU/joint]"]:.3g} | '
                     f'{_num(r["build, auto tuning [s CPU/joint]"])} | '
                     f'{r["build, stored gains [s CPU/joint]"]:.3g} |')
    tuned = [r['build, auto tuning [s CPU/joint]'] for r in t['configs'].values()
             if math.isfinite(r['build, auto tuning [s CPU/joint]'])]
    lines += ['', f'Median over the configs, auto: {float(np.median(tuned)):.3g} s CPU per '
              f'joint; the slowest {max(tuned):.3g} s (-: auto cannot certify that model in '
              'its norm, e.g. the spectral norm of the sensorless field motor).', '',
              f'On a {t["bag [s]"]:g} s 1 kHz servo bag (`record config/small_servo.yaml`): '
              f'`identify` {t["identify [s wall]"]:.3g} s wall; `replay` of a second such bag '
              'with the identified file, in a fresh process (import, start-up, the stored '
              'gains, estimate, write): '
              f'{t["replay, fresh process, identified file [s wall]"]:.3g} s wall.']
    return lines


def _fmt(x):
    if isinstance(x, float):
        return f'{x:.3g}'
    return str(x)


def _cell(x: Optional[dict]) -> str:
    if x is None:
        return 'n/a'
    if 'failed' in x:
        return f'failed ({x["failed"]})'
    out = f'{x["rmse"]:.3g} / {x["max"]:.3g}'
    if x.get('skipped'):
        out += f' ({x["skipped"]} skipped)'
    return out


def _num(x) -> str:
    return f'{x:.3g}' if isinstance(x, float) and math.isfinite(x) else '-'


def _pct(rec: Optional[dict]) -> str:
    x = (rec or {}).get('error_pct')
    return f'{x:+.2g} %' if isinstance(x, float) and math.isfinite(x) else '-'


def _changes(changes: dict) -> str:
    return ', '.join(f'{k.replace("simulator.", "")} {v}' for k, v in changes.items())


def accuracy_markdown(acc: list) -> list:
    """Return the lines of the accuracy section."""
    lines = ['## Accuracy', '',
             'Each scenario is a tuning run and a test run of the same motor, 1 ms samples, '
             'each the config as shipped with these simulator changes (the tuning run: '
             'another noise seed, another profile of the same kind, its load step, if any, '
             'later):', '']
    for r in acc:
        lines.append(f'- {r["scenario"]}: `config/{r["config"]}`; test run: '
                     f'{_changes(r["test_changes"])}; tuning run: {_changes(r["tune_changes"])}')
    lines += ['',
              'Methods: *package* = `identify` on the measured samples of the tuning run '
              '(position, current, the voltage where the drive reports it; never the truth), '
              'its parameters overlaid on the config as `identify_bag` does, `build` (tuning '
              'auto), the Estimator on the test run. *paper* = the gains of the paper '
              '(observer.tuning: paper, no load state) on the true motor. *fd* = backward '
              'difference of the encoder; *fd+lowpass* = fd through a first-order low-pass; '
              '*ca-kf* = constant-acceleration Kalman filter on the position only; *motor-kf* '
              '= Kalman filter on the true motor with a load state (the servo: the measured '
              'current as its input; the others: the `full` form of the package, the voltage '
              'as input); *motor-kf (identified)* = the same filter on the motor data '
              '`identify` gave the package (what a user without the true motor data runs). '
              'The Kalman filters are steady-state, discretised exactly '
              '(`benchmarks/peers.py`). Every method gets the same measured samples.', '']
    lines += ['Velocity RMSE / max |error| [rad/s] on the test run after t = 0.5 s '
              f'({acc[0]["duration"]:g} s runs). *predicted*: the noise-predicted velocity std '
              'of the package; *peak*: max ||T e(t)|| / ||T e(0)|| of the package in the norm '
              'of its certificate (noise and unmodelled torques included, so not bounded by the '
              'certificate). The peers were tuned on the tuning run against its truth (picks '
              'below).', '',
              '| scenario | package | predicted | peak | paper | ' + ' | '.join(PEERS) + ' |',
              '|---|---|---|---|---|' + '---|' * len(PEERS)]
    for r in acc:
        x = r['results']
        p = x['package']
        lines.append(f'| {r["scenario"]} | {_cell(p)} | {_num(p["predicted_std"])} | '
                     f'{_num(p["peak"])} | {_cell(x.get("paper"))} | ' +
                     ' | '.join(_cell(x.get(m)) for m in PEERS) + ' |')
    lines += ['', 'Hyperparameters picked on the tuning run (RMSE there) and the grid each was '
              'picked from (log-spaced; extended while a pick was on an end; the motor-kf '
              'grid is the fine one, 4 points a decade, around the pick of a coarse one, 1 '
              'point a decade). *flat below / above*: the score is flat (within 0.1 %) from the '
              'pick to that end of the grid, over a decade or more: any value beyond does as '
              'well (a load state on a run without a load is best left still), and the pick '
              'is the inner end of that plateau:',
              '', '| scenario | peer | hyperparameter | pick | grid | points | tuning-run RMSE '
              '[rad/s] |', '|---|---|---|---|---|---|---|']
    for r in acc:
        for m, rec in r['picks'].items():
            for name, p in rec.items():
                if name == 'coarse':
                    continue
                sat = {'below': ' (flat below)', 'above': ' (flat above)'}.get(p['flat'], '')
                lines.append(f'| {r["scenario"]} | {m} | {name} [{p["unit"]}] | '
                             f'{p["value"]:.4g}{sat} | {p["lo"]:.3g} .. {p["hi"]:.3g} | '
                             f'{p["points"]} | {r["results"][m]["tuning_rmse"]:.3g} |')
    lines += ['', '### Package against the best peer', '',
              'Ratio = package RMSE / best peer RMSE (met: <= 1), against every peer (the '
              'motor-kf on the true motor included: a bound no user with a real motor has) '
              'and against the peers with the information the package has (no true motor '
              'data). What limits the package, from the diagnostics below.', '',
              '| scenario | package | best peer | ratio | verdict | best peer, same '
              'information | ratio | verdict | what limits it |',
              '|---|---|---|---|---|---|---|---|---|']
    for r in acc:
        res = r['results']
        cells = []
        for best, ratio in ((r['best_peer'], r['ratio']),
                            (r['best_same_information'], r['ratio_same_information'])):
            verdict = 'met' if ratio <= 1.0 else f'missed: ratio {_num(ratio)}'
            cells.append(f'{best} {res[best]["rmse"]:.3g} | {_num(ratio)} | {verdict}')
        lines.append(f'| {r["scenario"]} | {res["package"]["rmse"]:.3g} | {" | ".join(cells)} | '
                     f'{r["limits"] if r["ratio"] > 1.0 else "-"} |')
    lines += ['', '### Diagnostics', '',
              'RMSE / max [rad/s] on the test run. *true motor*: the pipeline of the package with '
              'the true motor parameters in place of the identified ones (the noise model of '
              'identify kept); *noise tuned*: with the model-noise intensities of identify '
              'scaled by factors picked on the tuning run against its truth, as the peers are '
              '(full mode only; the factors in the JSON); *discrete KF*: a steady-state '
              'discrete Kalman filter on the identified model and noise model of the package '
              '(same outlier gate), no certificate; errors of the identified K/J and J, and '
              'Bv/J identified / true [1/s].', '',
              '| scenario | package (model) | true motor | noise tuned | discrete KF | K/J | J | '
              'Bv/J |', '|---|---|---|---|---|---|---|---|']
    for r in acc:
        d, ident = r['diagnostics'], r['identified']
        bj = ident.get('Bv/J', {})
        lines.append(f'| {r["scenario"]} | {_cell(r["results"]["package"])} '
                     f'({r["results"]["package"]["model"]}) | '
                     f'{_cell(d.get("package, true motor"))} | '
                     f'{_cell(d.get("package, noise tuned on truth"))} | '
                     f'{_cell(d.get("discrete KF, package model"))} | '
                     f'{_pct(ident.get("K/J"))} | {_pct(ident.get("J"))} | '
                     f'{_num(bj.get("value"))} / {_num(bj.get("true"))} |')
    lines += ['', 'What identify warned about, on the tuning runs:', '']
    for r in acc:
        lines.append(f'- {r["scenario"]}: ' + ('; '.join(r['identify_warnings']) or 'nothing'))
    return lines


def markdown(acc: list, spd: dict, quick: bool, seconds: float,
             load: Optional[Dict[str, float]] = None) -> str:
    """Return BENCHMARKS.md (``load``: the machine's 1-minute load average, by stage)."""
    import numpy
    import scipy
    lines = ['# Benchmarks', '',
             f'Generated by `python benchmarks/run.py{" --quick" if quick else ""}` on '
             f'{datetime.date.today().isoformat()}: {platform.machine()}, '
             f'{os.cpu_count()} cores, {platform.processor() or "cpu"}, Python '
             f'{platform.python_version()}, numpy {numpy.__version__}, scipy '
             f'{scipy.__version__}; accuracy and speed took {seconds:.0f} s.', '']
    if load:
        lines += ['The machine is shared with other work; its 1-minute load average was ' +
                  ', '.join(f'{v:.2f} {k}' for k, v in load.items()) + f' ({os.cpu_count()} '
                  'cores). Accuracy does not depend on it; speed and latency do.', '']
    if quick:
        lines += ['**Quick mode: short runs that prove the scripts work; not the numbers '
                  'to quote.**', '']
    lines += accuracy_markdown(acc)
    lines += ['', '## Speed', '', 'Measured side by side in one process (step, filterpy, '
              'batch; replay on one 60 s bag).', '', '| quantity | value |', '|---|---|']
    for k, v in spd.items():
        if k not in ('live', 'joints', 'replay_speed', 'tuning'):
            lines.append(f'| {k} | {_fmt(v)} |')
    if 'tuning' in spd:
        lines += tuning_markdown(spd['tuning'])
    if 'live' in spd:
        from live import table as live_table
        lines += ['', '## Live node', '', 'Three processes per run: source -> node -> sink '
                  '(`benchmarks/live.py`), CTMS config; latency = sink receive time - source '
                  'stamp; CPU from /proc (all threads of the node). At 1 kHz: median of '
                  f'{"1 run" if quick else "3 runs"} of {"2" if quick else "10"} s each, '
                  'the nodes alternating; the rate sweep runs each rate once.', '']
        lines += live_table(spd['live'])
    else:
        lines += ['', '## Live node', '', 'Not run for this report (`--no-live`): '
                  '`benchmarks/live.py` measures the nodes (it needs rclpy and the nodes).']
    if 'joints' in spd:
        from joints import markdown as joints_markdown
        lines += ['', '## Many joints in one node', '', '`benchmarks/joints.py`: a source '
                  'publishes one JointState with every joint at 1 kHz (the simulated motors, '
                  'computed before); one observer node for one joint, one node for six, six '
                  'single-joint nodes.', '',
                  joints_markdown(spd['joints'])]
    if 'replay_speed' in spd:
        from replay_speed import _markdown as replay_markdown
        lines += ['', '## Replay speed', '', "`benchmarks/replay_speed.py`: (a) mcap's own "
                  'reader merely iterating the bag, (b) the per-message replay, (c) the '
                  'replay end to end, side by side in one run on one bag.', '',
                  replay_markdown(spd['replay_speed'])]
    return '\n'.join(lines) + '\n'


def _script(name: str, args) -> dict:
    """Run benchmarks/<name> alone in a process of its own; return its --json output."""
    import subprocess
    with tempfile.NamedTemporaryFile(suffix='.json') as f:
        if name == 'joints.py':
            args = [*args, '--json', f.name]
        r = subprocess.run([sys.executable, os.path.join(HERE, name), *args],
                           stdout=subprocess.PIPE, text=True, check=True)
        if name == 'joints.py':
            return json.load(open(f.name))
    return json.loads(r.stdout)


def main(argv=None) -> int:
    """Run the benchmarks and write the report (exit 2 if a peer's pick is on a grid edge)."""
    p = argparse.ArgumentParser(description='accuracy and speed benchmarks')
    p.add_argument('--quick', action='store_true', help='short runs (CI)')
    p.add_argument('--out', default=os.path.join(ROOT, 'BENCHMARKS.md'))
    p.add_argument('--json', help='also write the raw results here')
    p.add_argument('--no-live', action='store_true',
                   help='skip the live-node benchmark (it needs rclpy)')
    p.add_argument('--only', help='development: only the scenarios whose name contains this '
                   '(the report is then partial)')
    p.add_argument('--no-speed', action='store_true', help='development: skip the speed part')
    p.add_argument('--no-joints', action='store_true',
                   help='skip the many-joint node benchmark (benchmarks/joints.py; rclpy)')
    p.add_argument('--no-replay-speed', action='store_true',
                   help='skip the 600 s bag replay benchmark (benchmarks/replay_speed.py)')
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    load = {'at the start': os.getloadavg()[0]}  # the machine is shared: say how busy it was
    try:
        acc = accuracy(args.quick, args.only)
    except peers.EdgeError as e:
        print(f'run.py: a peer is not tuned: {e}', file=sys.stderr)
        return 2
    load['after the accuracy part'] = os.getloadavg()[0]
    spd = {} if args.no_speed else speed(args.quick)
    if not args.no_speed:
        spd['tuning'] = {**tuning_speed(args.quick), 'quick': args.quick}
    seconds = time.perf_counter() - t0
    load['after the speed part'] = os.getloadavg()[0]
    if not args.no_live:
        import live
        spd['live'] = live.run_all(args.quick)
        load['after the live part'] = os.getloadavg()[0]
    if not args.no_joints:
        spd['joints'] = _script('joints.py', ['--quick'] if args.quick else [])
        load['after the many-joint part'] = os.getloadavg()[0]
    if not args.no_replay_speed:
        spd['replay_speed'] = _script('replay_speed.py', ['--json', '--seconds',
                                                          '20' if args.quick else '600'])
        load['after the replay part'] = os.getloadavg()[0]
    text = markdown(acc, spd, args.quick, seconds, load)
    with open(args.out, 'w') as f:
        f.write(text)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'accuracy': acc, 'speed': spd}, f, indent=2)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
