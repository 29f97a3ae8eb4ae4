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

"""``identify BAG [--config SEED] --out FILE``: a recorded bag -> a parameter file.

Reads the bag's samples as the live node would assemble them
(:func:`dcmotor_observer.commands.bagsamples.read_samples`), fits them
(:func:`dcmotor_observer.identify.fit.identify`), and writes a ROS 2 parameter file: the
seed's parameters (or the shipped defaults) overlaid with what was identified, loadable
unchanged by both nodes and every verb. The file is built back before it is written, so
a file that would not start a node is never written.

A many-joint seed (``io.joint_names``) identifies each joint (or ``joint`` alone) from
its part of the bag's JointState and writes the seed's file with each identified joint's
values in its own section (``<joint>.motor.inertia`` ...): the file a many-joint node
loads.
"""

import math
import os
from typing import Dict, List, Optional

from .bagsamples import params_for, read_samples
from ..identify.fit import identify
from ..params import paramfile
from ..params.config import build, build_joints, tuned_parameters
from ..params.joints import is_multi, joints_of
from ..params.schema import SCHEMA

GAINS = ('observer.gains', 'observer.gain_matrix', 'observer.velocity_gain',
         'observer.load_gain', 'observer.tuned_gains', 'observer.tuned_metric',
         'observer.tuned_fingerprint')
COMMENTED = {'J': 'motor.inertia', 'Bv/J': 'motor.viscous_friction',
             'Fc+/J': 'motor.coulomb_friction_positive',
             'Fc-/J': 'motor.coulomb_friction_negative', 'R': 'motor.armature_resistance',
             'L': 'motor.armature_inductance'}


def seed_values(config) -> Dict[str, object]:
    """Return the seed's values that differ from the schema defaults (kept in the output)."""
    return {k: v for k, v in config.values.items()
            if k in SCHEMA and not SCHEMA[k].alias_of and v != SCHEMA[k].default}


def _comments(result, prefix: str = '') -> Dict[str, str]:
    """Return a comment per identified parameter: its value and uncertainty."""
    out = {}
    for name, e in result.estimates.items():
        key = COMMENTED.get(name)
        if key and math.isfinite(e.std) and e.value:
            out[prefix + key] = f'identified: {name} = {e.value:.5g} +- {e.std:.2g} {e.unit}'
    return out


HELD_OUT = (0.8, 1.25)  # held-out innovation ratios outside these: the noise model does not fit


def held_out_warnings(result, cfg) -> List[str]:
    """Return what the held-out innovation ratios say, when one is outside :data:`HELD_OUT`.

    The ratios are the observer's outputs' (position, and the current where the observer
    measures it); what a misfit means for the predicted velocity error comes from the
    design's noise sources (:meth:`dcmotor_observer.model.noise.Shares.factor`).
    """
    names = ('position', 'current')
    ratios = [result.quality.get(f'{n}_innovation_ratio_held_out') for n in names]
    found = [(n, r) for n, r in zip(names, ratios) if r is not None and
             not HELD_OUT[0] <= r <= HELD_OUT[1]]
    if not found:
        return []
    m = cfg.design.system.m
    full = [r if r is not None else 1.0 for r in ratios][:m] + [1.0] * max(0, m - 2)
    shares = cfg.monitor.shares
    factor = shares.factor(full) if shares is not None else math.nan
    text = ', '.join(f'{n} {r:.3g}' for n, r in found)
    out = (f'held-out innovations {text} x their predicted size (outside {HELD_OUT[0]:g} .. '
           f'{HELD_OUT[1]:g}): the noise model does not fit the held-out part')
    if any(r > HELD_OUT[1] for _, r in found) and math.isfinite(factor) and factor > 1.05:
        out += (f'; the predicted velocity error {cfg.prediction.velocity_std:.3g} rad/s is '
                f'likely about {factor:.2g} x too low')
    elif all(r < HELD_OUT[0] for _, r in found):
        out += '; the predicted errors are likely too high there (a pessimistic model)'
    return [out + ' (record a longer run, of the conditions the joint will see)']


def _summary(result, cfg, prefix: str = '') -> Dict[str, object]:
    """Return one joint's summary lines (keys prefixed with ``prefix``)."""
    s: Dict[str, object] = {
        prefix + 'samples': int(result.quality.get('samples', 0)),
        prefix + 'duration [s]': result.quality.get('duration [s]')}
    for name, e in result.estimates.items():
        sd = f' +- {e.std:.2g}' if math.isfinite(e.std) else ''
        s[prefix + (f'{name} [{e.unit}]' if e.unit else name)] = \
            f'{e.value:.6g}{sd}' + (f' ({e.note})' if e.note else '')
    for k, v in result.quality.items():
        if k not in ('samples', 'duration [s]'):
            s[f'{prefix}fit: {k}'] = v
    cert = cfg.design.certificate()
    s[prefix + 'observer'] = f'{cfg.design.model.name}, load state, tuning auto'
    s[prefix + 'certificate'] = cert.reason
    s[prefix + 'predicted_velocity_noise_std [rad/s]'] = cfg.prediction.velocity_std
    s[prefix + 'not identified'] = result.not_identified
    return s


def _wants_full(types, model: str) -> bool:
    """Return whether to fit the full model: asked for, or auto with a voltage in the bag."""
    has_voltage = any(t.strip('/').split('/')[-1] == 'armature_voltage' for t in types)
    if model == 'full' and not has_voltage:
        raise ValueError(f'--model full: the bag has no armature_voltage topic (it has '
                         f'{", ".join(sorted(types)) or "no topics"}); use --model '
                         'current_filtered')
    return model == 'full' or (model == 'auto' and has_voltage)


def _identify_joints(bag: str, config: Optional[str], node: str, joint_topic: str,
                     joints: List[Optional[str]], want_full: bool, hold_out: float,
                     multi: bool):
    """Return ({joint: (identification, seed config)}, warnings, the last reader)."""
    results, warnings = {}, []
    for j in joints:
        samples, reader, seed, _ = read_samples(
            bag, config, node, joint_topic,
            observer_model='full' if want_full else 'current_fed', joint=j)
        try:
            results[j] = (identify(samples, seed.motor,
                                   'full' if want_full else 'current_filtered', hold_out), seed)
        except ValueError as e:
            raise ValueError(f'joint {j}: {e}' if multi else str(e)) from e
        warnings += [(f'joint {j}: {w}' if multi else w) for w in results[j][0].warnings]
    return results, warnings, reader


def _guessed_seed(used: str, results: dict) -> List[str]:
    """Return the warning that the seed is the shipped default (a guess), when it is."""
    if 'the shipped default' not in used:
        return []
    seed_motor = next(iter(results.values()))[1].motor
    return [f'no --config and no parameter file in the bag: the seed is {used}; '
            'J, the friction torques and the load torque follow from its torque '
            f'constant ({seed_motor.torque_constant:g} N*m/A), probably not your '
            "motor's (the velocity estimate depends only on K/J and Bv/J): give "
            "--config with your motor's type, torque constant and topics"]


def _identified_values(params: dict, results: dict, joint: Optional[str], multi: bool):
    """Return (the values to write, their configs, the comments): seed overlaid, built.

    Many joints: the seed file with each joint's identified values in its section; one:
    the seed's values that are not defaults, without gains, with the identified ones.
    The output must start a node: it is built (tuned and certified) here.
    """
    if multi:
        values = {k: v for k, v in params.items()
                  if not any(k == g or k.endswith('.' + g) for g in GAINS)}
        comments = {}
        for j, (result, _) in results.items():
            for k, v in result.parameters.items():
                values[f'{j}.{k}'] = v
            comments.update(_comments(result, f'{j}.'))
        return values, build_joints(values), comments
    result, seed = results[joint]
    values = seed_values(seed)
    for k in GAINS:
        values.pop(k, None)
    values.update(result.parameters)
    return values, {None: build(values)}, _comments(result)


def _judged(results: dict, cfgs: dict, joint: Optional[str], multi: bool) -> List[str]:
    """Return the held-out warnings of each design; refuse one that does not contract."""
    warnings = []
    for j, cfg in cfgs.items():
        found = held_out_warnings(results[j if multi else joint][0], cfg)
        warnings += [(f'joint {j}: {w}' if multi else w) for w in found]
        cert = cfg.design.certificate()
        if not cert.contracting:
            raise ValueError(f'identify: the identified design{f" of joint {j}" if j else ""}'
                             f' does not contract ({cert.reason}); nothing was written')
    return warnings


def _write(out: str, text: str, node: str, multi: bool) -> None:
    """Write the parameter file once it reads back and builds (it would start a node)."""
    check = paramfile.load_text(text, node, out)
    if multi:
        build_joints(check)
    else:
        build(check)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, 'w', encoding='utf-8') as f:
        f.write(text)


def identify_bag(bag: str, out: str, config: Optional[str] = None, model: str = 'auto',
                 hold_out: float = 0.25, joint_topic: str = '/joint_states',
                 node: str = 'observer', joint: Optional[str] = None) -> dict:
    """Identify from a bag and write the parameter file ``out``; return the summary."""
    from ..io.bag import BagReader
    reader = BagReader(bag)
    want_full = _wants_full(reader.topics(), model)
    params, used = params_for(reader, config, node, guess=True)
    multi = is_multi(params)
    if multi:
        joints: List[Optional[str]] = [joint] if joint is not None else list(joints_of(params))
    else:
        joints = [joint]
    results, warnings, reader = _identify_joints(bag, config, node, joint_topic, joints,
                                                 want_full, hold_out, multi)
    warnings += list(reader.report.warnings)
    warnings += _guessed_seed(used, results)
    values, cfgs, comments = _identified_values(params, results, joint, multi)
    warnings += _judged(results, cfgs, joint, multi)
    values.update(tuned_parameters(cfgs, multi))  # the gains travel with the file
    not_identified = list(dict.fromkeys(n for r, _ in results.values() for n in r.not_identified))
    header = (f'Written by identify from {os.path.abspath(bag)}\n'
              f'seed: {used}\n'
              'Values are SI. Not identified: ' + ('; '.join(not_identified) or 'none'))
    _write(out, paramfile.dump_values(dict(sorted(values.items())), comments=comments,
                                      header=header), node, multi)
    summary: Dict[str, object] = {'bag': bag, 'seed': used, 'parameter_file': out}
    if multi:
        summary['joints'] = [j for j in results]
        for j, (result, _) in results.items():
            summary.update(_summary(result, cfgs[j], f'{j}: '))
    else:
        summary.update(_summary(results[joint][0], cfgs[None]))
    summary['warnings'] = warnings
    return summary
