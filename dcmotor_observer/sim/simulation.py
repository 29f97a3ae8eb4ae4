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

"""Simulation runs: a scenario's plant sampled and measured, and the observer on top.

A :class:`Scenario` is everything a run needs besides the observer: the true plant, its
drive, load, disturbance and sensors (those models: :mod:`.plant`, whose names are
importable from here too). :func:`run_plant` samples the plant and measures it
(:class:`PlantRun`); :func:`simulate` runs plant, sensors and the
:class:`~dcmotor_observer.estimation.estimator.Estimator` and returns everything the
paper's Figures 3-15 show (:class:`SimulationResult`).
"""

from dataclasses import dataclass, field
import math
from typing import Dict, Optional

import numpy as np

from .plant import Disturbance, Drive, DRIVES, ModelNoise, PlantSimulator, SensorModel
from .profiles import Profile
from ..estimation.estimator import EstimateBatch, Estimator
from ..estimation.limits import Limits
from ..model.design import ObserverDesign
from ..model.physical import Plant

# DRIVES, Disturbance, Drive, ModelNoise, PlantSimulator and SensorModel are .plant's,
# re-exported
__all__ = ['DRIVES', 'Disturbance', 'Drive', 'MAX_SAMPLES', 'ModelNoise', 'PlantRun',
           'PlantSimulator', 'Scenario', 'SensorModel', 'SimulationResult', 'run_plant',
           'sample_times', 'simulate', 'stamp_jitter']

MAX_SAMPLES = 50_000_000  # a simulation longer than this is refused (memory)


@dataclass
class SimulationResult:
    """A simulated run: truth, measurements, estimates and the error norm ratio.

    t [s] sample times; true (plant signals: states and inputs), measured (what the
    observer saw); estimate (the estimator's output); true_states (the truth in observer
    coordinates at the accepted samples); error_norm_ratio = ||T e(t)|| / ||T e(0)|| in
    the certificate's norm ||T e||.
    """

    t: np.ndarray
    true: Dict[str, np.ndarray]
    measured: Dict[str, np.ndarray]
    estimate: EstimateBatch
    true_states: np.ndarray
    error_norm_ratio: np.ndarray
    state_names: tuple
    certificate: object = None
    extra: Dict[str, np.ndarray] = field(default_factory=dict)

    def table(self) -> Dict[str, np.ndarray]:
        """Return the CSV columns: t, omega, omega_hat, error_norm_ratio, states, signals."""
        est = self.estimate
        idx = est.index
        cols = {'t': est.t, 'omega': self.true['velocity'][idx],
                'omega_hat': est.physical['velocity'],
                'error_norm_ratio': self.error_norm_ratio}
        for j, name in enumerate(self.state_names):
            cols[name] = self.true_states[:, j]
            cols[name + '_hat'] = est.states[:, j]
        for name, v in self.measured.items():
            cols['measured_' + name] = np.asarray(v)[idx]
        return cols

    def write_csv(self, path) -> None:
        """Write :meth:`table` as CSV with a header row."""
        cols = self.table()
        data = np.column_stack(list(cols.values()))
        np.savetxt(path, data, delimiter=',', header=','.join(cols), comments='', fmt='%.10g')


@dataclass
class PlantRun:
    """A simulated plant: sample times [s], states, inputs, truth and measured signals.

    stamps [s]: the times a driver stamps the samples with (t, unless the scenario's
    stamp_jitter moves them).
    """

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    true: Dict[str, np.ndarray]
    measured: Dict[str, np.ndarray]
    stamps: Optional[np.ndarray] = None

    def __post_init__(self):
        """Stamp the samples at their times when no stamps are given."""
        if self.stamps is None:
            self.stamps = self.t


def stamp_jitter(t: np.ndarray, std: float, dt: float, seed) -> np.ndarray:
    """Return stamps t + jitter: Gaussian of std [s], clipped to +-0.45 dt (stay in order)."""
    if std <= 0:
        return t
    rng = np.random.default_rng([*np.atleast_1d(seed).tolist(), 104729])
    return t + np.clip(rng.normal(0.0, std, len(t)), -0.45 * dt, 0.45 * dt)


@dataclass(frozen=True)
class Scenario:
    """Everything a simulated run needs besides the observer: plant, drive, load, sensors.

    x0: the plant's initial state; inputs: the voltage profiles by input name (voltage
    drive); load: the load torque profile [N*m]; disturbance: a broadband torque on top;
    stamp_jitter [s]: the std of the stamps' jitter (:func:`stamp_jitter`).
    """

    plant: Plant
    x0: tuple
    inputs: Dict[str, Profile]
    load: Profile = field(default_factory=Profile)
    sensors: SensorModel = field(default_factory=SensorModel)
    drive: Drive = field(default_factory=Drive)
    disturbance: Disturbance = field(default_factory=Disturbance)
    stamp_jitter: float = 0.0


def sample_times(duration: float, dt: float) -> np.ndarray:
    """Return the sample times 0, dt, ..., duration, refusing absurd sizes."""
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ValueError(f'--duration: {duration!r} must be a finite number > 0 [s]')
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ValueError(f'--dt: {dt!r} must be a finite number > 0 [s]')
    n = duration / dt
    if n > MAX_SAMPLES:
        raise ValueError(f'--duration / --dt: {duration!r} s at {dt!r} s is {n:.3g} samples, '
                         f'more than {MAX_SAMPLES:.0e} (about {n * 8 * 12 / 2 ** 30:.3g} GiB): '
                         'shorten the run or lengthen dt')
    if n < 1:
        raise ValueError(f'--dt: {dt!r} s is longer than the run ({duration!r} s)')
    return np.arange(0.0, duration + 0.5 * dt, dt)


def run_plant(scenario: Scenario, duration: float, dt: float, seed=None) -> PlantRun:
    """Run the scenario for ``duration`` [s], sampled every ``dt`` [s], and measure it.

    ``measured`` holds what a drive publishes: the position (quantised), the currents
    (with noise) and, with a voltage drive, the applied voltages. ``seed`` (an int or a
    sequence, as numpy takes it) replaces the sensors' seed: the joints of a many-joint
    run use [seed, index], as the simulator node does.
    """
    t = sample_times(duration, dt)
    sc = scenario
    seed = sc.sensors.seed if seed is None else seed
    sim = PlantSimulator(sc.plant, sc.x0, sc.inputs, sc.load, t0=0.0, drive=sc.drive,
                         disturbance=sc.disturbance, seed=seed)
    rng = np.random.default_rng(seed)
    names = [n for n in ('position', 'armature_current', 'field_current')
             if n in sc.plant.state_names]
    if sim.smooth:
        X = np.vstack([sim.x[None], sim.advance(t[1:])]) if len(t) > 1 else sim.x[None]
        U = sim.input_values(t)
        true = sc.plant.signals(X, U)
        measured = sc.sensors.measure({k: true[k] for k in names}, rng)
        measured.update({n: true[n] for n in sc.plant.input_names})
    else:
        X = np.empty((len(t), len(sim.x)))
        meas = {n: np.empty(len(t)) for n in names}
        U = np.empty((len(t), 1)) if sc.drive.mode != 'voltage' else None
        disturbance = np.empty(len(t))
        memory: dict = {}
        for k, tk in enumerate(t):
            x = sim.step(tk) if k else sim.x.copy()
            X[k] = x
            disturbance[k] = sim.torque_noise
            m = sc.sensors.measure({n: x[sc.plant.state_names.index(n)] for n in names}, rng,
                                   memory)
            for n in names:
                meas[n][k] = m[n]
            sim.control(tk, float(m['position']), dt)
            if U is not None:
                U[k, 0] = sim.current_reference
        if U is None:
            U = sim.input_values(t)
        true = sc.plant.signals(X, U if sc.drive.mode == 'voltage' else
                                np.empty((len(t), 0)))
        if sc.drive.mode != 'voltage':
            true['current_reference'] = U[:, 0]
        measured = meas
        if sc.drive.mode == 'voltage':
            measured.update({n: true[n] for n in sc.plant.input_names})
        if sc.disturbance.std > 0:
            true['disturbance_torque'] = disturbance
    true['load_torque'] = np.asarray(sc.load(t), dtype=float) * np.ones(len(t))
    return PlantRun(t, X, U, true, measured, stamp_jitter(t, sc.stamp_jitter, dt, seed))


def simulate(design: ObserverDesign, scenario: Scenario, duration: float, dt: float,
             limits: Limits = Limits(), known_load: bool = False,
             transform: Optional[np.ndarray] = None) -> SimulationResult:
    """Simulate plant and observer for ``duration`` [s] sampled every ``dt`` [s].

    The load torque reaches the observer only when ``known_load`` (a measured load);
    otherwise it is unknown to it (and estimated if the design asks). ``transform`` is
    the norm ||T e|| of the error ratio (default: the design's certificate norm).
    """
    run = run_plant(scenario, duration, dt)
    missing = [s for s in design.model.signals if s not in run.measured]
    if missing:
        raise ValueError(f'simulate: the observer needs {", ".join(missing)}, which the '
                         f'{scenario.drive.mode} drive does not publish (observer.model: '
                         'current_fed or current_filtered need no voltage)')
    t, X, MZ = run.t, run.X, run.true['load_torque']
    measured = {k: v for k, v in run.measured.items() if k in design.model.signals}
    if known_load:
        measured['load_torque'] = MZ
    est = Estimator(design, limits).process({'t': t, **measured})
    S = design.model.from_plant(X[est.index])
    if design.estimate_load:
        S = np.column_stack([S, MZ[est.index] / design.model.params.J])
    if transform is None:
        cert = design.certificate()
        transform = np.asarray(cert.transform)
    else:
        cert = None
    err = (S - est.states) @ np.asarray(transform).T
    norms = np.linalg.norm(err, axis=1)
    ratio = norms / norms[0] if len(norms) and norms[0] > 0 else np.zeros(len(norms))
    return SimulationResult(t=t, true=run.true, measured=measured, estimate=est,
                            true_states=S, error_norm_ratio=ratio,
                            state_names=design.system.state_names, certificate=cert)
