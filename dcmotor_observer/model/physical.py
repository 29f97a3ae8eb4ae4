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

"""The paper's three DC motors as physical things: their data and the true plants.

* :class:`MotorParameters`: a motor's physical parameter set in SI units, with friction,
  each value checked against its physical rule;
* :func:`make_plant`: the true nonlinear plant, eq. (20) / (27) / (32) (:class:`Plant`),
  which the simulator integrates (Coulomb friction and stiction are handled by its
  integrator).

The observer's view of the same motors (the output-injection models) is
:mod:`dcmotor_observer.model.motors`, which also re-exports these names.
"""

from dataclasses import dataclass, fields
import math
from typing import Callable, Dict, Tuple

import numpy as np

from ..errors import FieldError

MOTOR_TYPES = ('armature', 'series', 'field')  # the motors (paper sections 3-5)


@dataclass(frozen=True)
class MotorParameters:
    """Physical motor data in SI units; symbols as in eq. (20).

    kind: 'armature' (separately excited or permanent magnet, armature controlled,
    eq. (21)), 'series' (eq. (27)) or 'field' (field controlled, eq. (32)).
    Rt [ohm], Lt [H]: armature resistance and inductance.
    Rw [ohm], Lw [H]: field resistance and inductance (series: the field winding in
    series with the armature; the model uses Rt + Rw, Lt + Lw).
    Laf [H] = Km * Lw: mutual inductance; torque = Laf * iw * it [N*m].
    iw [A]: constant field current of an armature-controlled motor.
    K [N*m/A]: torque constant Km * Lw * iw of an armature-controlled motor; when > 0 it
    is used directly (a permanent-magnet motor) and Laf, iw are ignored.
    J [kg*m^2]: rotor inertia; Bv [N*m*s/rad]: viscous friction.
    Fc_pos, Fc_neg [N*m]: Coulomb friction turning forward / backward; Fs [N*m]: the
    breakaway torque at rest (0: the Coulomb friction of the direction).
    """

    kind: str
    Rt: float
    Lt: float
    J: float
    Bv: float
    Rw: float = 0.0
    Lw: float = 0.0
    Laf: float = 0.0
    iw: float = 0.0
    K: float = 0.0
    Fc_pos: float = 0.0
    Fc_neg: float = 0.0
    Fs: float = 0.0

    def __post_init__(self):
        """Check every value against its physical rule; name the offender."""
        if self.kind not in MOTOR_TYPES:
            raise FieldError('MotorParameters.kind', self.kind,
                             f'is not one of {", ".join(MOTOR_TYPES)}')
        self._check_numbers()
        self._check_signs()
        self._check_scales()

    def _check_numbers(self) -> None:
        """Refuse a value that is not a finite number (a bool is not one)."""
        for f in fields(self):
            if f.name == 'kind':
                continue
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                    not math.isfinite(value):
                raise FieldError(f'MotorParameters.{f.name}', value, 'must be a finite number')

    def _check_signs(self) -> None:
        """Refuse a value of the wrong sign for this kind of motor (or no torque constant)."""
        positive = ['Lt', 'J']
        nonnegative = ['Rt', 'Bv', 'Rw', 'Lw', 'Laf', 'iw', 'K', 'Fc_pos', 'Fc_neg', 'Fs']
        if self.kind == 'field':
            positive += ['Rt', 'Rw', 'Lw', 'Laf']
        if self.kind == 'series':
            positive += ['Laf']
            if self.Rt + self.Rw <= 0:
                raise FieldError('MotorParameters.Rt', self.Rt,
                                 f'plus the field resistance {self.Rw!r} must be > 0 '
                                 '(series motor, total resistance)')
        for name in positive:
            if getattr(self, name) <= 0:
                raise FieldError(f'MotorParameters.{name}', getattr(self, name),
                                 f'must be > 0 ({self.kind} motor)')
        for name in nonnegative:
            if getattr(self, name) < 0:
                raise FieldError(f'MotorParameters.{name}', getattr(self, name),
                                 'must be >= 0')
        if self.kind == 'armature' and self.torque_constant <= 0:
            raise FieldError('MotorParameters.K', self.K,
                             f'and mutual_inductance * field_current = {self.Laf * self.iw!r}: '
                             'one must be > 0 (an armature-controlled motor needs a torque '
                             'constant)')

    def _check_scales(self) -> None:
        """Refuse magnitudes no physical motor has (beyond 1e+-150, sub-picosecond modes)."""
        for name in ('Rt', 'Lt', 'Rw', 'Lw', 'Laf', 'K', 'J', 'Bv'):
            v = getattr(self, name)
            if v and not 1e-150 < abs(v) < 1e150:
                raise FieldError(f'MotorParameters.{name}', v, 'is outside 1e-150 .. 1e150 '
                                 '(not a physical motor; rescale the units)')
        for a, b in (('Bv', 'J'), ('Rt', 'Lt')):
            ratio = getattr(self, a) / getattr(self, b)
            if not ratio < 1e12:
                raise FieldError(f'MotorParameters.{a}', getattr(self, a),
                                 f'/ {b} = {ratio:.3g} 1/s is beyond 1e12 1/s (a time '
                                 'constant below a picosecond)')

    @property
    def torque_constant(self) -> float:
        """Return K = Km Lw iw [N*m/A] (armature control); K itself if given."""
        return self.K if self.K > 0 else self.Laf * self.iw

    @property
    def R_total(self) -> float:
        """Return Rt + Rw [ohm], the series motor's resistance (27)."""
        return self.Rt + self.Rw

    @property
    def L_total(self) -> float:
        """Return Lt + Lw [H], the series motor's inductance (27)."""
        return self.Lt + self.Lw

    @property
    def has_coulomb_friction(self) -> bool:
        """Return whether the motor has Coulomb friction or stiction."""
        return bool(self.Fc_pos or self.Fc_neg or self.Fs)

    def breakaway(self, direction: float) -> float:
        """Return the torque [N*m] that starts the motor from rest in this direction."""
        fc = self.Fc_pos if direction > 0 else self.Fc_neg
        return max(self.Fs, fc)

    def coulomb(self, direction: float) -> float:
        """Return the signed Coulomb friction torque [N*m] while moving in a direction."""
        return self.Fc_pos if direction > 0 else -self.Fc_neg

    def torque(self, it, iw=None, xp=math):
        """Return the motor torque [N*m] for armature current it (and field current iw)."""
        if self.kind == 'armature':
            return self.torque_constant * it
        if self.kind == 'series':
            return self.Laf * it * it
        return self.Laf * iw * it

    def paper_coefficients(self) -> Dict[str, float]:
        """Return the paper's coefficients of (21), (27) or (32) for this motor."""
        if self.kind == 'armature':
            K = self.torque_constant
            return {'a': -self.Rt / self.Lt, 'b': -K / self.Lt, 'c': K / self.J,
                    'd': -self.Bv / self.J}
        if self.kind == 'series':
            L = self.L_total
            return {'a1': self.R_total / L, 'a2': self.Laf / L, 'b1': 1.0 / L,
                    'c1': self.Laf / self.J, 'c2': self.Bv / self.J}
        return {'a1': self.Rt / self.Lt, 'a2': self.Laf / self.Lt, 'b1': self.Rw / self.Lw,
                'c1': self.Laf / self.J, 'c2': self.Bv / self.J}


# --------------------------------------------------------------------------- plants


@dataclass(frozen=True)
class Plant:
    """The true nonlinear motor, for simulation.

    state_names: physical states (position first, velocity last); input_names: voltages
    [V]. ``rhs(x, u, MZ)`` is eq. (20) / (27) / (32) with the load torque MZ [N*m]
    (viscous friction included; Coulomb friction is added to MZ by the integrator).
    The field-controlled plant also carries the position (theta' = omega), which the
    sensorless observer does not use but the simulator publishes as truth.
    """

    params: MotorParameters
    state_names: Tuple[str, ...]
    input_names: Tuple[str, ...]
    rhs: Callable[[np.ndarray, np.ndarray, float], np.ndarray]

    @property
    def velocity_index(self) -> int:
        """Return the index of the velocity state (the last)."""
        return len(self.state_names) - 1

    def signals(self, X: np.ndarray, U: np.ndarray) -> Dict[str, np.ndarray]:
        """Map plant states X (N x n) and inputs U (N x r) to the named signals."""
        out = {name: X[:, i] for i, name in enumerate(self.state_names)}
        for i, name in zip(range(np.shape(U)[1]), self.input_names):
            out[name] = U[:, i]
        return out


def make_plant(p: MotorParameters) -> Plant:
    """Return the nonlinear plant of motor p: eq. (20)/(21), (27) or (32)."""
    if p.kind == 'armature':
        K = p.torque_constant

        def rhs(x, u, MZ):
            theta, i, w = x
            return np.array([w, (u[0] - p.Rt * i - K * w) / p.Lt,
                             (K * i - p.Bv * w - MZ) / p.J])
        return Plant(p, ('position', 'armature_current', 'velocity'),
                     ('armature_voltage',), rhs)
    if p.kind == 'series':
        L, R = p.L_total, p.R_total

        def rhs(x, u, MZ):
            theta, i, w = x
            return np.array([w, (u[0] - R * i - p.Laf * i * w) / L,
                             (p.Laf * i * i - p.Bv * w - MZ) / p.J])
        return Plant(p, ('position', 'armature_current', 'velocity'),
                     ('armature_voltage',), rhs)

    def rhs(x, u, MZ):
        theta, it, iw, w = x
        return np.array([w, (u[0] - p.Rt * it - p.Laf * iw * w) / p.Lt,
                         (u[1] - p.Rw * iw) / p.Lw,
                         (p.Laf * iw * it - p.Bv * w - MZ) / p.J])
    return Plant(p, ('position', 'armature_current', 'field_current', 'velocity'),
                 ('armature_voltage', 'field_voltage'), rhs)
