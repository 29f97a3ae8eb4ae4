"""One configuration schema: ROS 2 parameter files <-> validated objects.

The files in ``config/`` are ROS 2 parameter files::

    /**:
      ros__parameters:
        motor:
          type: armature
          armature_resistance: 1.0
        observer:
          gains: [1000.0, 0.0]

The node declares every parameter of :data:`SCHEMA` (with its description,
unit and range) and ROS loads the file; the CLI and the replay tool read the
same file with :func:`load_params_file`. Both hand the flat ``name -> value``
dict to :func:`build`, so a file means the same thing everywhere. Types are
checked as strictly as ROS checks them: a double parameter given as an
integer (``1000`` rather than ``1000.0``) is refused by ROS, so it is refused
here too, with the fix in the message.
"""

from dataclasses import dataclass, replace
import functools
import math
from typing import Any, Dict, Optional, Tuple

import yaml

from .design import ObserverDesign
from .estimator import Limits
from .motors import make_observer_model, make_plant, MOTOR_TYPES, MotorParameters, \
    OBSERVER_MODELS
from .profiles import Profile, PROFILE_KINDS
from .simulation import SensorModel
from .tuning import auto_tune, closed_form_gains

TUNINGS = ('paper', 'manual', 'closed_form', 'auto')
NORMS = ('spectral', 'weighted', 'lyapunov')
INF = float('inf')


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, type (float, int, bool, str, list of float), default, unit, rule."""

    name: str
    type: type
    default: Any
    unit: str
    description: str
    low: float = -INF
    high: float = INF
    choices: Tuple[str, ...] = ()
    low_open: bool = False
    runtime: bool = True

    def rule(self) -> str:
        """Return the valid range in words."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.type in (float, int):
            lo = ('> ' if self.low_open else '>= ') + f'{self.low:g}' if self.low > -INF else ''
            hi = f'<= {self.high:g}' if self.high < INF else ''
            return ' and '.join(x for x in (lo, hi) if x) or 'any finite number'
        return {bool: 'true or false', list: 'a list of floating-point numbers',
                str: 'a string'}[self.type]


def _p(name, typ, default, unit, desc, low=-INF, high=INF, choices=(), low_open=False,
       runtime=True):
    return ParamSpec(name, typ, default, unit, desc, low, high, tuple(choices), low_open,
                     runtime)


def _profile(prefix, unit, what, offset=0.0, kind='constant'):
    return [
        _p(f'{prefix}.profile', str, kind, '', f'{what}: profile shape', choices=PROFILE_KINDS),
        _p(f'{prefix}.offset', float, offset, unit, f'{what}: constant part'),
        _p(f'{prefix}.amplitude', float, 0.0, unit, f'{what}: amplitude of the shape'),
        _p(f'{prefix}.frequency', float, 1.0, 'Hz', f'{what}: frequency (square, sine)',
           low=0.0, low_open=True),
        _p(f'{prefix}.step_time', float, 0.0, 's', f'{what}: time the shape starts', low=0.0),
    ]


_SPECS = [
    # motor: physical parameters, eq. (20); defaults: CTMS permanent-magnet motor
    _p('motor.type', str, 'armature', '', 'motor kind: armature (armature controlled, '
       'separately excited or permanent magnet, eq. (21)), series (eq. (27)), field (field '
       'controlled, sensorless, eq. (32))', choices=MOTOR_TYPES, runtime=False),
    _p('motor.armature_resistance', float, 1.0, 'ohm', 'Rt, armature resistance', low=0.0),
    _p('motor.armature_inductance', float, 0.5, 'H', 'Lt, armature inductance', low=0.0,
       low_open=True),
    _p('motor.field_resistance', float, 0.0, 'ohm', 'Rw, field resistance', low=0.0),
    _p('motor.field_inductance', float, 0.0, 'H', 'Lw, field inductance', low=0.0),
    _p('motor.mutual_inductance', float, 0.0, 'H', 'Km*Lw, mutual inductance: torque = '
       'Km*Lw*iw*it [N*m]', low=0.0),
    _p('motor.field_current', float, 0.0, 'A', 'iw, constant field current (armature '
       'control; torque constant = mutual_inductance * field_current)', low=0.0),
    _p('motor.torque_constant', float, 0.01, 'N*m/A', 'K = Km*Lw*iw (armature control); '
       'when > 0 used directly (permanent-magnet motor)', low=0.0),
    _p('motor.inertia', float, 0.01, 'kg*m^2', 'J, rotor inertia', low=0.0, low_open=True),
    _p('motor.viscous_friction', float, 0.1, 'N*m*s/rad', 'Bv, viscous friction', low=0.0),
    # observer
    _p('observer.model', str, 'full', '', "full: the paper's observer (position or both "
       'currents measured, voltages as inputs); current_fed: measured current drives the '
       'mechanics, only position is an output (no voltage needed)', choices=OBSERVER_MODELS,
       runtime=False),
    _p('observer.tuning', str, 'paper', '', "paper: the paper's example gains; manual: "
       'observer.gains; closed_form: Example 3 (field motor); auto: maximise the certified '
       'rate within observer.max_bandwidth', choices=TUNINGS),
    _p('observer.gains', list, [], '1/s', "free gains of the paper's structure: [g11, g22] "
       '(eq. (26), (31), (41)); [g1] for current_fed (tuning: manual)'),
    _p('observer.velocity_gain', float, 0.0, '1/s^2', 'added to the velocity row of G on the '
       "first output (0: the paper's structure)"),
    _p('observer.estimate_load', bool, False, '', 'estimate a constant load torque as an '
       'extra state (needs certificate_norm lyapunov)'),
    _p('observer.load_gain', float, 0.0, '1/s^3', 'gain of the load state on the first '
       'output (estimate_load)'),
    _p('observer.gain_matrix', list, [], '', 'full G, row-major n x m; replaces the '
       'structure when not empty (tuning: manual)'),
    _p('observer.certificate_norm', str, 'spectral', '', 'norm of the contraction '
       'certificate: spectral (eq. (10)), weighted (||W e||), lyapunov (P-norm)',
       choices=NORMS),
    _p('observer.norm_weights', list, [], '', 'W = diag(weights), one per state (weighted; '
       'lyapunov: its units, default automatic balancing)'),
    _p('observer.max_peak', float, 10.0, '', 'lyapunov norm: bound on the peak of ||W e(t)|| '
       '/ ||W e(0)||', low=1.0),
    _p('observer.sample_period', float, 0.001, 's', 'nominal sample period: discrete '
       'certificate and auto tuning', low=0.0, low_open=True),
    _p('observer.max_bandwidth', float, 0.0, 'rad/s', 'auto tuning: bound on |eigenvalues| '
       'and |gains| (0: pi / (10 sample_period))', low=0.0),
    _p('observer.allow_non_contracting', bool, False, '', 'start (and accept changes) even '
       'when the certificate fails; diagnostics then WARN'),
    _p('observer.initial_velocity', float, 0.0, 'rad/s', 'initial velocity estimate'),
    # limits on samples (see estimator.Limits)
    _p('limits.max_abs_position', float, 1.0e6, 'rad', 'larger positions are skipped',
       low=0.0, low_open=True),
    _p('limits.max_abs_current', float, 1.0e4, 'A', 'larger currents are skipped', low=0.0,
       low_open=True),
    _p('limits.max_abs_voltage', float, 1.0e4, 'V', 'larger voltages are skipped', low=0.0,
       low_open=True),
    _p('limits.max_abs_load_torque', float, 1.0e5, 'N*m', 'larger known loads are skipped',
       low=0.0, low_open=True),
    _p('limits.min_abs_current', float, 1.0e-3, 'A', 'series: |i|, field: |iw| below this '
       'is skipped (ln|i|, division by iw)', low=0.0, low_open=True),
    _p('limits.max_gap', float, 0.5, 's', 'after a longer silence the estimate is '
       're-initialised', low=0.0, low_open=True),
    _p('limits.backward_reset', float, 1.0, 's', 'a stamp this far back resets (a looping '
       'bag); a smaller step back is skipped', low=0.0, low_open=True),
    _p('limits.stale_timeout', float, 0.5, 's', 'a held input older than this is not used',
       low=0.0, low_open=True),
    # node I/O
    _p('io.joint_name', str, 'motor_joint', '', 'joint to read from sensor_msgs/JointState '
       'and to publish', runtime=False),
    _p('io.diagnostic_period', float, 1.0, 's', 'period of /diagnostics', low=0.0,
       low_open=True, runtime=False),
    _p('io.publish_velocity', bool, True, '', 'publish velocity (std_msgs/Float64); the '
       'stamped estimate (sensor_msgs/JointState) is always published'),
    _p('io.publish_signal_estimates', bool, True, '', 'publish estimate/<signal> '
       '(std_msgs/Float64: estimated currents, load torque) where the model has them'),
    # simulator
    _p('simulator.rate', float, 1000.0, 'Hz', 'sample rate of the published measurements',
       low=0.0, low_open=True, runtime=False),
    _p('simulator.speed', float, 1.0, '', 'simulated seconds per wall-clock second (> 1: '
       'faster than real time; use with publish_clock)', low=0.0, low_open=True,
       runtime=False),
    _p('simulator.publish_clock', bool, False, '', 'publish /clock (for use_sim_time)',
       runtime=False),
    _p('simulator.duration', float, 0.0, 's', 'stop after this simulated time (0: run on)',
       low=0.0, runtime=False),
    _p('simulator.wait_for_subscriber', bool, True, '', 'start the clock only once '
       'joint_states (or armature_current) has a subscriber, so no sample is lost to '
       'discovery', runtime=False),
    _p('simulator.wait_for_truth_subscriber', bool, False, '', 'also wait until true_state '
       'has a subscriber (the demo sets it, so that its comparison misses no sample)',
       runtime=False),
    _p('simulator.encoder_counts_per_rev', int, 4096, '', 'encoder resolution (0: ideal)',
       low=0, runtime=False),
    _p('simulator.current_noise_std', float, 0.0, 'A', 'white noise on measured currents',
       low=0.0, runtime=False),
    _p('simulator.seed', int, 0, '', 'noise seed', runtime=False),
    _p('simulator.initial_position', float, 0.0, 'rad', 'initial rotor angle', runtime=False),
    _p('simulator.initial_velocity', float, 0.0, 'rad/s', 'initial velocity', runtime=False),
    _p('simulator.initial_armature_current', float, 0.0, 'A', 'initial armature current',
       runtime=False),
    _p('simulator.initial_field_current', float, 0.0, 'A', 'initial field current (field '
       'motor)', runtime=False),
    # bag player node
    _p('player.bag', str, '', '', 'bag to play: a rosbag2 folder or an .mcap file',
       runtime=False),
    _p('player.rate', float, 1.0, '', 'playback speed factor (2.0: twice as fast)', low=0.0,
       low_open=True, runtime=False),
    _p('player.loop', bool, False, '', 'start again at the end', runtime=False),
    _p('player.publish_clock', bool, False, '', 'publish /clock from the log times',
       runtime=False),
    _p('player.wait_for_subscriber', bool, True, '', 'start only once some topic of the bag '
       'has a subscriber', runtime=False),
] + _profile('simulator.voltage', 'V', 'armature voltage', 12.0) \
  + _profile('simulator.field_voltage', 'V', 'field voltage (field motor)') \
  + _profile('simulator.load', 'N*m', 'load torque')
_NODE_ONLY = ('simulator.', 'player.')
for _s in _SPECS:
    object.__setattr__(_s, 'runtime', _s.runtime and not _s.name.startswith(_NODE_ONLY))

SCHEMA: Dict[str, ParamSpec] = {s.name: s for s in _SPECS}


# ------------------------------------------------------------------------- reading files


def _flatten(d: dict, prefix: str = '') -> Dict[str, Any]:
    out = {}
    for k, v in d.items():
        key = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, key + '.'))
        else:
            out[key] = v
    return out


def load_params_file(path: str, node_name: Optional[str] = None) -> Dict[str, Any]:
    """Read a ROS 2 parameter file; return the flat parameters for ``node_name``.

    Sections '/**' (every node) and, if given, the node's own ('name' or
    '/name') are merged, the node's winning, as ROS does.
    """
    try:
        with open(path, encoding='utf-8') as f:
            doc = yaml.safe_load(f)
    except OSError as e:
        raise ValueError(f'config: cannot read {path}: {e.strerror}') from e
    except yaml.YAMLError as e:
        raise ValueError(f'config: {path} is not valid YAML: {e}') from e
    if not isinstance(doc, dict):
        raise ValueError(f'config: {path} must map node names to {{ros__parameters: ...}}')
    merged: Dict[str, Any] = {}
    names = ['/**']
    if node_name:
        names += [node_name.lstrip('/'), '/' + node_name.lstrip('/')]
    found = False
    for name in names:
        section = doc.get(name)
        if section is None:
            continue
        if not isinstance(section, dict) or 'ros__parameters' not in section:
            raise ValueError(f'config: {path}: section {name!r} has no ros__parameters')
        merged.update(_flatten(section['ros__parameters'] or {}))
        found = True
    if not found:
        raise ValueError(f'config: {path} has no section for {" or ".join(names)}')
    return merged


# ------------------------------------------------------------------------- validation


def check_value(spec: ParamSpec, value: Any) -> Any:
    """Return value if it fits spec, else raise ValueError naming field, value and rule."""
    def bad(rule):
        return ValueError(f'{spec.name}: {value!r} {rule}')
    if spec.type is bool:
        if not isinstance(value, bool):
            raise bad('must be true or false')
        return value
    if spec.type is str:
        if not isinstance(value, str):
            raise bad('must be a string')
        if spec.choices and value not in spec.choices:
            raise bad(f'must be one of {", ".join(spec.choices)}')
        return value
    if spec.type is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad('must be an integer')
    elif spec.type is float:
        if isinstance(value, bool) or not isinstance(value, float):
            if isinstance(value, int):
                raise bad(f'is an integer; ROS 2 declares {spec.name} as a double: write '
                          f'{float(value)!r}')
            raise bad('must be a floating-point number')
        if not math.isfinite(value):
            raise bad('must be finite')
    elif spec.type is list:
        if not isinstance(value, (list, tuple)):
            raise bad('must be a list of floating-point numbers')
        for v in value:
            if isinstance(v, bool) or not isinstance(v, float):
                if isinstance(v, int):
                    raise bad(f'has an integer {v}; ROS 2 declares {spec.name} as a double '
                              f'array: write {float(v)!r}')
                raise bad('must be a list of floating-point numbers')
            if not math.isfinite(v):
                raise bad('must hold finite numbers only')
        return list(value)
    lo_ok = value > spec.low if spec.low_open else value >= spec.low
    if not (lo_ok and value <= spec.high):
        raise bad(f'must be {spec.rule()}')
    return value


def validate(params: Dict[str, Any]) -> Dict[str, Any]:
    """Return the full parameter dict: defaults overlaid with checked ``params``."""
    out = {name: spec.default for name, spec in SCHEMA.items()}
    for name, value in params.items():
        if name in ('use_sim_time',) or name.startswith('qos_overrides.'):
            continue
        spec = SCHEMA.get(name)
        if spec is None:
            near = [k for k in SCHEMA if k.split('.')[-1] == name.split('.')[-1]]
            hint = f'; did you mean {near[0]}?' if near else ''
            raise ValueError(f'{name}: unknown parameter{hint}')
        out[name] = check_value(spec, value)
    return out


# ------------------------------------------------------------------------- building


@dataclass(frozen=True)
class Config:
    """A validated configuration: every parameter, and the objects it describes."""

    values: Dict[str, Any]
    motor: MotorParameters
    design: Optional[ObserverDesign]
    limits: Limits

    def __getitem__(self, name: str) -> Any:
        """Return one parameter value."""
        return self.values[name]

    def profile(self, prefix: str) -> Profile:
        """Return the :class:`Profile` of 'simulator.voltage' (or field_voltage, load)."""
        v = self.values
        return Profile(v[f'{prefix}.profile'], v[f'{prefix}.offset'], v[f'{prefix}.amplitude'],
                       v[f'{prefix}.frequency'], v[f'{prefix}.step_time'])

    def plant(self):
        """Return the nonlinear plant of the configured motor."""
        return make_plant(self.motor)

    def plant_inputs(self) -> Dict[str, Profile]:
        """Return the input profiles of the plant, by input name."""
        return {'armature_voltage': self.profile('simulator.voltage'),
                'field_voltage': self.profile('simulator.field_voltage')}

    def plant_initial_state(self):
        """Return the plant's initial state from simulator.initial_*."""
        v = self.values
        if self.motor.kind == 'field':
            iw = v['simulator.initial_field_current']
            if iw == 0.0:
                iw = v['simulator.field_voltage.offset'] / self.motor.Rw
            return [v['simulator.initial_position'], v['simulator.initial_armature_current'],
                    iw, v['simulator.initial_velocity']]
        return [v['simulator.initial_position'], v['simulator.initial_armature_current'],
                v['simulator.initial_velocity']]

    def sensors(self) -> SensorModel:
        """Return the simulated sensors."""
        v = self.values
        return SensorModel(v['simulator.encoder_counts_per_rev'],
                           v['simulator.current_noise_std'], v['simulator.seed'])


def motor_from(values: Dict[str, Any]) -> MotorParameters:
    """Return the motor parameters from validated values."""
    v = values
    return MotorParameters(
        kind=v['motor.type'], Rt=v['motor.armature_resistance'],
        Lt=v['motor.armature_inductance'], J=v['motor.inertia'],
        Bv=v['motor.viscous_friction'], Rw=v['motor.field_resistance'],
        Lw=v['motor.field_inductance'], Laf=v['motor.mutual_inductance'],
        iw=v['motor.field_current'], K=v['motor.torque_constant'])


def _key(values: Dict[str, Any]) -> tuple:
    return tuple(sorted((k, tuple(v) if isinstance(v, list) else v) for k, v in values.items()
                        if k.startswith(('motor.', 'observer.'))))


@functools.lru_cache(maxsize=32)
def _auto(key: tuple) -> ObserverDesign:
    """Tune once per distinct motor + observer settings (the tuner takes seconds)."""
    v = dict(key)
    v = {k: list(x) if isinstance(x, tuple) else x for k, x in v.items()}
    v['observer.tuning'] = 'paper'
    design = design_from(v, motor_from(v))
    return auto_tune(replace(design, velocity_gain=0.0, load_gain=0.0),
                     v['observer.sample_period'], v['observer.max_bandwidth'] or None)


def design_from(values: Dict[str, Any], motor: MotorParameters) -> ObserverDesign:
    """Return the observer design from validated values (runs the tuner for 'auto')."""
    v = values
    model = make_observer_model(motor, v['observer.model'])
    tuning = v['observer.tuning']
    gm = v['observer.gain_matrix']
    if gm and tuning != 'manual':
        raise ValueError(f'observer.gain_matrix: {gm} is given, so observer.tuning must be '
                         f'manual, not {tuning!r}')
    if tuning == 'manual':
        gains = tuple(v['observer.gains'])
        if not gains and not gm:
            raise ValueError('observer.gains: [] is empty; tuning manual needs the free gains '
                             f'{", ".join(model.free_gain_names)} ({model.equation})')
        if not gains:
            gains = tuple(model.paper_gains)
    elif tuning == 'closed_form':
        gains = closed_form_gains(model)
    else:
        gains = tuple(model.paper_gains)
    if tuning in ('paper', 'closed_form', 'auto') and v['observer.gains']:
        raise ValueError(f'observer.gains: {v["observer.gains"]} is given, but observer.tuning '
                         f'is {tuning!r}, which sets the gains itself: set tuning to manual')
    design = ObserverDesign(
        model=model, gains=gains, velocity_gain=v['observer.velocity_gain'],
        estimate_load=v['observer.estimate_load'], load_gain=v['observer.load_gain'],
        gain_matrix=gm or None, norm=v['observer.certificate_norm'],
        weights=tuple(v['observer.norm_weights']) or None, max_peak=v['observer.max_peak'],
        dt=v['observer.sample_period'], initial_velocity=v['observer.initial_velocity'])
    design.G  # checks the number of gains, or the size of gain_matrix
    design.weights_for_system()
    if tuning == 'auto':
        design = _auto(_key(v))
    return design


def limits_from(values: Dict[str, Any]) -> Limits:
    """Return the sample limits from validated values."""
    return Limits(**{f: values[f'limits.{f}'] for f in Limits.__dataclass_fields__})


def build(params: Dict[str, Any], observer: bool = True) -> Config:
    """Validate flat parameters and build the :class:`Config` (errors name the field).

    ``observer=False`` skips the observer design (the simulator needs none).
    """
    values = validate(params)
    motor = motor_from(values)
    return Config(values=values, motor=motor,
                  design=design_from(values, motor) if observer else None,
                  limits=limits_from(values))


def load_config(path: str, node_name: Optional[str] = None) -> Config:
    """Read and build a config file (see :func:`load_params_file`)."""
    try:
        return build(load_params_file(path, node_name))
    except ValueError as e:
        raise ValueError(f'{path}: {e}') from e


def markdown_table() -> str:
    """Return the README's parameter table, generated from :data:`SCHEMA`."""
    rows = ['| parameter | type | default | unit | valid | runtime | meaning |',
            '|---|---|---|---|---|---|---|']
    names = {float: 'double', int: 'integer', bool: 'bool', str: 'string',
             list: 'double[]'}
    for s in SCHEMA.values():
        default = f'`{s.default!r}`'.replace("'", '') if s.type is not str else f'`{s.default}`'
        rows.append(f'| `{s.name}` | {names[s.type]} | {default} | {s.unit or "-"} | '
                    f'{s.rule()} | {"yes" if s.runtime else "no"} | {s.description} |')
    return '\n'.join(rows) + '\n'
