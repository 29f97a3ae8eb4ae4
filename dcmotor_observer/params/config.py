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

"""Flat parameter values -> the core's objects: the building half of the configuration.

:func:`build` takes the flat ``name -> value`` dict that a node reads from its
parameters, or :func:`dcmotor_observer.params.paramfile.load` from a file, checks it against
the schema (:mod:`schema`, :mod:`paramfile`) and builds a :class:`Config`: the motor,
the sensors and model noise, the sample limits, the observer design (running a tuner
for ``auto`` and ``max_rate``), the predicted noise error and the residual monitor's
settings. A file therefore means the same thing to both nodes, the CLI and the replay.

The core's fields are filled from parameter names through
:data:`dcmotor_observer.params.schema.PARAMETER_OF` (the one place the two are mapped).
"""

from dataclasses import dataclass, field, replace
import hashlib
import math
from typing import Any, Dict, Optional, Tuple

import numpy as np

from . import paramfile
from .joints import is_multi, joint_values, joints_of
from .schema import PARAMETER_OF, SCHEMA
from ..errors import FieldError
from ..estimation.limits import Limits
from ..estimation.monitor import MonitorSettings
from ..estimation.report import spacing
from ..estimation.stream import SampleStream
from ..model.design import ObserverDesign
from ..model.motors import make_observer_model, make_plant, MotorParameters
from ..model.noise import inputs_for, mean_residual_std, predict, Prediction, shares
from ..model.tuning import auto_tune, closed_form_gains, max_rate_tune
from ..sim.profiles import Profile
from ..sim.simulation import Disturbance, Drive, ModelNoise, Scenario, SensorModel


def _fields(cls_name: str, values: Dict[str, Any]) -> Dict[str, Any]:
    """Return the core fields of class ``cls_name`` from parameter values."""
    prefix = cls_name + '.'
    return {k[len(prefix):]: values[p] for k, p in PARAMETER_OF.items()
            if k.startswith(prefix) and p in values}


def motor_from(values: Dict[str, Any]) -> MotorParameters:
    """Return the motor parameters from validated values."""
    return MotorParameters(**_fields('MotorParameters', values))


def sensors_from(values: Dict[str, Any]) -> SensorModel:
    """Return the sensor model (the simulator's and the observer's) from validated values."""
    return SensorModel(**_fields('SensorModel', values))


def limits_from(values: Dict[str, Any]) -> Limits:
    """Return the sample limits from validated values."""
    return Limits(**_fields('Limits', values))


def profile_from(values: Dict[str, Any], prefix: str) -> Profile:
    """Return the :class:`Profile` of e.g. 'simulator.voltage' (errors name the prefix)."""
    v = values
    try:
        return Profile(v[f'{prefix}.profile'], v[f'{prefix}.offset'], v[f'{prefix}.amplitude'],
                       v[f'{prefix}.frequency'], v[f'{prefix}.step_time'])
    except FieldError as e:
        raise FieldError(f'{prefix}.{e.field.split(".")[-1]}', e.value, e.rule) from e


def drive_from(values: Dict[str, Any]) -> Drive:
    """Return the simulated drive from validated values."""
    mode = values['simulator.drive']
    ref = profile_from(values, 'simulator.velocity' if mode == 'velocity' else
                       'simulator.current')
    return Drive(reference=ref, **_fields('Drive', values))


def _manual_gains(v: Dict[str, Any], model) -> Tuple[tuple, Optional[list]]:
    gains, gm = tuple(v['observer.gains']), v['observer.gain_matrix']
    if not gains and not gm:
        raise FieldError('ObserverDesign.gains', [],
                         f'is empty; tuning manual needs the free gains '
                         f'{", ".join(model.free_gain_names)} ({model.equation}) or '
                         'observer.gain_matrix (a node switched to manual at runtime starts '
                         'from the gains in use)')
    return (gains or tuple(model.paper_gains)), (gm or None)


TUNER = 'tuner-2'  # the tuner's version: stored gains of another version are tuned again
# what the tuned gains depend on, by section (observer.tuned_* and the manual gains apart)
FINGERPRINTED = {
    'motor': ('motor.',),
    'sensors': ('sensors.encoder_counts_per_rev', 'sensors.current_noise_std',
                'sensors.position_noise_std', 'sensors.typical_'),
    'model_noise': ('model_noise.',),
    'observer': ('observer.model', 'observer.tuning', 'observer.estimate_load',
                 'observer.certificate_norm', 'observer.norm_weights', 'observer.max_peak',
                 'observer.sample_period', 'observer.max_bandwidth', 'observer.min_rate'),
}


def fingerprint(values: Dict[str, Any]) -> str:
    """Return the hash of what the tuning depends on: 'tuner-2:motor=...,sensors=...,...'."""
    parts = []
    for section, prefixes in FINGERPRINTED.items():
        items = sorted((k, values[k]) for k in values
                       if k in SCHEMA and not SCHEMA[k].alias_of and k.startswith(prefixes))
        text = ';'.join(f'{k}={float(v).hex() if isinstance(v, float) else v!r}'
                        for k, v in items)
        parts.append(f'{section}={hashlib.sha256(text.encode()).hexdigest()[:12]}')
    return f'{TUNER}:' + ','.join(parts)


def _changed(stored: str, now: str) -> str:
    """Return which sections differ between two fingerprints, in words."""
    if not stored.startswith(TUNER + ':'):
        return f'by another tuner ({stored.split(":")[0] or "none"}; this one is {TUNER})'
    old = dict(p.split('=') for p in stored.split(':', 1)[1].split(',') if '=' in p)
    new = dict(p.split('=') for p in now.split(':', 1)[1].split(','))
    diff = [k for k in new if old.get(k) != new[k]]
    return 'for other ' + ', '.join(f'{k}.* values' for k in diff)


def stored_design(v: Dict[str, Any], common: dict, model, warnings: list
                  ) -> Optional[ObserverDesign]:
    """Return the design of the gains stored with the file, if they still hold (else None).

    They hold when observer.tuned_fingerprint matches these values and the stored metric
    still certifies them (rate >= observer.min_rate within the peak bound: one symmetric
    eigenvalue problem); otherwise a warning says why they are tuned again.
    """
    G = v['observer.tuned_gains']
    if not G:
        return None
    now = fingerprint(v)
    if v['observer.tuned_fingerprint'] != now:
        why = _changed(v['observer.tuned_fingerprint'], now)
        warnings.append(f'observer.tuned_gains were tuned {why}: tuned again (tune FILE '
                        '--write FILE stores the new gains)')
        return None
    try:
        d = ObserverDesign(model=model, gains=(), gain_matrix=G,
                           metric=v['observer.tuned_metric'] or None, **common)
    except FieldError as e:
        warnings.append(f'observer.tuned_gains: {e.rule}: tuned again')
        return None
    if d.metric_rate() < v['observer.min_rate']:
        warnings.append('observer.tuned_gains: their stored metric no longer certifies them at '
                        f'observer.min_rate = {v["observer.min_rate"]:g} 1/s: tuned again')
        return None
    return d


def tuned_values(design: ObserverDesign, values: Dict[str, Any]) -> Dict[str, Any]:
    """Return the observer.tuned_* values that store a tuned design's gains with its values."""
    n = design.system.n
    T = design.certificate_transform()
    return {'observer.tuned_gains': [float(x) for x in np.ravel(design.G)],
            'observer.tuned_metric': [float(x) for x in np.ravel(T)] if T.size == n * n
            else [],
            'observer.tuned_fingerprint': fingerprint(values)}


SEARCHED = ('auto', 'max_rate')  # the tunings whose gains a search finds (and files store)


def tuned_parameters(configs: Dict[str, 'Config'], multi: bool) -> Dict[str, Any]:
    """Return the observer.tuned_* parameters of each searched joint (``<joint>.`` names).

    What ``tune --write``, ``identify`` and the node store: with a matching fingerprint
    the file then loads without tuning. Joints tuned otherwise are left out.
    """
    out = {}
    for joint, cfg in configs.items():
        if cfg['observer.tuning'] in SEARCHED:
            prefix = f'{joint}.' if multi else ''
            out.update({prefix + k: v for k, v in tuned_values(cfg.design, cfg.values).items()})
    return out


def runs_tuner(values: Dict[str, Any]) -> bool:
    """Return whether building these validated values runs the tuner (not instant).

    auto and max_rate tune unless observer.tuned_gains hold for these values (their
    fingerprint matches; the metric's re-check at build is one eigenvalue problem).
    """
    if values['observer.tuning'] not in SEARCHED:
        return False
    return not values['observer.tuned_gains'] or \
        values['observer.tuned_fingerprint'] != fingerprint(values)


def design_from(values: Dict[str, Any], motor: MotorParameters, sensors: SensorModel,
                noise: ModelNoise, warnings: list) -> ObserverDesign:
    """Return the observer design from validated values (runs the tuner for auto, max_rate).

    With a tuning other than manual, observer.gains and observer.gain_matrix are ignored
    (with a warning), so that switching the tuning is one parameter change.
    """
    v = values
    model = make_observer_model(motor, v['observer.model'])
    tuning = v['observer.tuning']
    common = dict(velocity_gain=v['observer.velocity_gain'],
                  estimate_load=v['observer.estimate_load'], load_gain=v['observer.load_gain'],
                  norm=v['observer.certificate_norm'],
                  weights=tuple(v['observer.norm_weights']) or None,
                  max_peak=v['observer.max_peak'], dt=v['observer.sample_period'],
                  initial_velocity=v['observer.initial_velocity'])
    if tuning != 'manual':
        for name in ('observer.gains', 'observer.gain_matrix'):
            if v[name]:
                warnings.append(f'{name} is ignored: observer.tuning is {tuning!r}, which '
                                'sets the gains itself (set tuning to manual to use it)')
    if tuning == 'manual':
        gains, gm = _manual_gains(v, model)
        return ObserverDesign(model=model, gains=gains, gain_matrix=gm, **common)
    if tuning == 'closed_form':
        return ObserverDesign(model=model, gains=closed_form_gains(model), **common)
    paper = ObserverDesign(model=model, gains=tuple(model.paper_gains), **common)
    if tuning == 'paper':
        return paper
    stored = stored_design(v, common, model, warnings)
    if stored is not None:
        return stored
    dt = v['observer.sample_period']
    if tuning == 'max_rate':
        return max_rate_tune(paper, dt, v['observer.max_bandwidth'] or None)
    if noise.torque_rate > 0 and not paper.estimate_load:
        warnings.append('model_noise.torque_rate is used only with observer.estimate_load: '
                        'true (a design without a load state cannot follow a changing torque)')
    return auto_tune(paper, inputs_for(paper, sensors, noise), dt, v['observer.min_rate'])


def monitor_from(values: Dict[str, Any], design: ObserverDesign,
                 prediction: Prediction, source_shares=None,
                 mean_std: Optional[np.ndarray] = None) -> MonitorSettings:
    """Return the residual monitor's settings for a design and its noise prediction.

    ``mean_std``: the predicted std of each output's moving mean of residuals
    (:func:`~dcmotor_observer.model.noise.mean_residual_std`; None: no check of the mean).

    The settle time after a new estimate is 5 time constants of the slowest eigenvalue,
    within [5 sample periods, 10 windows]. The implied torque per mean position residual
    and the velocity error per unit of it are the steady-state map of a constant torque
    (no load state; with one, which absorbs it: 0). The check of the mean uses the
    position's residual alone: a torque acts on the mechanics, while the currents'
    residuals also answer to the electrics (a voltage taken a sample late biases them).
    """
    M = design.error_matrix
    abscissa = float(np.max(np.linalg.eigvals(M).real))
    dt = values['observer.sample_period']
    window = values['monitor.window']
    settle = min(max(5.0 / -abscissa if abscissa < 0 else math.inf, 5 * dt), 10 * window)
    per = 0.0
    s = design.system
    velocity_per = 0.0
    if not design.estimate_load and design.model.position_index is not None:
        try:
            steady = -np.linalg.solve(M, s.Z[:, 0] / design.model.params.J)
            r = float((s.C @ steady)[0])
            per = 1.0 / r if r != 0 else 0.0
            if np.all(np.isfinite(steady)):
                velocity_per = float(steady[design.model.velocity_index])
        except np.linalg.LinAlgError:
            per = 0.0
    return MonitorSettings(residual_std=tuple(float(x) for x in prediction.residual_std),
                           output_names=s.output_names, window=window,
                           ratio=values['monitor.residual_ratio'],
                           min_duration=values['monitor.min_duration'], sample_period=dt,
                           settle=settle, torque_per_residual=per,
                           consistency_window=values['monitor.consistency_window'],
                           consistency_ratio=values['monitor.consistency_ratio'],
                           velocity_std=prediction.velocity_std, shares=source_shares,
                           mean_std=() if mean_std is None else
                           tuple(float(x) for x in mean_std),
                           velocity_per_torque=velocity_per)


@dataclass(frozen=True)
class Config:
    """A validated configuration: every parameter, and the objects it describes."""

    values: Dict[str, Any]
    motor: MotorParameters
    sensors: SensorModel
    model_noise: ModelNoise
    limits: Limits
    design: Optional[ObserverDesign] = None
    prediction: Optional[Prediction] = None
    monitor: Optional[MonitorSettings] = None
    warnings: Tuple[str, ...] = field(default=())

    def __getitem__(self, name: str) -> Any:
        """Return one parameter value."""
        return self.values[name]

    def estimation(self) -> Dict[str, Any]:
        """Return what an Estimator takes: design, limits, monitor, current_noise_std."""
        return {'design': self.design, 'limits': self.limits, 'monitor': self.monitor,
                'current_noise_std': self.sensors.current_noise_std}

    def stream(self) -> SampleStream:
        """Return the SampleStream of this configuration (the node's and the replay's)."""
        return SampleStream(joint=self['io.joint_name'],
                            current_source=self['io.current_source'],
                            effort_scale=self['io.effort_scale'], **self.estimation())

    def profile(self, prefix: str) -> Profile:
        """Return the :class:`Profile` of 'simulator.voltage' (or field_voltage, load, ...)."""
        return profile_from(self.values, prefix)

    def plant(self):
        """Return the nonlinear plant of the configured motor."""
        return make_plant(self.motor)

    def plant_inputs(self) -> Dict[str, Profile]:
        """Return the voltage profiles of the plant, by input name."""
        return {'armature_voltage': self.profile('simulator.voltage'),
                'field_voltage': self.profile('simulator.field_voltage')}

    def plant_initial_state(self):
        """Return the plant's initial state from simulator.initial_*."""
        v = self.values
        if self.motor.kind == 'field':
            iw = v['simulator.initial_field_current']
            if iw == 0.0:
                iw = v['simulator.field_voltage.offset'] / self.motor.Rw
            return (v['simulator.initial_position'], v['simulator.initial_armature_current'],
                    iw, v['simulator.initial_velocity'])
        return (v['simulator.initial_position'], v['simulator.initial_armature_current'],
                v['simulator.initial_velocity'])

    def scenario(self, **changes) -> Scenario:
        """Return the simulated run the simulator.* parameters describe."""
        sc = Scenario(plant=self.plant(), x0=self.plant_initial_state(),
                      inputs=self.plant_inputs(), load=self.profile('simulator.load'),
                      sensors=self.sensors, drive=drive_from(self.values),
                      disturbance=Disturbance(**_fields('Disturbance', self.values)),
                      stamp_jitter=self.values['simulator.stamp_jitter'])
        return replace(sc, **changes) if changes else sc


def build(params: Dict[str, Any], observer: bool = True, strict: bool = True) -> Config:
    """Validate flat parameters and build the :class:`Config` (errors name the field).

    ``observer=False`` skips the observer design (the simulator and player need none);
    ``strict=False`` warns about unknown names instead of refusing them (a node, whose
    parameter file may carry other nodes' parameters).
    """
    values, warnings = paramfile.validate(params, strict=strict)
    motor = motor_from(values)
    sensors = sensors_from(values)
    noise = ModelNoise(**_fields('ModelNoise', values))
    limits = limits_from(values)
    drive_from(values)  # the simulated drive's parameters are checked in every build
    Disturbance(**_fields('Disturbance', values))
    if not observer:
        return Config(values, motor, sensors, noise, limits, warnings=tuple(warnings))
    design = design_from(values, motor, sensors, noise, warnings)
    noise_in = inputs_for(design, sensors, noise)
    dt = values['observer.sample_period']
    too_long = spacing(design, dt)
    if too_long:
        warnings.append(too_long)
    prediction = predict(design.system, design.G, dt, noise_in, design.model.velocity_index)
    alpha = -math.expm1(-dt / values['monitor.window'])
    monitor = monitor_from(values, design, prediction,
                           shares(design.system, design.G, dt, noise_in,
                                  design.model.velocity_index),
                           mean_residual_std(design.system, design.G, dt, noise_in, alpha))
    return Config(values, motor, sensors, noise, limits, design, prediction, monitor,
                  tuple(warnings))


def build_joints(params: Dict[str, Any], observer: bool = True,
                 strict: bool = True, only: Optional[str] = None) -> Dict[str, Config]:
    """Validate flat parameters and build one :class:`Config` per joint, in order.

    A single-joint file gives {io.joint_name: its Config}; with io.joint_names, each
    joint's values are the shared ones with its own section over them
    (:mod:`dcmotor_observer.params.joints`), and an error names the joint. ``only`` builds that
    joint alone (tuning every joint of a six-joint file takes seconds).
    """
    values, warnings = paramfile.validate(params, strict=strict)
    if not is_multi(values):
        cfg = build(params, observer=observer, strict=strict)
        return {cfg['io.joint_name']: cfg}
    out = {}
    for joint in joints_of(values):
        if only is not None and joint != only:
            continue
        try:
            cfg = build(joint_values(values, joint), observer=observer, strict=True)
        except ValueError as e:
            raise ValueError(f'joint {joint}: {e}') from e
        out[joint] = replace(cfg, warnings=tuple(warnings) + tuple(
            f'joint {joint}: {w}' for w in cfg.warnings))
        warnings = []  # the shared warnings once, with the first joint
    return out


def load_joints(path: str, node_name: Optional[str] = None,
                observer: bool = True) -> Dict[str, Config]:
    """Read a parameter file; return one Config per joint (:func:`build_joints`)."""
    try:
        return build_joints(paramfile.load(path, node_name), observer=observer)
    except ValueError as e:
        raise ValueError(f'{path}: {e}') from e


def load_config(path: str, node_name: Optional[str] = None, observer: bool = True,
                joint: Optional[str] = None) -> Config:
    """Read and build a config file (see :func:`dcmotor_observer.params.paramfile.load`).

    A many-joint file needs ``joint`` (one of io.joint_names); a single-joint file takes
    none, or its own io.joint_name.
    """
    try:
        return config_of(paramfile.load(path, node_name), joint, observer)
    except ValueError as e:
        raise ValueError(f'{path}: {e}') from e


def config_of(params: Dict[str, Any], joint: Optional[str] = None,
              observer: bool = True) -> Config:
    """Build the Config of one joint of flat parameters (``joint``: see :func:`load_config`)."""
    names = params.get('io.joint_names') or []
    if not names and joint is None:
        return build(params, observer=observer)
    paramfile.validate(params)  # a wrong name or section is named before the joint
    if joint is None:
        raise ValueError(f'io.joint_names: {list(names)} lists several joints: '
                         'choose one (--joint NAME)')
    own = params.get('io.joint_name', SCHEMA['io.joint_name'].default)
    joints = list(names) if names else [own]
    if joint not in joints:
        raise ValueError(f'--joint: {joint!r} is not a joint of this file (its '
                         f'joints: {", ".join(joints)})')
    return build_joints(params, observer=observer, only=joint)[joint]


def manual_gains_of(design: ObserverDesign) -> Dict[str, list]:
    """Return the parameter values that make tuning 'manual' keep a design's gains exactly.

    A structured design keeps its free gains (velocity and load gains are parameters of
    their own); a design with a full G (auto, or manual with a gain matrix) keeps G.
    """
    if design.has_gain_matrix:
        return {'observer.gain_matrix': [float(x) for x in np.ravel(design.G)]}
    return {'observer.gains': [float(g) for g in design.gains]}
