"""``identify BAG [--config SEED] --out FILE``: a recorded bag -> a parameter file.

Reads the bag's samples as the live node would assemble them
(:func:`dcmotor_observer.replay.read_samples`), fits them
(:func:`dcmotor_observer.identify.identify`), and writes a ROS 2 parameter file: the
seed's parameters (or the shipped defaults) overlaid with what was identified, loadable
unchanged by both nodes and every verb. The file is built back before it is written, so
a file that would not start a node is never written.
"""

import math
import os
from typing import Dict, Optional

from . import paramfile
from .config import build
from .identify import identify
from .replay import read_samples
from .schema import SCHEMA


def _seed_values(config) -> Dict[str, object]:
    """Return the seed's values that differ from the schema defaults (kept in the output)."""
    return {k: v for k, v in config.values.items()
            if k in SCHEMA and not SCHEMA[k].alias_of and v != SCHEMA[k].default}


def identify_bag(bag: str, out: str, config: Optional[str] = None, model: str = 'auto',
                 hold_out: float = 0.25, joint_topic: str = '/joint_states',
                 node: str = 'observer') -> dict:
    """Identify from a bag and write the parameter file ``out``; return the summary."""
    from .bag import BagReader
    types = BagReader(bag).topics()
    has_voltage = any(t.strip('/').split('/')[-1] == 'armature_voltage' for t in types)
    want_full = model == 'full' or (model == 'auto' and has_voltage)
    if model == 'full' and not has_voltage:
        raise ValueError(f'--model full: the bag has no armature_voltage topic (it has '
                         f'{", ".join(sorted(types)) or "no topics"}); use --model '
                         'current_filtered')
    samples, reader, seed, used = read_samples(
        bag, config, node, joint_topic, observer_model='full' if want_full else 'current_fed')
    result = identify(samples, seed.motor, 'full' if want_full else 'current_filtered',
                      hold_out)
    values = _seed_values(seed)
    for k in ('observer.gains', 'observer.gain_matrix', 'observer.velocity_gain',
              'observer.load_gain'):
        values.pop(k, None)
    values.update(result.parameters)
    # the output must start a node: build it (tunes and certifies) before writing
    cfg = build(values)
    cert = cfg.design.certificate()
    if not cert.contracting:
        raise ValueError(f'identify: the identified design does not contract ({cert.reason}); '
                         'nothing was written')
    comments = {}
    for name, e in result.estimates.items():
        key = {'K/J': None, 'J': 'motor.inertia', 'Bv/J': 'motor.viscous_friction',
               'Fc+/J': 'motor.coulomb_friction_positive',
               'Fc-/J': 'motor.coulomb_friction_negative', 'R': 'motor.armature_resistance',
               'L': 'motor.armature_inductance'}.get(name)
        if key and math.isfinite(e.std) and e.value:
            comments[key] = f'identified: {name} = {e.value:.5g} +- {e.std:.2g} {e.unit}'
    header = (f'Written by identify from {os.path.abspath(bag)}\n'
              f'seed: {used}\n'
              'Values are SI. Not identified: ' + ('; '.join(result.not_identified) or 'none'))
    text = paramfile.dump_values(dict(sorted(values.items())), comments=comments,
                                 header=header)
    check = paramfile.load_text(text, node, out)
    build(check)
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, 'w', encoding='utf-8') as f:
        f.write(text)
    summary = {'bag': bag, 'seed': used, 'parameter_file': out,
               'samples': int(result.quality.get('samples', 0)),
               'duration [s]': result.quality.get('duration [s]')}
    for name, e in result.estimates.items():
        sd = f' +- {e.std:.2g}' if math.isfinite(e.std) else ''
        summary[f'{name} [{e.unit}]' if e.unit else name] = \
            f'{e.value:.6g}{sd}' + (f' ({e.note})' if e.note else '')
    for k, v in result.quality.items():
        if k not in ('samples', 'duration [s]'):
            summary[f'fit: {k}'] = v
    summary['observer'] = f'{cfg.design.model.name}, load state, tuning auto'
    summary['certificate'] = cert.reason
    summary['predicted_velocity_noise_std [rad/s]'] = cfg.prediction.velocity_std
    summary['not identified'] = result.not_identified
    summary['warnings'] = result.warnings + list(reader.report.warnings)
    return summary
