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

"""The paper's three DC motors: physical data, true plants, and output-injection models.

Each motor has

* a physical parameter set in SI units (:class:`MotorParameters`), with friction, and
  the true nonlinear plant, eq. (20) / (27) / (32) (:func:`make_plant`), which the
  simulator integrates: both in :mod:`dcmotor_observer.model.physical`, importable from
  here too;
* :class:`ObserverModel` s (this module): the change of coordinates into the
  output-injection form (1) and back (:class:`SignalMaps`), A, B, C, Z, g, and a gain
  structure (:class:`GainStructure`: the paper's (26) / (31) / (41) with the conditions
  under which it contracts).

Three observer models (``observer.model``):

``full``
    the paper's: position (or both currents, field motor) measured, voltages as inputs.
``current_fed``
    for drives that report position and current but no voltage: the measured current
    drives the mechanics as an exact input; only the position is an output.
``current_filtered``
    also without voltage, for noisy currents: the motor's acceleration
    a_m = torque(i) / J is a state (a random walk) that the current measures with
    noise, z = torque(i_measured) / J. The observer weighs the current against the
    position instead of trusting it as exact (docs/tuning.md).

Measured signals are named (all SI): ``position`` [rad], ``armature_current`` [A],
``field_current`` [A], ``armature_voltage`` [V], ``field_voltage`` [V], ``load_torque``
[N*m] (a known load, optional, default 0).
"""

from dataclasses import dataclass
import math
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .physical import make_plant, MOTOR_TYPES, MotorParameters, Plant
from .system import OutputInjectionSystem, zero_injection
from ..errors import FieldError

# MOTOR_TYPES, MotorParameters, Plant and make_plant are .physical's, re-exported
__all__ = ['Condition', 'GainStructure', 'MOTOR_TYPES', 'MotorParameters', 'NoiseMaps',
           'OBSERVER_MODELS', 'ObserverModel', 'Plant', 'SignalMaps', 'field_closed_form',
           'make_observer_model', 'make_plant']

OBSERVER_MODELS = ('full', 'current_fed', 'current_filtered')  # see ObserverModel


# --------------------------------------------------------------------- observer models


@dataclass(frozen=True)
class Condition:
    """One tuning condition of a gain structure, e.g. 'g11 > 0'; margin > 0 holds."""

    text: str
    margin: float

    @property
    def holds(self) -> bool:
        """Return True when the condition is met, strictly."""
        return self.margin > 0


@dataclass(frozen=True)
class GainStructure:
    """A structured gain matrix: its free gains, the paper's values, and its conditions.

    ``matrix(*free)`` returns G (n x m); ``conditions(*free)`` the conditions under
    which A - GC contracts in the spectral norm (empty when there is no closed form).
    """

    names: Tuple[str, ...]
    paper: Tuple[float, ...]
    equation: str
    matrix: Callable[..., np.ndarray]
    conditions: Callable[..., List[Condition]]


@dataclass(frozen=True)
class SignalMaps:
    """Physical signals <-> observer coordinates, written once in column form.

    Each map takes ``xp``: numpy for arrays of N samples, ``math`` for one sample of
    plain floats, so one formula serves the batch and the live path.
    ``measure(sig, xp) -> (y columns, u columns)``; ``physical(s, sig, xp) -> dict``
    (the estimate in physical units); ``from_plant(X)``: true plant states -> observer
    coordinates (for the simulation's error).
    """

    measure: Callable
    physical: Callable
    from_plant: Callable


@dataclass(frozen=True)
class NoiseMaps:
    """How sensor noise reaches the observer (for the noise prediction and tuning).

    ``output_std(sensors)``: the std of each output's noise in observer coordinates
    (per sample); ``input_effect(sensors)``: n x r, the change of x' per unit input
    noise, times that noise's std (current noise of current-fed inputs; voltages are
    exact); ``process(sensors, model_noise)``: the continuous process-noise intensity
    (n x n) of the model's own random-walk states (current_filtered's a_m);
    ``output_jacobian(sensors)``: dg/dy (n x m) at a typical operating point (standstill
    at the typical current), how output noise also enters through g (None: g does not
    depend on y).
    """

    output_std: Callable
    input_effect: Callable
    process: Callable
    output_jacobian: Optional[Callable] = None


@dataclass(frozen=True)
class ObserverModel:
    """A motor in output-injection coordinates, with its gain structure and maps.

    ``system`` is the form (1) in observer coordinates s; ``signals`` lists the measured
    signals it needs, ``inputs`` those that enter as inputs u; ``input_hold``: 'zoh' for
    voltages (a digital drive holds its command over a sample period), 'foh' for
    measured currents (continuous signals, taken linear between samples).
    """

    name: str
    params: MotorParameters
    system: OutputInjectionSystem
    signals: Tuple[str, ...]
    inputs: Tuple[str, ...]
    structure: GainStructure
    maps: SignalMaps
    noise: NoiseMaps
    velocity_index: int
    position_index: Optional[int]
    input_hold: str = 'foh'

    @property
    def free_gain_names(self) -> Tuple[str, ...]:
        """Return the names of the structure's free gains."""
        return self.structure.names

    @property
    def paper_gains(self) -> Tuple[float, ...]:
        """Return the structure's example gains (the paper's where it has them)."""
        return self.structure.paper

    @property
    def equation(self) -> str:
        """Return where the structure comes from, e.g. 'eq. (26)'."""
        return self.structure.equation

    def measurements(self, sig: Dict[str, np.ndarray]
                     ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (Y, U, tau) in observer coordinates from named signal arrays."""
        cols = {k: np.asarray(v, dtype=float) for k, v in sig.items()}
        with np.errstate(all='ignore'):
            y, u = self.maps.measure(cols, np)
        N = len(np.atleast_1d(cols[self.signals[0]]))
        Y = np.column_stack([np.broadcast_to(c, (N,)) for c in y])
        U = np.column_stack([np.broadcast_to(c, (N,)) for c in u]) if u else np.empty((N, 0))
        MZ = np.asarray(sig.get('load_torque', np.zeros(N)), dtype=float)
        return Y, U, np.broadcast_to(MZ, (N,)) / self.params.J

    def measure_one(self, sample: Dict[str, float]) -> Tuple[tuple, tuple, float]:
        """Return (y, u, tau) of one sample of plain floats (the live path)."""
        y, u = self.maps.measure(sample, math)
        return tuple(y), tuple(u), sample.get('load_torque', 0.0) / self.params.J

    def gain_matrix(self, free) -> np.ndarray:
        """Return the structured G for the free gains (eq. given by .equation)."""
        free = tuple(float(v) for v in free)
        if len(free) != len(self.free_gain_names):
            raise FieldError('ObserverDesign.gains', list(free),
                             f'has {len(free)} values; the {self.name} structure '
                             f'{self.equation} takes {len(self.free_gain_names)} '
                             f'({", ".join(self.free_gain_names)})')
        return self.structure.matrix(*free)

    def conditions(self, free) -> List[Condition]:
        """Return the tuning conditions of the structure at these free gains."""
        return self.structure.conditions(*[float(v) for v in free])

    def physical(self, S: np.ndarray, sig: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
        """Map estimates S (N x n, observer coordinates) back to physical signals."""
        with np.errstate(all='ignore'):
            return self.maps.physical([S[:, i] for i in range(S.shape[1])],
                                      {k: np.asarray(v, dtype=float) for k, v in sig.items()},
                                      np)

    def physical_one(self, s: Sequence[float], sample: Dict[str, float]) -> Dict[str, float]:
        """Map one estimate (plain floats, observer coordinates) to physical signals."""
        return self.maps.physical(s, sample, math)

    def from_plant(self, X: np.ndarray) -> np.ndarray:
        """Map true plant states X (N x n_plant) into observer coordinates."""
        return self.maps.from_plant(np.atleast_2d(X))


def _col(values):
    return np.asarray(values, dtype=float).reshape(-1, 1)


def _quantum_std(sensors) -> float:
    """Return the std [rad] of the position's noise (a floor of 1e-12 rad).

    The encoder's quantisation q / sqrt(12) and sensors.position_noise_std, independent.
    """
    return max(math.hypot(sensors.quantum() / math.sqrt(12.0), sensors.position_noise_std),
               1e-12)


def _no_process(n):
    def process(sensors, model_noise):
        return np.zeros((n, n))
    return process


def _armature(p: MotorParameters) -> ObserverModel:
    k = p.paper_coefficients()
    a, b, c, d = k['a'], k['b'], k['c'], k['d']
    system = OutputInjectionSystem(
        A=[[0, 0, 1], [0, a, b], [0, c, d]], B=_col([0, 1 / p.Lt, 0]),
        C=[[1, 0, 0], [0, 1, 0]], Z=_col([0, 0, -1]), g_columns=zero_injection(3),
        state_names=('position', 'armature_current', 'velocity'),
        output_names=('position', 'armature_current'), input_names=('armature_voltage',),
        state_units=('rad', 'A', 'rad/s'))

    def measure(sig, xp):
        return (sig['position'], sig['armature_current']), (sig['armature_voltage'],)

    def gains(g11, g22):
        return np.array([[g11, 0], [0, g22], [1, b + c]])

    def conditions(g11, g22):
        return [Condition('g11 > 0', g11), Condition(f'g22 > a = -Rt/Lt = {a:.6g}', g22 - a),
                Condition(f'Bv/J > 0 (motor friction, d = {d:.6g})', -d)]

    def physical(s, sig, xp):
        return {'position': s[0], 'armature_current': s[1], 'velocity': s[2]}

    noise = NoiseMaps(lambda s: [_quantum_std(s), s.current_noise_std],
                      lambda s: np.zeros((3, 1)), _no_process(3))
    return ObserverModel(
        'armature', p, system, ('position', 'armature_current', 'armature_voltage'),
        ('armature_voltage',),
        GainStructure(('g11', 'g22'), (1000.0, 0.0), 'eq. (26)', gains, conditions),
        SignalMaps(measure, physical, lambda X: X[:, :3].copy()), noise, 2, 0, 'zoh')


def _series(p: MotorParameters) -> ObserverModel:
    k = p.paper_coefficients()
    a1, a2, b1, c1, c2 = k['a1'], k['a2'], k['b1'], k['c1'], k['c2']

    def g(y, u, xp):
        # eq. (28): g(s2, u) = [0, -a1 + b1 u / exp(s2), c1 exp(s2)^2]; u carries u * sign(i)
        e = xp.exp(y[1])
        return 0.0, -a1 + b1 * u[0] / e, c1 * e * e

    system = OutputInjectionSystem(
        A=[[0, 0, 1], [0, 0, -a2], [0, 0, -c2]], B=np.zeros((3, 1)),
        C=[[1, 0, 0], [0, 1, 0]], Z=_col([0, 0, -1]), g_columns=g,
        state_names=('position', 'log_current', 'velocity'),
        output_names=('position', 'log_current'), input_names=('armature_voltage',),
        state_units=('rad', 'ln(A)', 'rad/s'))

    def measure(sig, xp):
        i = sig['armature_current']
        # s2 = ln|i|: d/dt ln|i| = i'/i for either sign, so the sign of i moves into u.
        return (sig['position'], xp.log(abs(i))), (sig['armature_voltage'] * xp.copysign(1.0, i),)

    def gains(g11, g22):
        return np.array([[g11, 0], [0, g22], [1, -a2]])

    def conditions(g11, g22):
        return [Condition('g11 > 0', g11), Condition('g22 > 0', g22),
                Condition(f'Bv/J > 0 (motor friction, c2 = {c2:.6g})', c2)]

    def physical(s, sig, xp):
        return {'position': s[0],
                'armature_current': xp.copysign(xp.exp(s[1]), sig['armature_current']),
                'velocity': s[2]}

    def from_plant(X):
        return np.column_stack([X[:, 0], np.log(np.abs(X[:, 1])), X[:, 2]])

    def jacobian(s):
        # dg/ds2 at |i| = typical, u = R i (standstill): [0, -b1 u / i, 2 c1 i^2]
        i = s.typical_current
        return np.array([[0.0, 0.0], [0.0, -a1], [0.0, 2.0 * c1 * i * i]])

    # noise of ln|i| ~ sigma_i / |i| at the typical current
    noise = NoiseMaps(lambda s: [_quantum_std(s), s.current_noise_std / s.typical_current],
                      lambda s: np.zeros((3, 1)), _no_process(3), jacobian)
    return ObserverModel(
        'series', p, system, ('position', 'armature_current', 'armature_voltage'),
        ('armature_voltage',),
        GainStructure(('g11', 'g22'), (200.0, 200.0), 'eq. (31)', gains, conditions),
        SignalMaps(measure, physical, from_plant), noise, 2, 0, 'zoh')


def _field_noise(p: MotorParameters, a1: float, b1: float, c1: float) -> NoiseMaps:
    """Return how the field motor's current noise reaches its observer (both currents noisy)."""
    def output_std(s):
        # s1 = it/iw with both currents noisy: d s1 = (d it - s1 d iw) / iw at the typical
        # currents it, iw
        s1, s2 = s.typical_current / s.typical_field_current, s.typical_field_current
        return [math.hypot(1.0, s1) * s.current_noise_std / s2, s.current_noise_std]

    def jacobian(s):
        # dg/d(s1, s2) at the typical currents and armature voltage U, the field current
        # steady (v2 = b1 s2): dg1/ds1 = -v2/s2, dg1/ds2 = -(v1 - s1 v2)/s2^2 with
        # v1 = U/Lt; at standstill U = Rt it (v1 = a1 s1 s2). At speed v1/s2^2 dominates:
        # the armature voltage over a noisy field current.
        s1, s2 = s.typical_current / s.typical_field_current, s.typical_field_current
        v1 = s.typical_armature_voltage / p.Lt if s.typical_armature_voltage else a1 * s1 * s2
        return np.array([[-b1, -(v1 - b1 * s1 * s2) / (s2 * s2)], [0.0, 0.0],
                         [c1 * s2 * s2, 2.0 * c1 * s1 * s2]])

    return NoiseMaps(output_std, lambda s: np.zeros((3, 2)), _no_process(3), jacobian)


def _field(p: MotorParameters) -> ObserverModel:
    k = p.paper_coefficients()
    a1, a2, b1, c1, c2 = k['a1'], k['a2'], k['b1'], k['c1'], k['c2']

    def g(y, u, xp):
        # eq. (36) with v1 = ut / Lt, v2 = uw / Lw
        s1, s2 = y[0], y[1]
        v1, v2 = u[0] / p.Lt, u[1] / p.Lw
        return v1 / s2 - s1 * v2 / s2, v2, c1 * s1 * s2 * s2

    system = OutputInjectionSystem(
        A=[[b1 - a1, 0, -a2], [0, -b1, 0], [0, 0, -c2]], B=np.zeros((3, 2)),
        C=[[1, 0, 0], [0, 1, 0]], Z=_col([0, 0, -1]), g_columns=g,
        state_names=('current_ratio', 'field_current', 'velocity'),
        output_names=('current_ratio', 'field_current'),
        input_names=('armature_voltage', 'field_voltage'),
        state_units=('1', 'A', 'rad/s'))

    def measure(sig, xp):
        it, iw = sig['armature_current'], sig['field_current']
        # eq. (33): s1 = it / iw, s2 = iw
        return (it / iw, iw), (sig['armature_voltage'], sig['field_voltage'])

    def gains(g11, g22):
        return np.array([[g11, 0], [0, g22], [-a2, 0]])

    def conditions(g11, g22):
        return [Condition(f'g11 > b1 - a1 = {b1 - a1:.6g}', g11 - (b1 - a1)),
                Condition(f'g22 > -b1 = {-b1:.6g}', g22 + b1),
                Condition(f'Bv/J > 0 (motor friction, c2 = {c2:.6g})', c2)]

    def physical(s, sig, xp):
        return {'armature_current': s[0] * s[1], 'field_current': s[1], 'velocity': s[2]}

    def from_plant(X):
        return np.column_stack([X[:, 1] / X[:, 2], X[:, 2], X[:, 3]])

    g11, g22 = field_closed_form(p)
    return ObserverModel(
        'field', p, system,
        ('armature_current', 'field_current', 'armature_voltage', 'field_voltage'),
        ('armature_voltage', 'field_voltage'),
        GainStructure(('g11', 'g22'), (g11, g22), 'eq. (41)', gains, conditions),
        SignalMaps(measure, physical, from_plant), _field_noise(p, a1, b1, c1), 2, None, 'zoh')


def field_closed_form(p: MotorParameters, lambda3: Optional[float] = None) -> Tuple[float, float]:
    """Return Example 3's gains (g11, g22) for real, equal eigenvalues (docs/derivations.md).

    With G of (41) the eigenvalues are -b1 - g22 and the roots of
    (lambda - p)(lambda + c2) + a2^2 = 0, p = b1 - a1 - g11. They are a double real root
    at p = -c2 - 2|a2|, i.e. g11 = b1 - a1 + c2 + 2|a2|, placed at lambda = -(c2 + |a2|).
    ``lambda3`` [1/s] places the third eigenvalue (g22 = -lambda3 - b1); by default at
    the double root.
    """
    k = p.paper_coefficients() if p.kind == 'field' else MotorParameters(
        'field', p.Rt, p.Lt, p.J, p.Bv, p.Rw, p.Lw, p.Laf).paper_coefficients()
    a1, a2, b1, c2 = k['a1'], k['a2'], k['b1'], k['c2']
    g11 = b1 - a1 + c2 + 2 * abs(a2)
    if lambda3 is None:
        lambda3 = -(c2 + abs(a2))
    if lambda3 >= 0:
        raise ValueError(f'lambda3: {lambda3!r} must be < 0')
    return g11, -lambda3 - b1


def _torque_per_inertia(p: MotorParameters):
    """Return (inputs, torque/J as a function of the current columns, its sensitivity).

    The sensitivity is |d(torque/J)/d(current)| at the typical current, per input: how
    current noise becomes acceleration noise.
    """
    if p.kind == 'armature':
        k = p.torque_constant / p.J

        def f(u, xp):
            return k * u[0]
        return ('armature_current',), f, lambda s: [k]
    k = p.Laf / p.J
    if p.kind == 'series':
        def f(u, xp):
            return k * u[0] * u[0]
        return ('armature_current',), f, lambda s: [2.0 * k * s.typical_current]

    def f(u, xp):
        return k * u[0] * u[1]
    return ('armature_current', 'field_current'), f, \
        lambda s: [k * s.typical_field_current, k * s.typical_current]


def _current_fed(p: MotorParameters) -> ObserverModel:
    d = -p.Bv / p.J
    inputs, accel, sens = _torque_per_inertia(p)
    if p.kind == 'armature':
        g = zero_injection(2)
        B = _col([0, p.torque_constant / p.J])
    else:
        def g(y, u, xp):
            return 0.0, accel(u, xp)
        B = np.zeros((2, len(inputs)))
    system = OutputInjectionSystem(
        A=[[0, 1], [0, d]], B=B, C=[[1, 0]], Z=_col([0, -1]), g_columns=g,
        state_names=('position', 'velocity'), output_names=('position',),
        input_names=inputs, state_units=('rad', 'rad/s'))

    def measure(sig, xp):
        return (sig['position'],), tuple(sig[name] for name in inputs)

    def gains(g1):
        # The analogue of (26): G = [g1, 1]^T makes A - GC = [[-g1, 1], [-1, d]],
        # Q = diag(-g1, d).
        return np.array([[g1], [1.0]])

    def conditions(g1):
        return [Condition('g1 > 0', g1), Condition(f'Bv/J > 0 (motor friction, d = {d:.6g})',
                                                   -d)]

    def physical(s, sig, xp):
        return {'position': s[0], 'velocity': s[1]}

    def from_plant(X):
        return np.column_stack([X[:, 0], X[:, -1]])

    def input_effect(s):
        E = np.zeros((2, len(inputs)))
        E[1, :] = np.asarray(sens(s)) * s.current_noise_std
        return E

    return ObserverModel(
        'current_fed', p, system, ('position',) + inputs, inputs,
        GainStructure(('g1',), (1000.0,), 'G = [g1, 1]^T (analogue of (26))', gains,
                      conditions),
        SignalMaps(measure, physical, from_plant),
        NoiseMaps(lambda s: [_quantum_std(s)], input_effect, _no_process(2)), 1, 0)


def _current_filtered(p: MotorParameters) -> ObserverModel:
    """Position and motor acceleration a_m = torque(i)/J, both measured (a_m noisily)."""
    d = -p.Bv / p.J
    inputs, accel, sens = _torque_per_inertia(p)
    system = OutputInjectionSystem(
        A=[[0, 1, 0], [0, d, 1], [0, 0, 0]], B=np.zeros((3, 0)), C=[[1, 0, 0], [0, 0, 1]],
        Z=_col([0, -1, 0]), g_columns=zero_injection(3),
        state_names=('position', 'velocity', 'motor_accel'),
        output_names=('position', 'motor_accel'), input_names=(),
        state_units=('rad', 'rad/s', 'rad/s^2'))

    def measure(sig, xp):
        return (sig['position'], accel(tuple(sig[name] for name in inputs), xp)), ()

    def gains(g1, g2):
        # a structure of the (26) kind: A - GC = [[-g1, 1, 0], [-1, d, 1], [0, 0, -g2]]
        return np.array([[g1, 0.0], [1.0, 0.0], [0.0, g2]])

    def conditions(g1, g2):
        return [Condition('g1 > 0', g1), Condition('g2 > 0', g2),
                Condition(f'Bv/J > 0 (motor friction, d = {d:.6g})', -d)]

    def physical(s, sig, xp):
        out = {'position': s[0], 'velocity': s[1]}
        if p.kind == 'armature':
            out['armature_current'] = s[2] * p.J / p.torque_constant
        return out

    def from_plant(X):
        # a_m from the true currents: armature/series X[:, 1]; field X[:, 1] (it), X[:, 2]
        cur = (X[:, 1],) if len(inputs) == 1 else (X[:, 1], X[:, 2])
        return np.column_stack([X[:, 0], X[:, -1], accel(cur, np)])

    def output_std(s):
        return [_quantum_std(s), float(np.hypot.reduce(np.asarray(sens(s)))) *
                s.current_noise_std]

    def process(s, model_noise):
        Q = np.zeros((3, 3))
        # the drive's current as a random walk: a_m' = (d a_m / d i) w, |w| ~ current_rate
        Q[2, 2] = (float(np.hypot.reduce(np.asarray(sens(s)))) * model_noise.current_rate) ** 2
        return Q

    return ObserverModel(
        'current_filtered', p, system, ('position',) + inputs, (),
        GainStructure(('g1', 'g2'), (1000.0, 100.0),
                      'G = [[g1, 0], [1, 0], [0, g2]] (analogue of (26))', gains, conditions),
        SignalMaps(measure, physical, from_plant),
        NoiseMaps(output_std, lambda s: np.zeros((3, 0)), process), 1, 0)


def make_observer_model(p: MotorParameters, model: str = 'full') -> ObserverModel:
    """Return the output-injection model of motor p for ``observer.model``."""
    if model == 'current_fed':
        return _current_fed(p)
    if model == 'current_filtered':
        return _current_filtered(p)
    if model != 'full':
        raise FieldError('ObserverDesign.model', model,
                         f'is not one of {", ".join(OBSERVER_MODELS)}')
    return {'armature': _armature, 'series': _series, 'field': _field}[p.kind](p)
