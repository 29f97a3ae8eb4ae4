"""The paper's three DC motors: physical plants and their output-injection forms.

Each motor has

* a physical parameter set in SI units (:class:`MotorParameters`);
* the true nonlinear plant, eq. (20) / (27) / (32), used by the simulator;
* an :class:`ObserverModel`: the change of coordinates into output-injection
  form (1) and back, its A, B, C, Z, g, and the paper's gain structure
  (26) / (31) / (41) with the conditions under which it contracts.

A current-fed variant serves drives that expose position and current but not
voltage: the measured current is an input that drives the mechanical
subsystem, and only the position is an output.

Measured signals are named (all SI): ``position`` [rad], ``armature_current``
[A], ``field_current`` [A], ``armature_voltage`` [V], ``field_voltage`` [V],
``load_torque`` [N*m] (a known load, optional, default 0).
"""

from dataclasses import dataclass, fields
import math
from typing import Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .system import OutputInjectionSystem, zero_injection

MOTOR_TYPES = ('armature', 'series', 'field')
OBSERVER_MODELS = ('full', 'current_fed')

SIGNAL_UNITS = {
    'position': 'rad',
    'velocity': 'rad/s',
    'armature_current': 'A',
    'field_current': 'A',
    'armature_voltage': 'V',
    'field_voltage': 'V',
    'load_torque': 'N*m',
}


@dataclass(frozen=True)
class MotorParameters:
    """Physical motor data in SI units; symbols as in eq. (20).

    kind: 'armature' (separately excited or permanent magnet, armature
    controlled, eq. (21)), 'series' (eq. (27)) or 'field' (field controlled,
    eq. (32)).
    Rt [ohm], Lt [H]: armature resistance and inductance.
    Rw [ohm], Lw [H]: field resistance and inductance (series: the field
    winding in series with the armature; the model uses Rt + Rw, Lt + Lw).
    Laf [H] = Km * Lw: mutual inductance; torque = Laf * iw * it [N*m].
    iw [A]: constant field current of an armature-controlled motor.
    K [N*m/A]: torque constant Km * Lw * iw of an armature-controlled motor;
    when > 0 it is used directly (a permanent-magnet motor) and Laf, iw are
    ignored.
    J [kg*m^2]: rotor inertia; Bv [N*m*s/rad]: viscous friction.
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

    def __post_init__(self):
        """Check every value against its physical rule; name the offender."""
        if self.kind not in MOTOR_TYPES:
            raise ValueError(
                f'motor.type: {self.kind!r} is not one of {", ".join(MOTOR_TYPES)}')
        for f in fields(self):
            if f.name == 'kind':
                continue
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(
                    f'motor.{_PARAM_NAMES[f.name]}: {value!r} must be a finite number')
        positive = ['Lt', 'J']
        nonnegative = ['Rt', 'Bv', 'Rw', 'Lw', 'Laf', 'iw', 'K']
        if self.kind == 'field':
            positive += ['Rt', 'Rw', 'Lw', 'Laf']
        if self.kind == 'series':
            positive += ['Laf']
            if self.Rt + self.Rw <= 0:
                raise ValueError(
                    f'motor.armature_resistance + motor.field_resistance: {self.Rt + self.Rw!r} '
                    'must be > 0 (series motor, total resistance)')
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(
                    f'motor.{_PARAM_NAMES[name]}: {getattr(self, name)!r} must be > 0 '
                    f'({self.kind} motor)')
        for name in nonnegative:
            if getattr(self, name) < 0:
                raise ValueError(
                    f'motor.{_PARAM_NAMES[name]}: {getattr(self, name)!r} must be >= 0')
        if self.kind == 'armature' and self.torque_constant <= 0:
            raise ValueError(
                f'motor.torque_constant: {self.K!r} and motor.mutual_inductance * '
                f'motor.field_current: {self.Laf * self.iw!r}: one must be > 0 '
                '(armature-controlled motor needs a torque constant)')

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


# Parameter names as the config files spell them (the error messages use these).
_PARAM_NAMES = {
    'Rt': 'armature_resistance', 'Lt': 'armature_inductance', 'Rw': 'field_resistance',
    'Lw': 'field_inductance', 'Laf': 'mutual_inductance', 'iw': 'field_current',
    'K': 'torque_constant', 'J': 'inertia', 'Bv': 'viscous_friction',
}


# --------------------------------------------------------------------------- plants


@dataclass(frozen=True)
class Plant:
    """The true nonlinear motor, for simulation.

    state_names: physical states; input_names: voltages [V]. ``rhs(x, u, M_Z)``
    is eq. (20) / (27) / (32) with the load torque M_Z [N*m]. The field
    controlled plant also carries the position (theta' = omega), which the
    sensorless observer does not use but the simulator publishes as truth.
    """

    params: MotorParameters
    state_names: Tuple[str, ...]
    input_names: Tuple[str, ...]
    rhs: Callable[[np.ndarray, np.ndarray, float], np.ndarray]

    def signals(self, X: np.ndarray, U: np.ndarray) -> Dict[str, np.ndarray]:
        """Map plant states X (N x n) and inputs U (N x r) to the named signals."""
        out = {name: X[:, i] for i, name in enumerate(self.state_names)}
        for i, name in enumerate(self.input_names):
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
class ObserverModel:
    """A motor in output-injection coordinates, with its paper gain structure.

    ``system`` is the form (1) in observer coordinates s. ``signals`` lists the
    measured signals it needs. ``measurements(sig)`` maps named signal arrays
    to (Y, U, tau): outputs in s-coordinates, inputs, and the known load
    tau = M_Z / J [rad/s^2]. ``gain_matrix(free)`` is the paper's G with its
    free gains; ``conditions(free)`` its tuning conditions.
    """

    name: str
    params: MotorParameters
    system: OutputInjectionSystem
    signals: Tuple[str, ...]
    inputs: Tuple[str, ...]
    free_gain_names: Tuple[str, ...]
    paper_gains: Tuple[float, ...]
    equation: str
    velocity_index: int
    position_index: Optional[int]
    _measure: Callable = None
    _gains: Callable = None
    _conditions: Callable = None
    _physical: Callable = None
    _from_plant: Callable = None

    def measurements(self, sig: Dict[str, np.ndarray]
                     ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (Y, U, tau) in observer coordinates from named signal arrays."""
        cols = {k: np.asarray(v, dtype=float) for k, v in sig.items()}
        y, u = self._measure(cols, np)
        N = len(np.atleast_1d(cols[self.signals[0]]))
        Y = np.column_stack([np.broadcast_to(c, (N,)) for c in y])
        U = np.column_stack([np.broadcast_to(c, (N,)) for c in u])
        MZ = np.asarray(sig.get('load_torque', np.zeros(N)), dtype=float)
        return Y, U, np.broadcast_to(MZ, (N,)) / self.params.J

    def measure_one(self, sample: Dict[str, float]) -> Tuple[tuple, tuple, float]:
        """Return (y, u, tau) of one sample of plain floats (the live path)."""
        y, u = self._measure(sample, math)
        return tuple(y), tuple(u), sample.get('load_torque', 0.0) / self.params.J

    def gain_matrix(self, free) -> np.ndarray:
        """Return the paper's structured G for the free gains (eq. given by .equation)."""
        free = tuple(float(v) for v in free)
        if len(free) != len(self.free_gain_names):
            raise ValueError(
                f'observer.gains: {list(free)} has {len(free)} values; the {self.name} '
                f'structure {self.equation} takes {len(self.free_gain_names)} '
                f'({", ".join(self.free_gain_names)})')
        return self._gains(*free)

    def conditions(self, free) -> List[Condition]:
        """Return the tuning conditions of the structure at these free gains."""
        return self._conditions(*[float(v) for v in free])

    def physical(self, S: np.ndarray, sig: Dict[str, np.ndarray]) -> Dict[str, np.ndarray]:
        """Map estimates S (N x n, observer coordinates) back to physical signals."""
        return self._physical([S[:, i] for i in range(S.shape[1])],
                              {k: np.asarray(v, dtype=float) for k, v in sig.items()}, np)

    def physical_one(self, s: Sequence[float], sample: Dict[str, float]) -> Dict[str, float]:
        """Map one estimate (plain floats, observer coordinates) to physical signals."""
        return self._physical(s, sample, math)

    def from_plant(self, X: np.ndarray) -> np.ndarray:
        """Map true plant states X (N x n_plant) into observer coordinates."""
        return self._from_plant(np.atleast_2d(X))


def _col(values):
    return np.asarray(values, dtype=float).reshape(-1, 1)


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

    return ObserverModel('armature', p, system, ('position', 'armature_current',
                                                 'armature_voltage'),
                         ('armature_voltage',), ('g11', 'g22'), (1000.0, 0.0), 'eq. (26)',
                         2, 0, measure, gains, conditions, physical, lambda X: X[:, :3].copy())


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

    return ObserverModel('series', p, system, ('position', 'armature_current',
                                               'armature_voltage'),
                         ('armature_voltage',), ('g11', 'g22'), (200.0, 200.0), 'eq. (31)',
                         2, 0, measure, gains, conditions, physical, from_plant)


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
    return ObserverModel('field', p, system, ('armature_current', 'field_current',
                                              'armature_voltage', 'field_voltage'),
                         ('armature_voltage', 'field_voltage'), ('g11', 'g22'), (g11, g22),
                         'eq. (41)', 2, None, measure, gains, conditions, physical, from_plant)


def field_closed_form(p: MotorParameters, lambda3: Optional[float] = None) -> Tuple[float, float]:
    """Return Example 3's gains (g11, g22) for real, equal eigenvalues (NOTES.md).

    With G of (41) the eigenvalues are -b1 - g22 and the roots of
    (lambda - p)(lambda + c2) + a2^2 = 0, p = b1 - a1 - g11. They are a double
    real root at p = -c2 - 2|a2|, i.e. g11 = b1 - a1 + c2 + 2|a2|, placed at
    lambda = -(c2 + |a2|). ``lambda3`` [1/s] places the third eigenvalue
    (g22 = -lambda3 - b1); by default at the double root.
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


def _current_fed(p: MotorParameters) -> ObserverModel:
    k_J = {'armature': p.torque_constant / p.J}.get(p.kind, p.Laf / p.J)
    d = -p.Bv / p.J
    if p.kind == 'armature':
        g = zero_injection(2)
        B = _col([0, k_J])
        inputs = ('armature_current',)
    elif p.kind == 'series':
        def g(y, u, xp):
            return 0.0, k_J * u[0] * u[0]
        B = np.zeros((2, 1))
        inputs = ('armature_current',)
    else:
        def g(y, u, xp):
            return 0.0, k_J * u[0] * u[1]
        B = np.zeros((2, 2))
        inputs = ('armature_current', 'field_current')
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

    return ObserverModel('current_fed', p, system, ('position',) + inputs, inputs, ('g1',),
                         (1000.0,), 'G = [g1, 1]^T (analogue of (26))', 1, 0, measure,
                         gains, conditions, physical, from_plant)


def make_observer_model(p: MotorParameters, model: str = 'full') -> ObserverModel:
    """Return the output-injection model of motor p: 'full' (the paper) or 'current_fed'."""
    if model == 'current_fed':
        return _current_fed(p)
    if model != 'full':
        raise ValueError(
            f'observer.model: {model!r} is not one of {", ".join(OBSERVER_MODELS)}')
    return {'armature': _armature, 'series': _series, 'field': _field}[p.kind](p)
