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

"""The parameter schema, as data: every parameter, its type, unit, range and meaning.

This module holds no logic beyond describing values. It is read by

* :mod:`paramfile` (ROS 2 parameter files <-> flat values, checked against the rules);
* :mod:`config` (flat values -> the core's objects);
* the ROS shell (``nodes/params.py``: one ParameterDescriptor per entry);
* the README's parameter table (:func:`markdown_table`).

Which node declares a parameter and which parameters a node accepts at runtime is
data too (:data:`NODES`). The core's field names (``MotorParameters.Rt``) are mapped
to parameter names (``motor.armature_resistance``) in one place,
:data:`PARAMETER_OF`, so that an error raised deep in the core names the parameter a
user wrote.
"""

from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

from ..model.contraction import NORMS
from ..model.motors import MOTOR_TYPES, OBSERVER_MODELS
from ..sim.profiles import PROFILE_KINDS
from ..sim.simulation import DRIVES

INF = float('inf')

TUNINGS = ('paper', 'manual', 'closed_form', 'auto', 'max_rate')
CURRENT_SOURCES = ('topic', 'effort')


class StringList(list):
    """The type of a string-array parameter in :class:`ParamSpec` (``list`` is double[])."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, type, default, unit, rule.

    Types: float, int, bool, str, list (of floats: double[]), StringList (string[]).

    ``low``/``high`` bound numbers (``low_open``: strictly above ``low``); ``choices``
    lists the allowed strings; ``alias_of`` marks an old name kept for files written
    before the parameter moved (read as the new name, with a warning).
    """

    name: str
    type: type
    default: Any
    unit: str
    description: str
    low: float = -INF
    high: float = INF
    choices: Tuple[str, ...] = ()
    low_open: bool = False
    alias_of: Optional[str] = None

    def rule(self) -> str:
        """Return the valid range in words."""
        if self.choices:
            return 'one of ' + ', '.join(self.choices)
        if self.type in (float, int):
            lo = ('> ' if self.low_open else '>= ') + f'{self.low:g}' if self.low > -INF else ''
            hi = f'<= {self.high:g}' if self.high < INF else ''
            kind = 'an integer' if self.type is int else 'a finite number'
            return ' and '.join(x for x in (lo, hi) if x) or kind
        return {bool: 'true or false', list: 'a list of floating-point numbers',
                str: 'a string', StringList: 'a list of distinct joint names (letters, '
                'digits, _; starting with a letter)'}[self.type]


def _p(name, typ, default, unit, desc, low=-INF, high=INF, choices=(), low_open=False,
       alias_of=None):
    return ParamSpec(name, typ, default, unit, desc, low, high, tuple(choices), low_open,
                     alias_of)


def _pos(name, default, unit, desc):
    """Return a double parameter that must be > 0."""
    return _p(name, float, default, unit, desc, low=0.0, low_open=True)


def _nonneg(name, default, unit, desc):
    """Return a double parameter that must be >= 0."""
    return _p(name, float, default, unit, desc, low=0.0)


def _profile(prefix, unit, what, offset=0.0):
    return [
        _p(f'{prefix}.profile', str, 'constant', '', f'{what}: profile shape',
           choices=PROFILE_KINDS),
        _p(f'{prefix}.offset', float, offset, unit, f'{what}: constant part'),
        _p(f'{prefix}.amplitude', float, 0.0, unit, f'{what}: amplitude of the shape'),
        _pos(f'{prefix}.frequency', 1.0, 'Hz', f'{what}: frequency (square, sine, '
             'smooth_square)'),
        _nonneg(f'{prefix}.step_time', 0.0, 's', f'{what}: time the shape starts'),
    ]


SPECS = [
    # motor: physical parameters, eq. (20); defaults: the CTMS permanent-magnet motor
    _p('motor.type', str, 'armature', '', 'motor kind: armature (armature controlled, '
       'separately excited or permanent magnet, eq. (21)), series (eq. (27)), field (field '
       'controlled, sensorless, eq. (32))', choices=MOTOR_TYPES),
    _nonneg('motor.armature_resistance', 1.0, 'ohm', 'Rt, armature resistance'),
    _pos('motor.armature_inductance', 0.5, 'H', 'Lt, armature inductance'),
    _nonneg('motor.field_resistance', 0.0, 'ohm', 'Rw, field resistance'),
    _nonneg('motor.field_inductance', 0.0, 'H', 'Lw, field inductance'),
    _nonneg('motor.mutual_inductance', 0.0, 'H', 'Km*Lw, mutual inductance: torque = '
            'Km*Lw*iw*it [N*m]'),
    _nonneg('motor.field_current', 0.0, 'A', 'iw, constant field current (armature '
            'control; torque constant = mutual_inductance * field_current)'),
    _nonneg('motor.torque_constant', 0.01, 'N*m/A', 'K = Km*Lw*iw (armature control); when '
            '> 0 used directly (permanent-magnet motor)'),
    _pos('motor.inertia', 0.01, 'kg*m^2', 'J, rotor inertia'),
    _nonneg('motor.viscous_friction', 0.1, 'N*m*s/rad', 'Bv, viscous friction'),
    _nonneg('motor.coulomb_friction_positive', 0.0, 'N*m', 'Coulomb friction torque while '
            'turning forward (omega > 0); the simulated plant and identify use it, the '
            'observer treats it as an unmodelled torque'),
    _nonneg('motor.coulomb_friction_negative', 0.0, 'N*m', 'Coulomb friction torque while '
            'turning backward (omega < 0)'),
    _nonneg('motor.static_friction', 0.0, 'N*m', 'breakaway (stiction) torque at rest; 0: '
            'the Coulomb friction of the direction'),
    # observer
    _p('observer.model', str, 'full', '', "full: the paper's observer (position or both "
       'currents measured, voltages as inputs); current_fed: the measured current drives the '
       'mechanics as an exact input, only position is an output (no voltage needed); '
       'current_filtered: the current is a noisy measurement of the motor torque, a state '
       'filtered with the position (no voltage needed)', choices=OBSERVER_MODELS),
    _p('observer.tuning', str, 'paper', '', "paper: the paper's example gains; manual: "
       'observer.gains or observer.gain_matrix; closed_form: Example 3 (field motor); auto: '
       'least predicted velocity error for the declared sensor and model noise, certified '
       '(rate >= observer.min_rate, peak <= observer.max_peak); max_rate: the fastest '
       'certified rate within observer.max_bandwidth', choices=TUNINGS),
    _p('observer.gains', list, [], '1/s', "free gains of the paper's structure: [g11, g22] "
       '(eq. (26), (31), (41)); [g1] for current_fed (tuning: manual; [] with manual: start '
       'from the gains in use)'),
    _p('observer.velocity_gain', float, 0.0, '1/s^2', 'added to the velocity row of G on the '
       "first output (0: the paper's structure)"),
    _p('observer.estimate_load', bool, False, '', 'estimate the unmodelled load torque as an '
       'extra state (needs certificate_norm lyapunov)'),
    _p('observer.load_gain', float, 0.0, '1/s^3', 'gain of the load state on the first '
       'output (estimate_load)'),
    _p('observer.gain_matrix', list, [], '', 'full G, row-major n x m; replaces the '
       'structure when not empty (tuning: manual)'),
    _p('observer.tuned_gains', list, [], '', 'auto and max_rate: the gains (G, row-major) '
       'the tuner found, stored with observer.tuned_metric and observer.tuned_fingerprint by '
       '`tune --write` and `identify`, and used as they are (their certificate re-checked) '
       'while the fingerprint matches; [] or a stale fingerprint: tune'),
    _p('observer.tuned_metric', list, [], '', 'the transform T (row-major) of the P-norm '
       '||T e|| that certifies observer.tuned_gains (lyapunov norm)'),
    _p('observer.tuned_fingerprint', str, '', '', 'a hash of every value the tuning depends '
       'on (motor, sensors, model noise, observer settings, sample period, tuner version), '
       'by section: which of them changed since the gains were stored'),
    _p('observer.certificate_norm', str, 'spectral', '', 'norm of the contraction '
       'certificate: spectral (eq. (10)), weighted (||W e||), lyapunov (P-norm)',
       choices=NORMS),
    _p('observer.norm_weights', list, [], '', 'W = diag(weights), one per state (weighted; '
       'lyapunov: its units; []: automatic balancing)'),
    _p('observer.max_peak', float, 10.0, '', 'lyapunov norm: bound on the peak of ||W e(t)|| '
       '/ ||W e(0)||', low=1.0),
    _pos('observer.sample_period', 0.001, 's', 'nominal sample period: discrete certificate, '
         'noise prediction and tuning'),
    _nonneg('observer.max_bandwidth', 0.0, 'rad/s', 'max_rate tuning: bound on |eigenvalues| '
            'and |gains| (0: pi / (10 sample_period))'),
    _nonneg('observer.min_rate', 1.0, '1/s', 'auto tuning: the certified rate must be at '
            'least this'),
    _p('observer.allow_non_contracting', bool, False, '', 'start (and accept changes) even '
       'when the certificate fails; diagnostics then WARN'),
    _p('observer.initial_velocity', float, 0.0, 'rad/s', 'initial velocity estimate'),
    _nonneg('observer.disturbance_torque', 0.0, 'N*m', 'unmodelled torque for which tune, '
            'diagnostics and replay report the disturbance bound (0: 1 % of the torque at '
            'sensors.typical_current)'),
    # what the sensors deliver (the simulator simulates it, the observer assumes it)
    _p('sensors.encoder_counts_per_rev', int, 4096, '', 'encoder resolution: quantum 2 pi / '
       'counts [rad] (0: an ideal position sensor)', low=0),
    _nonneg('sensors.current_noise_std', 0.0, 'A', 'noise on every measured current (std)'),
    _p('sensors.current_noise_correlation', float, 0.0, '', 'simulator: lag-1 correlation of '
       'the current noise (a moving average of two white samples; real drives show -0.1 to '
       '-0.2)', low=-0.45, high=0.45),
    _nonneg('sensors.position_noise_std', 0.0, 'rad', 'white noise on the position beyond '
            "the encoder's quantisation (interpolation error; a stamp that jitters at "
            'speed); the simulator adds it before quantising, the observer weighs it'),
    _pos('sensors.typical_current', 1.0, 'A', 'a typical armature current magnitude: '
         'linearises the noise of ln|i| (series), it/iw (field) and of the torque '
         '(current_filtered); 1 % of the torque at it is the default disturbance'),
    _pos('sensors.typical_field_current', 1.0, 'A', 'field motor: a typical field current '
         '(the noise of it/iw)'),
    _p('sensors.typical_armature_voltage', float, 0.0, 'V', 'field motor: a typical armature '
       'voltage, the operating point at speed of the noise that ut/(Lt iw) passes on (0: '
       'standstill, Rt x typical_current; a truer prediction, but the auto tuner then picks '
       'worse gains: docs/tuning.md)'),
    _p('sensors.current_outlier_probability', float, 0.0, '', 'simulator: chance that a '
       'current sample carries an outlier', low=0.0, high=1.0),
    _nonneg('sensors.current_outlier_std', 0.0, 'A', 'simulator: standard deviation of an '
            'outlier'),
    # the observer's model of what it does not measure (auto tuning, noise prediction)
    _nonneg('model_noise.torque_rate', 0.0, 'N*m/sqrt(s)', 'the unmodelled torque (load, '
            'friction error) as a random walk of this intensity; a load state tracks it'),
    _nonneg('model_noise.current_rate', 0.0, 'A/sqrt(s)', 'current_filtered: the drive '
            'current as a random walk of this intensity'),
    _nonneg('model_noise.torque_noise', 0.0, 'N*m*sqrt(s)', 'a broadband unmodelled torque '
            '(what real drives show beyond friction and load) as white noise of this '
            'intensity'),
    # limits on samples (see estimation.limits.Limits)
    _pos('limits.max_abs_position', 1.0e6, 'rad', 'larger positions are skipped'),
    _pos('limits.max_abs_current', 1.0e4, 'A', 'larger currents are skipped'),
    _pos('limits.max_abs_voltage', 1.0e4, 'V', 'larger voltages are skipped'),
    _pos('limits.max_abs_load_torque', 1.0e5, 'N*m', 'larger known loads are skipped'),
    _pos('limits.min_abs_current', 1.0e-3, 'A', 'series: |i|, field: |iw| below this is '
         'skipped (ln|i|, division by iw)'),
    _pos('limits.max_gap', 0.5, 's', 'after a longer silence the estimate is re-initialised'),
    _pos('limits.backward_reset', 1.0, 's', 'a stamp this far back resets (a looping bag); a '
         'smaller step back is skipped'),
    _pos('limits.stale_timeout', 0.5, 's', 'a held input older than this is not used'),
    _p('limits.clock', str, 'stamps', '', 'stamps: the observer steps exactly between the '
       'stamps of the samples; regular: the drive samples on a steady clock of '
       'observer.sample_period and its stamps jitter (a driver that stamps when it reads): '
       'each step is the whole number of periods nearest to the step of the stamps, at least '
       'one (identify chooses from the data)', choices=('stamps', 'regular')),
    _nonneg('limits.current_outlier_threshold', 0.0, '', 'a current further than this many '
            'sensors.current_noise_std from the median of its last 7 values is an outlier: '
            'the median is used instead, counted as events.current_outlier (0: off)'),
    # the consistency monitor (residuals against the declared noise)
    _pos('monitor.window', 0.5, 's', 'time constant of the residual averages'),
    _pos('monitor.residual_ratio', 5.0, '', 'WARN when an output residual stays above this '
         'many times its noise-predicted value'),
    _nonneg('monitor.min_duration', 0.2, 's', 'for at least this long'),
    _pos('monitor.consistency_window', 5.0, 's', 'the slow check of the noise model: the '
         'residuals averaged over this long (and over the whole run)'),
    _p('monitor.consistency_ratio', float, 1.5, '', 'WARN that the predicted errors are too '
       'low (the noise model too optimistic) when that average exceeds this many times its '
       'predicted value', low=1.0, low_open=True),
    # node I/O
    _p('io.joint_name', str, 'motor_joint', '', 'joint to read from sensor_msgs/JointState '
       'and to publish (one joint; see io.joint_names)'),
    _p('io.joint_names', StringList, StringList(), '', 'many joints in one node: each has '
       'its own motor, observer and limits, <joint>.<parameter> (e.g. left_wheel.motor.'
       'inertia) overriding the shared value for that joint; one JointState in, one out '
       '(empty: the single joint io.joint_name)'),
    _p('io.current_source', str, 'topic', '', 'topic: currents on std_msgs/Float64 topics '
       '(held, paired by arrival); effort: the armature current is the effort of the '
       'JointState, times io.effort_scale (every sample fully stamped)',
       choices=CURRENT_SOURCES),
    _pos('io.effort_scale', 1.0, 'A/effort', 'current_source effort: armature current per '
         'unit of JointState effort (1/K for a drive that reports torque in N*m)'),
    _pos('io.diagnostic_period', 1.0, 's', 'period of /diagnostics'),
    _p('io.publish_velocity', bool, True, '', 'publish velocity (std_msgs/Float64); the '
       'stamped estimate (sensor_msgs/JointState) is always published'),
    _p('io.publish_signal_estimates', bool, True, '', 'publish estimate/<signal> '
       '(std_msgs/Float64: estimated currents, load torque) where the model has them'),
    # simulator
    _pos('simulator.rate', 1000.0, 'Hz', 'sample rate of the published measurements'),
    _pos('simulator.speed', 1.0, '', 'simulated seconds per wall-clock second (> 1: faster '
         'than real time; use with publish_clock)'),
    _p('simulator.publish_clock', bool, False, '', 'publish /clock (for use_sim_time)'),
    _nonneg('simulator.duration', 0.0, 's', 'stop after this simulated time (0: run on)'),
    _p('simulator.wait_for_subscriber', bool, True, '', 'start the clock only once '
       'joint_states (or armature_current) has a subscriber, so no sample is lost to '
       'discovery'),
    _p('simulator.wait_for_truth_subscriber', bool, False, '', 'also wait until true_state '
       'has a subscriber (the demo sets it, so that its comparison misses no sample)'),
    _p('simulator.seed', int, 0, '', 'noise seed', low=0),
    _nonneg('simulator.disturbance_std', 0.0, 'N*m', 'RMS of a broadband torque the '
            "observer's model does not have (real drives: about 10 % of the Coulomb "
            'friction)'),
    _pos('simulator.disturbance_bandwidth', 100.0, 'Hz', 'corner frequency of that torque '
         '(first-order spectrum)'),
    _nonneg('simulator.stamp_jitter', 0.0, 's', 'std of the jitter of the published stamps '
            'around the sample times (a driver that stamps when it reads; within +-0.45 '
            'sample periods), the samples themselves on the steady clock'),
    _p('simulator.initial_position', float, 0.0, 'rad', 'initial rotor angle'),
    _p('simulator.initial_velocity', float, 0.0, 'rad/s', 'initial velocity'),
    _p('simulator.initial_armature_current', float, 0.0, 'A', 'initial armature current'),
    _p('simulator.initial_field_current', float, 0.0, 'A', 'initial field current (field '
       'motor)'),
    _p('simulator.drive', str, 'voltage', '', 'voltage: the voltage profiles drive the motor '
       '(and are published); current: a current-controlled drive follows simulator.current '
       '(no voltage published); velocity: a velocity loop on the encoder follows '
       'simulator.velocity through the current loop (no voltage published)', choices=DRIVES),
    _pos('simulator.current_loop_time_constant', 3.0e-4, 's', 'current and velocity drives: '
         'time constant of the (ideal, first-order) current loop'),
    _pos('simulator.velocity_loop_bandwidth', 190.0, 'rad/s', 'velocity drive: crossover of '
         'the PI velocity loop'),
    _pos('simulator.max_current', 4.0, 'A', 'current and velocity drives: current limit'),
    # old names, kept so that files written before the sensors section still load
    _p('simulator.encoder_counts_per_rev', int, 4096, '', 'old name of '
       'sensors.encoder_counts_per_rev', low=0, alias_of='sensors.encoder_counts_per_rev'),
    _p('simulator.current_noise_std', float, 0.0, 'A', 'old name of '
       'sensors.current_noise_std', low=0.0, alias_of='sensors.current_noise_std'),
    # bag player node
    _p('player.bag', str, '', '', 'bag to play: a rosbag2 folder or an .mcap file'),
    _pos('player.rate', 1.0, '', 'playback speed factor (2.0: twice as fast)'),
    _p('player.loop', bool, False, '', 'start again at the end (else the player exits 0 '
       'once the bag has been played)'),
    _p('player.publish_clock', bool, False, '', 'publish /clock from the log times'),
    _p('player.wait_for_subscriber', bool, True, '', 'start only once some topic of the bag '
       'has a subscriber'),
] + _profile('simulator.voltage', 'V', 'armature voltage', 12.0) \
  + _profile('simulator.field_voltage', 'V', 'field voltage (field motor)') \
  + _profile('simulator.load', 'N*m', 'load torque') \
  + _profile('simulator.current', 'A', 'current reference (drive current)') \
  + _profile('simulator.velocity', 'rad/s', 'velocity reference (drive velocity)')

SCHEMA: Dict[str, ParamSpec] = {s.name: s for s in SPECS}
ALIASES: Dict[str, str] = {s.name: s.alias_of for s in SPECS if s.alias_of}

# What each joint of a many-joint node may set for itself (<joint>.<name>): its motor,
# sensors, observer, limits and monitor, its current's source, and its simulated drive.
PER_JOINT_PREFIXES = ('motor.', 'observer.', 'sensors.', 'model_noise.', 'limits.',
                      'monitor.', 'simulator.voltage.', 'simulator.field_voltage.',
                      'simulator.load.', 'simulator.current.', 'simulator.velocity.',
                      'simulator.initial_')
PER_JOINT_NAMES = ('io.current_source', 'io.effort_scale', 'simulator.drive',
                   'simulator.current_loop_time_constant', 'simulator.velocity_loop_bandwidth',
                   'simulator.max_current', 'simulator.seed', 'simulator.disturbance_std',
                   'simulator.disturbance_bandwidth', 'simulator.stamp_jitter')


def per_joint(name: str) -> bool:
    """Return whether a joint of a many-joint node may set this parameter for itself."""
    spec = SCHEMA.get(name)
    return spec is not None and not spec.alias_of and (
        name.startswith(PER_JOINT_PREFIXES) or name in PER_JOINT_NAMES)


@dataclass(frozen=True)
class NodeParams:
    """Which parameters a node declares (by prefix) and which of them it takes at runtime.

    ``runtime`` lists prefixes or full names; ``fixed`` names the exceptions inside a
    runtime prefix (a change would need a restart, e.g. the motor type).
    """

    prefixes: Tuple[str, ...]
    runtime: Tuple[str, ...] = ()
    fixed: Tuple[str, ...] = ()

    def declares(self, name: str) -> bool:
        """Return whether the node declares this parameter."""
        return name.startswith(self.prefixes)

    def takes_at_runtime(self, name: str) -> bool:
        """Return whether the node applies a change of this parameter while running."""
        return (self.declares(name) and name not in self.fixed and
                (name in self.runtime or name.startswith(tuple(p for p in self.runtime
                                                               if p.endswith('.')))))


NODES: Dict[str, NodeParams] = {
    'observer': NodeParams(
        prefixes=('motor.', 'observer.', 'sensors.', 'model_noise.', 'limits.', 'monitor.',
                  'io.'),
        runtime=('motor.', 'observer.', 'sensors.', 'model_noise.', 'limits.', 'monitor.',
                 'io.publish_velocity', 'io.publish_signal_estimates'),
        fixed=('motor.type', 'observer.model', 'sensors.current_outlier_probability',
               'sensors.current_outlier_std')),
    'simulator': NodeParams(
        prefixes=('motor.', 'sensors.', 'simulator.', 'io.'),
        runtime=('motor.', 'sensors.current_noise_std'),
        fixed=('motor.type',)),
    'player': NodeParams(prefixes=('player.',)),
}

# The core's field names -> parameter names: errors raised in the core name the parameter.
PARAMETER_OF: Dict[str, str] = {
    'MotorParameters.kind': 'motor.type',
    'MotorParameters.Rt': 'motor.armature_resistance',
    'MotorParameters.Lt': 'motor.armature_inductance',
    'MotorParameters.Rw': 'motor.field_resistance',
    'MotorParameters.Lw': 'motor.field_inductance',
    'MotorParameters.Laf': 'motor.mutual_inductance',
    'MotorParameters.iw': 'motor.field_current',
    'MotorParameters.K': 'motor.torque_constant',
    'MotorParameters.J': 'motor.inertia',
    'MotorParameters.Bv': 'motor.viscous_friction',
    'MotorParameters.Fc_pos': 'motor.coulomb_friction_positive',
    'MotorParameters.Fc_neg': 'motor.coulomb_friction_negative',
    'MotorParameters.Fs': 'motor.static_friction',
    'SensorModel.encoder_counts_per_rev': 'sensors.encoder_counts_per_rev',
    'SensorModel.current_noise_std': 'sensors.current_noise_std',
    'SensorModel.typical_current': 'sensors.typical_current',
    'SensorModel.typical_field_current': 'sensors.typical_field_current',
    'SensorModel.typical_armature_voltage': 'sensors.typical_armature_voltage',
    'SensorModel.outlier_probability': 'sensors.current_outlier_probability',
    'SensorModel.outlier_std': 'sensors.current_outlier_std',
    'SensorModel.seed': 'simulator.seed',
    'SensorModel.position_noise_std': 'sensors.position_noise_std',
    'SensorModel.current_noise_correlation': 'sensors.current_noise_correlation',
    'ModelNoise.torque_noise': 'model_noise.torque_noise',
    'Disturbance.std': 'simulator.disturbance_std',
    'Disturbance.bandwidth': 'simulator.disturbance_bandwidth',
    'ModelNoise.torque_rate': 'model_noise.torque_rate',
    'ModelNoise.current_rate': 'model_noise.current_rate',
    'Drive.mode': 'simulator.drive',
    'Drive.current_loop_time_constant': 'simulator.current_loop_time_constant',
    'Drive.velocity_loop_bandwidth': 'simulator.velocity_loop_bandwidth',
    'Drive.max_current': 'simulator.max_current',
    'ObserverDesign.gains': 'observer.gains',
    'ObserverDesign.gain_matrix': 'observer.gain_matrix',
    'ObserverDesign.norm': 'observer.certificate_norm',
    'ObserverDesign.weights': 'observer.norm_weights',
    'ObserverDesign.model': 'observer.model',
    'ObserverDesign.tuning': 'observer.tuning',
    'ObserverDesign.dt': 'observer.sample_period',
    'ObserverDesign.max_bandwidth': 'observer.max_bandwidth',
    'ObserverDesign.min_rate': 'observer.min_rate',
    'ObserverDesign.max_peak': 'observer.max_peak',
    'ObserverDesign.estimate_load': 'observer.estimate_load',
}
PARAMETER_OF.update({f'Limits.{n.split(".")[1]}': n for n in SCHEMA
                     if n.startswith('limits.')})
PARAMETER_OF['Limits.sample_period'] = 'observer.sample_period'


def markdown_table() -> str:
    """Return the README's parameter table, generated from :data:`SCHEMA` and :data:`NODES`."""
    rows = ['| parameter | type | default | unit | valid | nodes (runtime) | meaning |',
            '|---|---|---|---|---|---|---|']
    names = {float: 'double', int: 'integer', bool: 'bool', str: 'string',
             list: 'double[]', StringList: 'string[]'}
    for s in SCHEMA.values():
        default = f'`{s.default!r}`'.replace("'", '') if s.type is not str else f'`{s.default}`'
        nodes = ', '.join(n + (' (yes)' if p.takes_at_runtime(s.name) else '')
                          for n, p in NODES.items() if p.declares(s.name))
        meaning = s.description if not s.alias_of else f'deprecated: {s.description}'
        rows.append(f'| `{s.name}` | {names[s.type]} | {default} | {s.unit or "-"} | '
                    f'{s.rule()} | {nodes} | {meaning} |')
    return '\n'.join(rows) + '\n'
