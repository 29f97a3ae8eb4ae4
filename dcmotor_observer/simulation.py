"""Simulation: the true nonlinear plant, its sensors, and the observer on top.

:class:`PlantSimulator` integrates the plant (eq. (20) / (27) / (32)) with
scipy's LSODA (stiff-safe), split at the input profiles' jumps, so the
truth is accurate to the solver's tolerances whatever the sample period.
:class:`SensorModel` turns the truth into what a drive measures: encoder
quantisation of the position and Gaussian current noise. :func:`simulate`
runs plant, sensors and :class:`~dcmotor_observer.estimator.Estimator`
together and returns everything the paper's Figures 3-15 show.
The simulator node steps the same :class:`PlantSimulator` in real time.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, Optional

import numpy as np
from scipy.integrate import solve_ivp

from .design import ObserverDesign
from .estimator import EstimateBatch, Estimator, Limits
from .motors import Plant
from .profiles import Profile


@dataclass(frozen=True)
class SensorModel:
    """What the drive measures: encoder counts per revolution (0: ideal) and noise.

    current_noise_std [A]: standard deviation of white noise on every current.
    seed: of the noise generator (a run is reproducible).
    """

    encoder_counts_per_rev: int = 0
    current_noise_std: float = 0.0
    seed: int = 0

    def __post_init__(self):
        """Check the values."""
        if not isinstance(self.encoder_counts_per_rev, int) or self.encoder_counts_per_rev < 0:
            raise ValueError(f'simulator.encoder_counts_per_rev: '
                             f'{self.encoder_counts_per_rev!r} must be an integer >= 0')
        if not math.isfinite(self.current_noise_std) or self.current_noise_std < 0:
            raise ValueError(f'simulator.current_noise_std: {self.current_noise_std!r} '
                             'must be >= 0')

    def quantum(self) -> float:
        """Return the encoder resolution [rad] (0 for an ideal encoder)."""
        return 0.0 if self.encoder_counts_per_rev == 0 else \
            2 * math.pi / self.encoder_counts_per_rev

    def measure(self, true: Dict[str, np.ndarray], rng: np.random.Generator
                ) -> Dict[str, np.ndarray]:
        """Return measured signals: the position quantised, currents with noise."""
        out = {}
        q = self.quantum()
        for name, v in true.items():
            v = np.asarray(v, dtype=float)
            if name == 'position' and q > 0:
                v = np.floor(v / q) * q
            elif name.endswith('current') and self.current_noise_std > 0:
                v = v + rng.normal(0.0, self.current_noise_std, size=v.shape)
            out[name] = v
        return out


class PlantSimulator:
    """The true plant, advanced in time with its input and load profiles.

    inputs: one :class:`Profile` per plant input (voltages [V]); load: the load
    torque profile [N*m]. ``command(name, value)`` overrides an input with a
    constant (a voltage command received on a topic).
    """

    def __init__(self, plant: Plant, x0, inputs: Dict[str, Profile], load: Profile,
                 t0: float = 0.0, rtol: float = 1e-9, atol: float = 1e-12):
        """Start the plant at state x0 at time t0 [s]."""
        missing = [n for n in plant.input_names if n not in inputs]
        if missing:
            raise ValueError(f'simulator: no profile for input(s) {", ".join(missing)}')
        self.plant = plant
        self.x = np.asarray(x0, dtype=float).copy()
        if self.x.shape != (len(plant.state_names),):
            raise ValueError(f'simulator.initial state: {self.x.tolist()} needs '
                             f'{len(plant.state_names)} values ({", ".join(plant.state_names)})')
        self.t = float(t0)
        self.inputs = dict(inputs)
        self.load = load
        self.commands: Dict[str, float] = {}
        self.rtol, self.atol = rtol, atol

    def command(self, name: str, value: float) -> None:
        """Hold input ``name`` at ``value`` from now on (instead of its profile)."""
        if name not in self.plant.input_names:
            raise ValueError(f'command: {name!r} is not an input of this motor '
                             f'({", ".join(self.plant.input_names)})')
        self.commands[name] = float(value)

    def input_values(self, t) -> np.ndarray:
        """Return the inputs at time(s) t as an N x r array."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        cols = [np.full(t.shape, self.commands[n]) if n in self.commands else self.inputs[n](t)
                for n in self.plant.input_names]
        return np.column_stack(cols)

    def _breaks(self, t0: float, t1: float):
        pts = set(self.load.breakpoints(t0, t1))
        for n in self.plant.input_names:
            if n not in self.commands:
                pts.update(self.inputs[n].breakpoints(t0, t1))
        return sorted(pts)

    def step_rk4(self, t1: float) -> np.ndarray:
        """Advance to t1 with classical RK4 (cheap, for the real-time simulator node).

        Substeps keep h * rho <= 0.25, rho the spectral radius of the plant's
        Jacobian at the current state (numerical), well inside RK4's stability
        region for the stiff electrical modes.
        """
        h_total = t1 - self.t
        if h_total <= 0:
            return self.x.copy()
        rhs = self.plant.rhs
        x, t = self.x, self.t
        u0, MZ0 = self.input_values(t)[0], float(self.load(t))
        f0 = rhs(x, u0, MZ0)
        eps = 1e-6 * (1.0 + np.abs(x))
        J = np.column_stack([(rhs(x + e, u0, MZ0) - f0) / e[i]
                             for i, e in enumerate(np.diag(eps))])
        rho = float(np.max(np.abs(np.linalg.eigvals(J))))
        n = max(1, int(math.ceil(h_total * rho / 0.25)))
        h = h_total / n

        def f(tt, xx):
            return rhs(xx, self.input_values(tt)[0], float(self.load(tt)))
        for k in range(n):
            tk = t + k * h
            k1 = f(tk, x)
            k2 = f(tk + h / 2, x + h / 2 * k1)
            k3 = f(tk + h / 2, x + h / 2 * k2)
            k4 = f(tk + h, x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x, self.t = x, float(t1)
        return x.copy()

    def advance(self, times) -> np.ndarray:
        """Integrate to each of the increasing times (> current t); return the states."""
        times = np.atleast_1d(np.asarray(times, dtype=float))
        out = np.empty((len(times), len(self.x)))
        rhs = self.plant.rhs

        def f(t, x):
            return rhs(x, self.input_values(t)[0], float(self.load(t)))

        edges = [self.t] + self._breaks(self.t, float(times[-1])) + [float(times[-1])]
        k = 0
        x = self.x
        for a, b in zip(edges[:-1], edges[1:]):
            if b <= a:
                continue
            sel = times[(times > a) & (times <= b)] if k < len(times) else []
            sol = solve_ivp(f, (a, b), x, method='LSODA', t_eval=sel if len(sel) else None,
                            rtol=self.rtol, atol=self.atol)
            if not sol.success:
                raise RuntimeError(f'simulator: integration failed at t = {a}: {sol.message}')
            if len(sel):
                out[k:k + len(sel)] = sol.y.T[-len(sel):]
                k += len(sel)
            x = sol.y[:, -1]
        self.x = x
        self.t = float(times[-1])
        return out


@dataclass
class SimulationResult:
    """A simulated run: truth, measurements, estimates and the error norm ratio.

    t [s] sample times; true (plant signals: states and inputs), measured (what
    the observer saw); estimate (the estimator's output); true_states (the
    truth in observer coordinates at the accepted samples); error_norm_ratio
    = ||T e(t)|| / ||T e(0)|| in the certificate's norm ||T e||.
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
    """A simulated plant: sample times [s], states, inputs, truth and measured signals."""

    t: np.ndarray
    X: np.ndarray
    U: np.ndarray
    true: Dict[str, np.ndarray]
    measured: Dict[str, np.ndarray]


def run_plant(plant: Plant, x0, inputs: Dict[str, Profile], load: Profile, duration: float,
              dt: float, sensors: SensorModel = SensorModel()) -> PlantRun:
    """Integrate the plant for ``duration`` [s], sampled every ``dt`` [s], and measure it.

    ``measured`` holds what a drive publishes: the position (quantised), the currents
    (with noise) and the applied voltages.
    """
    if not duration > 0 or not dt > 0:
        raise ValueError(f'simulate: duration {duration!r} and dt {dt!r} must be > 0')
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    sim = PlantSimulator(plant, x0, inputs, load, t0=0.0)
    X = np.vstack([sim.x[None], sim.advance(t[1:])]) if len(t) > 1 else sim.x[None]
    U = sim.input_values(t)
    true = plant.signals(X, U)
    true['load_torque'] = np.asarray(load(t), dtype=float) * np.ones(len(t))
    rng = np.random.default_rng(sensors.seed)
    names = ('position', 'armature_current', 'field_current') + plant.input_names
    measured = sensors.measure({k: v for k, v in true.items() if k in names}, rng)
    return PlantRun(t, X, U, true, measured)


def simulate(design: ObserverDesign, plant: Plant, x0, inputs: Dict[str, Profile],
             load: Profile, duration: float, dt: float, sensors: SensorModel = SensorModel(),
             limits: Limits = Limits(), known_load: bool = False,
             transform: Optional[np.ndarray] = None) -> SimulationResult:
    """Simulate plant and observer for ``duration`` [s] sampled every ``dt`` [s].

    The load torque reaches the observer only when ``known_load`` (a measured
    load); otherwise it is unknown to it (and estimated if the design asks).
    ``transform`` is the norm ||T e|| of the error ratio (default: the
    design's certificate norm).
    """
    run = run_plant(plant, x0, inputs, load, duration, dt, sensors)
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
