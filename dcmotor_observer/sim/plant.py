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

"""The simulated plant: the true motor with its drive, a disturbance and the sensors.

:class:`PlantSimulator` advances the true motor (eq. (20) / (27) / (32)):

* a smooth plant driven by voltage profiles is integrated by scipy's LSODA (stiff-safe),
  split at the profiles' jumps, so the truth is accurate to the solver's tolerances;
* anything else (Coulomb friction and stiction, a current or velocity drive, the live
  simulator node) is stepped with fixed RK4 substeps, friction handled per substep: a
  moving rotor feels the Coulomb torque of its direction and stops where its velocity
  would change sign; a rotor at rest stays stuck while the driving torque is within the
  breakaway torque (Karnopp's model).

A :class:`Drive` is what feeds the motor: the voltage profiles (the paper's setting), a
current-controlled drive (an ideal first-order current loop following a current
reference; R, L and the voltage do not matter and are not published), or a velocity
loop (PI on the encoder's finite difference, at the sample rate) around that current
loop. :class:`Disturbance` is a broadband torque the observer's model lacks.
:class:`SensorModel` turns the truth into what a drive measures: encoder quantisation,
Gaussian current noise and rare outliers; :class:`ModelNoise` is what the observer is
told it does not measure. A run of all of it: :mod:`.simulation`.
"""

from dataclasses import dataclass, field
import math
from typing import Dict, Optional

import numpy as np

from .profiles import Profile
from ..errors import FieldError
from ..model.physical import Plant

DRIVES = ('voltage', 'current', 'velocity')  # what the simulated drive commands


@dataclass(frozen=True)
class SensorModel:
    """What the drive measures: encoder counts per revolution (0: ideal) and current noise.

    current_noise_std [A]: noise on every current, with a lag-1 correlation
    current_noise_correlation (a moving average of two white samples: a drive's current
    sampling often gives a negative one); position_noise_std [rad]: white noise on the
    position before the encoder quantises it (interpolation errors, a stamp that jitters
    at speed); outlier_probability, outlier_std
    [A]: a sample's current gets an extra N(0, outlier_std) with that probability;
    typical_current, typical_field_current [A], typical_armature_voltage [V] (0: the
    standstill voltage Rt x typical_current): the operating point for noise
    linearisations; seed: of the noise generator (a run is reproducible).
    """

    encoder_counts_per_rev: int = 0
    current_noise_std: float = 0.0
    seed: int = 0
    typical_current: float = 1.0
    outlier_probability: float = 0.0
    outlier_std: float = 0.0
    typical_field_current: float = 1.0
    typical_armature_voltage: float = 0.0
    position_noise_std: float = 0.0
    current_noise_correlation: float = 0.0

    def __post_init__(self):
        """Check the values."""
        n = self.encoder_counts_per_rev
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise FieldError('SensorModel.encoder_counts_per_rev', n, 'must be an integer >= 0')
        rho = self.current_noise_correlation
        if not (isinstance(rho, (int, float)) and -0.5 < rho < 0.5):
            raise FieldError('SensorModel.current_noise_correlation', rho,
                             'must be in (-0.5, 0.5): the lag-1 correlation of a moving '
                             'average of two white samples')
        for name in ('current_noise_std', 'outlier_std', 'position_noise_std'):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise FieldError(f'SensorModel.{name}', v, 'must be a finite number >= 0')
        for name in ('typical_current', 'typical_field_current'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and math.isfinite(v)):
                raise FieldError(f'SensorModel.{name}', v, 'must be > 0')
        v = self.typical_armature_voltage
        if not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise FieldError('SensorModel.typical_armature_voltage', v, 'must be finite')
        if not 0.0 <= self.outlier_probability <= 1.0:
            raise FieldError('SensorModel.outlier_probability', self.outlier_probability,
                             'must be in [0, 1]')

    def quantum(self) -> float:
        """Return the encoder resolution [rad] (0 for an ideal encoder)."""
        return 0.0 if self.encoder_counts_per_rev == 0 else \
            2 * math.pi / self.encoder_counts_per_rev

    @property
    def moving_average(self) -> float:
        """Return b of the current noise e_k + b e_(k-1) whose lag-1 correlation is rho.

        rho = b / (1 + b^2), so b = (1 - sqrt(1 - 4 rho^2)) / (2 rho), |b| < 1.
        """
        rho = self.current_noise_correlation
        return 0.0 if rho == 0 else (1.0 - math.sqrt(1.0 - 4.0 * rho * rho)) / (2.0 * rho)

    def _current_noise(self, name: str, shape, rng: np.random.Generator,
                       memory: Optional[dict]) -> np.ndarray:
        """Return the current noise: std current_noise_std, lag-1 correlation as configured.

        ``memory`` carries the last white sample of each signal from call to call (a
        simulator that measures one sample at a time); None: this call's samples only.
        """
        e = rng.normal(0.0, 1.0, size=shape)
        b = self.moving_average
        if b:
            flat = np.atleast_1d(e)
            last = (memory or {}).get(name, 0.0)
            prev = np.concatenate([[last], flat[:-1]])
            if memory is not None:
                memory[name] = float(flat[-1])
            e = ((flat + b * prev) / math.sqrt(1.0 + b * b)).reshape(np.shape(e))
        return self.current_noise_std * e

    def measure(self, true: Dict[str, np.ndarray], rng: np.random.Generator,
                memory: Optional[dict] = None) -> Dict[str, np.ndarray]:
        """Return measured signals: the position (noise, quantised), currents (noise, outliers).

        ``memory``: a dict kept by a caller that measures one sample at a time, so that
        coloured current noise continues from the last call.
        """
        out = {}
        q = self.quantum()
        for name, v in true.items():
            v = np.asarray(v, dtype=float)
            if name == 'position':
                if self.position_noise_std > 0:
                    v = v + rng.normal(0.0, self.position_noise_std, size=v.shape)
                if q > 0:
                    v = np.floor(v / q) * q
            elif name.endswith('current'):
                if self.current_noise_std > 0:
                    v = v + self._current_noise(name, v.shape, rng, memory)
                if self.outlier_probability > 0 and self.outlier_std > 0:
                    hit = rng.random(size=v.shape) < self.outlier_probability
                    v = v + np.where(hit, rng.normal(0.0, self.outlier_std, size=v.shape), 0.0)
            out[name] = v
        return out


@dataclass(frozen=True)
class ModelNoise:
    """What the observer does not measure, as random walks (for auto tuning, prediction).

    torque_rate [N*m/sqrt(s)]: the unmodelled torque as a random walk (a load state follows
    it); current_rate [A/sqrt(s)]: the drive current (current_filtered); torque_noise
    [N*m*sqrt(s)]: a broadband unmodelled torque, as white noise.
    """

    torque_rate: float = 0.0
    current_rate: float = 0.0
    torque_noise: float = 0.0

    def __post_init__(self):
        """Check the values."""
        for name in ('torque_rate', 'current_rate', 'torque_noise'):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise FieldError(f'ModelNoise.{name}', v, 'must be a finite number >= 0')


@dataclass(frozen=True)
class Disturbance:
    """A broadband torque the observer's model does not have (what real drives show).

    std [N*m]: its RMS; bandwidth [Hz]: the corner of its first-order spectrum (an
    Ornstein-Uhlenbeck process, d' = -2 pi f d + noise). 0: none. Real servo drives show
    about 10 % of their Coulomb friction, broadband, not periodic in position.
    """

    std: float = 0.0
    bandwidth: float = 100.0

    def __post_init__(self):
        """Check the values."""
        for name, low in (('std', 0.0), ('bandwidth', None)):
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and math.isfinite(v) and \
                (v >= 0 if low is not None else v > 0)
            if not ok:
                raise FieldError(f'Disturbance.{name}', v,
                                 'must be a finite number ' + ('>= 0' if low is not None
                                                               else '> 0'))

    def step(self, d: float, h: float, rng: np.random.Generator) -> float:
        """Return the torque h [s] after d: the exact step of the process."""
        a = math.exp(-2.0 * math.pi * self.bandwidth * h)
        return a * d + self.std * math.sqrt(max(1.0 - a * a, 0.0)) * float(rng.normal())


@dataclass(frozen=True)
class Drive:
    """What feeds the motor: 'voltage' profiles, or a 'current' or 'velocity' drive.

    reference: the current reference [A] ('current') or velocity reference [rad/s]
    ('velocity'); current_loop_time_constant [s]: the ideal current loop; the velocity
    loop's PI crossover velocity_loop_bandwidth [rad/s] (integral corner a quarter of
    it); max_current [A]: the current limit.
    """

    mode: str = 'voltage'
    reference: Profile = field(default_factory=Profile)
    current_loop_time_constant: float = 3e-4
    velocity_loop_bandwidth: float = 190.0
    max_current: float = 4.0

    def __post_init__(self):
        """Check the mode and the numbers."""
        if self.mode not in DRIVES:
            raise FieldError('Drive.mode', self.mode, f'is not one of {", ".join(DRIVES)}')
        for name in ('current_loop_time_constant', 'velocity_loop_bandwidth', 'max_current'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise FieldError(f'Drive.{name}', v, 'must be > 0')


class PlantSimulator:
    """The true plant with its drive, advanced in time (see the module docstring).

    inputs: one :class:`Profile` per plant input (voltages [V]); load: the load torque
    profile [N*m]. ``command(name, value)`` overrides an input with a constant (a
    voltage command received on a topic).
    """

    def __init__(self, plant: Plant, x0, inputs: Dict[str, Profile], load: Profile,
                 t0: float = 0.0, drive: Drive = Drive(), rtol: float = 1e-9,
                 atol: float = 1e-12, disturbance: Disturbance = Disturbance(),
                 seed=0):
        """Start the plant at state x0 at time t0 [s].

        ``disturbance``: a broadband torque added to the load, drawn from a generator of
        its own (``seed``: an int or a sequence, as numpy takes it).
        """
        if drive.mode != 'voltage' and plant.params.kind != 'armature':
            raise FieldError('Drive.mode', drive.mode,
                             "needs motor.type armature (a series motor's torque does not "
                             'change sign with its current; a field motor is field controlled)')
        missing = [n for n in plant.input_names if n not in inputs] \
            if drive.mode == 'voltage' else []
        if missing:
            raise ValueError(f'simulator: no profile for input(s) {", ".join(missing)}')
        self.plant = plant
        self.x = np.asarray(x0, dtype=float).copy()
        if self.x.shape != (len(plant.state_names),) or not np.all(np.isfinite(self.x)):
            raise ValueError(f'simulator.initial state: {self.x.tolist()} needs '
                             f'{len(plant.state_names)} finite values '
                             f'({", ".join(plant.state_names)})')
        self.t = float(t0)
        self.inputs = dict(inputs)
        self.load = load
        self.drive = drive
        self.commands: Dict[str, float] = {}
        self.rtol, self.atol = rtol, atol
        w = self.x[plant.velocity_index]
        self.stuck = plant.params.has_coulomb_friction and w == 0.0
        self.current_reference = 0.0  # current and velocity drives
        self._integral = 0.0  # the velocity loop's integrator [A]
        self._last_measured: Optional[float] = None
        self.disturbance = disturbance
        self.torque_noise = 0.0  # the disturbance's present value [N*m]
        self._rng = np.random.default_rng(
            [*np.atleast_1d(seed).tolist(), 7919]) if disturbance.std > 0 else None
        if self._rng is not None:
            self.torque_noise = disturbance.std * float(self._rng.normal())

    def set_plant(self, plant: Plant) -> None:
        """Change the motor's parameters mid-run (same kind), keeping the state."""
        if plant.state_names != self.plant.state_names:
            raise ValueError('simulator: a new plant must have the same states')
        self.plant = plant

    @property
    def smooth(self) -> bool:
        """Return whether LSODA integrates it (voltage drive, no friction, no disturbance)."""
        return self.drive.mode == 'voltage' and not self.plant.params.has_coulomb_friction \
            and self._rng is None

    def command(self, name: str, value: float) -> None:
        """Hold input ``name`` at ``value`` from now on (instead of its profile)."""
        if name not in self.plant.input_names or self.drive.mode != 'voltage':
            raise ValueError(f'command: {name!r} is not a voltage input of this motor and '
                             f'drive ({", ".join(self.plant.input_names)}, drive '
                             f'{self.drive.mode})')
        if not math.isfinite(value):
            raise ValueError(f'command: {name} = {value!r} must be finite')
        self.commands[name] = float(value)

    def input_values(self, t) -> np.ndarray:
        """Return the voltage inputs at time(s) t as an N x r array (voltage drive)."""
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

    # ------------------------------------------------------------- the drive
    def control(self, t: float, measured_position: Optional[float], dt: float) -> None:
        """Update the drive's current reference at a sample (current or velocity drive).

        The velocity loop differences the measured position (what a drive does) and
        runs a PI with anti-windup at the sample rate.
        """
        d = self.drive
        if d.mode == 'current':
            self.current_reference = float(np.clip(d.reference(t), -d.max_current,
                                                   d.max_current))
        elif d.mode == 'velocity':
            if measured_position is None or self._last_measured is None:
                w_meas = 0.0
            else:
                w_meas = (measured_position - self._last_measured) / dt
            self._last_measured = measured_position
            p = self.plant.params
            kp = d.velocity_loop_bandwidth * p.J / p.torque_constant
            ki = kp * d.velocity_loop_bandwidth / 4.0
            err = float(d.reference(t)) - w_meas
            self._integral = float(np.clip(self._integral + ki * err * dt, -d.max_current,
                                           d.max_current))
            self.current_reference = float(np.clip(kp * err + self._integral, -d.max_current,
                                                   d.max_current))

    def _rhs(self, x: np.ndarray, t: float, MZ: float) -> np.ndarray:
        """Return x' for the drive: voltages as inputs, or the current loop."""
        if self.drive.mode == 'voltage':
            u = np.array([self.commands[n] if n in self.commands else float(self.inputs[n](t))
                          for n in self.plant.input_names])
            return self.plant.rhs(x, u, MZ)
        p = self.plant.params
        theta, i, w = x
        return np.array([w, (self.current_reference - i) / self.drive.current_loop_time_constant,
                         (p.torque_constant * i - p.Bv * w - MZ) / p.J])

    # ------------------------------------------------------------- stepping
    def step(self, t1: float, max_substep: float = 5e-5) -> np.ndarray:
        """Advance to t1 with RK4 substeps and Coulomb friction (see the module docstring).

        Substeps keep h * rho <= 0.25, rho the spectral radius of the Jacobian of the
        smooth dynamics (numerical), well inside RK4's stability region for the stiff
        electrical modes; with Coulomb friction they are also at most ``max_substep`` [s],
        the resolution of a stop or a breakaway.
        """
        h_total = t1 - self.t
        if h_total <= 0:
            return self.x.copy()
        x, t = self.x, self.t
        MZ0 = float(self.load(t))
        f0 = self._rhs(x, t, MZ0)
        eps = 1e-6 * (1.0 + np.abs(x))
        Jac = np.column_stack([(self._rhs(x + e, t, MZ0) - f0) / e[i]
                               for i, e in enumerate(np.diag(eps))])
        rho = float(np.max(np.abs(np.linalg.eigvals(Jac))))
        p = self.plant.params
        friction = p.has_coulomb_friction
        fine = friction or self._rng is not None  # a stop, a breakaway, a torque that moves
        n = max(1, int(math.ceil(h_total * rho / 0.25)),
                int(math.ceil(h_total / max_substep)) if fine else 1)
        h = h_total / n
        iw = self.plant.velocity_index
        for k in range(n):
            tk = t + k * h
            MZ = float(self.load(tk))
            if self._rng is not None:  # held over the substep, then stepped exactly
                MZ += self.torque_noise
                self.torque_noise = self.disturbance.step(self.torque_noise, h, self._rng)
            if friction:
                if self.stuck:
                    x0 = x.copy()
                    x0[iw] = 0.0
                    drive = p.J * self._rhs(x0, tk, MZ)[iw]  # torque that would accelerate
                    if abs(drive) <= p.breakaway(drive):
                        # stays at rest: the friction balances the drive exactly
                        x = self._rk4(x0, tk, h, MZ + drive)
                        x[iw], x[0] = 0.0, x0[0]  # rotor at rest: only the currents move
                        continue
                    self.stuck = False
                    direction = math.copysign(1.0, drive)
                else:
                    direction = math.copysign(1.0, x[iw])
                x_new = self._rk4(x, tk, h, MZ + p.coulomb(direction))
                if x_new[iw] * direction < 0:  # the friction stopped it within the substep
                    x_new[iw] = 0.0
                    self.stuck = True
                x = x_new
            else:
                x = self._rk4(x, tk, h, MZ)
        self.x, self.t = x, float(t1)
        return x.copy()

    def _rk4(self, x, t, h, MZ):
        f = self._rhs
        k1 = f(x, t, MZ)
        k2 = f(x + h / 2 * k1, t + h / 2, MZ)
        k3 = f(x + h / 2 * k2, t + h / 2, MZ)
        k4 = f(x + h * k3, t + h, MZ)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def advance(self, times) -> np.ndarray:
        """Integrate a smooth plant to each of the increasing times with LSODA."""
        from scipy.integrate import solve_ivp  # here only: its import takes 0.3-0.5 s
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
