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

"""Command line: ``python -m dcmotor_observer <verb>`` (also ``ros2 run dcmotor_observer <verb>``).

Verbs:
  tune CONFIG [--json]          the certificate, disturbance bound and noise prediction
  analyze --matrix M [--json]   the certificate of any square matrix
  simulate CONFIG --duration S --out DIR
                                plant + observer: DIR/simulation.csv and the figures
  record CONFIG --duration S --out BAG
                                simulate and write the simulator's topics as a bag
  replay BAG [--config C] --out DIR
                                the observer over a recorded bag (see replay.py)
  identify BAG [--config SEED] --out FILE
                                the motor's data and noise model from a recorded bag

No ROS needed for any of them. Exit status 2 on bad input, with a message naming the
field, the value and the rule; tune and analyze exit 1 when the matrix does not contract.
"""

import argparse
import json
import math
import os
import sys
from typing import List, Optional

import numpy as np

from .fleet import jsonable
from ..errors import eigenvalues_text
from ..params.schema import NORMS


def _fmt(v) -> str:
    if isinstance(v, float):
        return f'{v:.6g}'
    return str(v)


def _matrix_lines(name: str, M) -> List[str]:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    lines = []
    for i, row in enumerate(M):
        label = f'{name:>14}' if i == 0 else ' ' * 14
        lines.append(f'{label}  [' + '  '.join(f'{x:>11.5g}' for x in row) + ']')
    return lines


def certificate_fields(cert) -> dict:
    """Return the JSON fields shared by ``tune`` and ``analyze``."""
    d = cert.to_dict()
    d['error_matrix'] = d.pop('matrix')
    return d


def print_certificate(fields: dict, out=sys.stdout) -> None:
    """Print a certificate (and, from tune, the noise and disturbance lines) as a table."""
    lines = []
    for key in ('motor', 'observer', 'structure', 'free_gains'):
        if key in fields:
            lines.append(f'{key:>22}: {fields[key]}')
    for key in ('A', 'C', 'G', 'error_matrix'):
        if key in fields:
            lines += _matrix_lines(key, fields[key])
    rows = [
        ('norm', fields['norm']),
        ('log norm (certified)', f'{_fmt(fields["log_norm"])} 1/s'),
        ('log norm mu2 (10)', f'{_fmt(fields["log_norm_spectral"])} 1/s'),
        ('Gershgorin bound', f'{_fmt(fields["gershgorin_bound"])} 1/s'),
        ('Proposition 2', f'{fields["proposition2"]} (alpha (16) = '
                          f'{_fmt(fields["proposition2_alpha"])})'),
        ('eigenvalues', eigenvalues_text(fields['eigenvalues'])),
        ('spectral abscissa', f'{_fmt(fields["spectral_abscissa"])} 1/s'),
        ('peak factor', f'{_fmt(fields["peak_factor"])} (sup_t ||exp(Mt)||_2, at t = '
                        f'{_fmt(fields["peak_time"])} s)'),
        ('peak bound', f'{_fmt(fields["peak_bound"])} (plain norm); '
                       f'{_fmt(fields["peak_bound_weighted"])} (weighted)'),
        ('contracting', fields['contracting']),
        ('certified rate', f'{_fmt(fields["rate"])} 1/s'),
    ]
    if fields.get('dt') is not None:
        rows.append(('discrete step', f'dt = {_fmt(fields["dt"])} s: ||Phi|| = '
                                      f'{_fmt(fields["discrete_norm"])} <= exp(mu dt) = '
                                      f'{_fmt(fields["discrete_bound"])}'))
    if fields.get('sampled_data'):
        rows.append(('sampled data', fields['sampled_data']))
    for c in fields.get('conditions', []):
        rows.append(('condition', c))
    for key in ('predicted_velocity_noise_std [rad/s]', 'disturbance_bound'):
        if key in fields:
            rows.append((key.split(' [')[0].replace('_', ' '),
                         _fmt(fields[key]) + (' rad/s' if '[rad/s]' in key else '')))
    lines += [f'{k:>22}: {v}' for k, v in rows]
    lines.append(f'{"verdict":>22}: {fields["reason"]}')
    for w in fields.get('warnings', []):
        lines.append(f'{"warning":>22}: {w}')
    out.write('\n'.join(lines) + '\n')


def _emit(fields: dict, as_json: bool, printer) -> None:
    if as_json:
        json.dump(jsonable(fields), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write('\n')
    else:
        printer(fields)


def _print_summary(summary: dict) -> None:
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        if isinstance(v, float):
            v = f'{v:.6g}'
        elif isinstance(v, list):
            v = '; '.join(str(x) for x in v) if v else 'none'
        print(f'{k:>{width}}: {v}')


# ------------------------------------------------------------------------- verbs


def _tune(args) -> int:
    from ..params import paramfile
    from ..params.config import load_config
    from ..params.joints import is_multi, joints_of
    from ..paths import config_file
    path = config_file(args.config)
    params = paramfile.load(path, args.node)
    try:
        paramfile.validate(params)  # a wrong name is named before any joint is printed
    except ValueError as e:
        raise ValueError(f'{path}: {e}') from e
    if args.write:
        check_output('--write', args.write, folder=False)
    if args.joint is not None or not is_multi(params):
        cfgs = {args.joint: load_config(path, args.node, joint=args.joint)}
    else:
        cfgs = {j: load_config(path, args.node, joint=j) for j in joints_of(params)}
    codes = []  # every joint of a many-joint file, one after the other
    for joint, cfg in cfgs.items():
        if not args.json and len(cfgs) > 1:
            print(f'== joint {joint}')
        codes.append(_tune_one(cfg, args))
    if args.write:
        _write_tuned(path, params, cfgs, args.write)
        if not args.json:
            print(f'{"written":>22}: {args.write} (the tuned gains, their metric and '
                  'fingerprint: it loads without tuning)')
    return max(codes)


def _write_tuned(path: str, params: dict, cfgs: dict, out: str) -> None:
    """Write the parameter file with each tuned joint's observer.tuned_* values."""
    from ..params import paramfile
    from ..params.config import tuned_parameters
    values = dict(params, **tuned_parameters(cfgs, bool(params.get('io.joint_names'))))
    text = paramfile.dump_values(dict(sorted(values.items())),
                                 header=f'Written by tune --write from {os.path.abspath(path)}')
    paramfile.load_text(text, 'observer', out)  # reads back
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, 'w', encoding='utf-8') as f:
        f.write(text)


def _tune_one(cfg, args) -> int:
    from ..estimation.report import disturbance_report, noise_report, sampled_data
    d = cfg.design
    cert = d.certificate()
    s = d.system
    fields = {
        'motor': cfg.motor.kind, 'observer': d.model.name,
        'structure': 'full gain matrix (observer.tuning: auto)' if d.has_gain_matrix and
        cfg['observer.tuning'] == 'auto' else d.model.equation,
        'free_gains': {'gains': list(d.gains), 'velocity_gain': d.velocity_gain,
                       'load_gain': d.load_gain, 'estimate_load': d.estimate_load},
        'states': list(s.state_names), 'outputs': list(s.output_names),
        'A': s.A.tolist(), 'B': s.B.tolist(), 'C': s.C.tolist(), 'Z': s.Z.tolist(),
        'G': d.G.tolist(),
    }
    fields.update(certificate_fields(cert))
    fields.update(noise_report(cfg))
    fields.update(disturbance_report(cfg, cert))
    fields['warnings'] = list(cfg.warnings)
    fields['sampled_data'] = sampled_data(cfg.design, cfg.limits.sample_period)
    _emit(fields, args.json, print_certificate)
    return 0 if cert.contracting or cfg['observer.allow_non_contracting'] else 1


def parse_matrix(text: str) -> np.ndarray:
    """Return the JSON square matrix of --matrix, or raise ValueError saying what is wrong."""
    try:
        M = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f'--matrix: {text!r} is not JSON ({e.msg}); write e.g. '
                         "'[[-1, 20], [0, -2]]'") from e
    if not isinstance(M, list) or not M or not all(isinstance(r, list) for r in M):
        raise ValueError(f'--matrix: {text!r} must be a non-empty list of rows, e.g. '
                         "'[[-1, 20], [0, -2]]'")
    n = len(M)
    for i, row in enumerate(M):
        if len(row) != n:
            raise ValueError(f'--matrix: row {i + 1} has {len(row)} entries; a square matrix '
                             f'of {n} rows needs {n} in every row')
        for j, x in enumerate(row):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                raise ValueError(f'--matrix: entry ({i + 1}, {j + 1}) = {x!r} must be a '
                                 'finite number')
    return np.array(M, dtype=float)


def _positive(name: str, value: Optional[float], low: float = 0.0, closed: bool = False):
    if value is None:
        return
    ok = math.isfinite(value) and (value >= low if closed else value > low)
    if not ok:
        raise ValueError(f'{name}: {value!r} must be a finite number '
                         f'{">=" if closed else ">"} {low:g}')


def _analyze(args) -> int:
    from ..model.contraction import certify
    M = parse_matrix(args.matrix)
    _positive('--dt', args.dt)
    _positive('--max-peak', args.max_peak, 1.0, closed=True)
    weights = None
    if args.weights:
        try:
            weights = json.loads(args.weights)
        except json.JSONDecodeError as e:
            raise ValueError(f'--weights: {args.weights!r} is not JSON ({e.msg})') from e
        if not isinstance(weights, list) or len(weights) != len(M) or not all(
                isinstance(w, (int, float)) and not isinstance(w, bool) and
                math.isfinite(w) and w > 0 for w in weights):
            raise ValueError(f'--weights: {args.weights!r} must be a list of {len(M)} finite '
                             'numbers > 0 (one per row of the matrix)')
    elif args.norm == 'weighted':
        raise ValueError('--weights: the weighted norm needs them, e.g. --weights '
                         f"'{[1.0] * len(M)}'")
    cert = certify(M, norm=args.norm, weights=weights, max_peak=args.max_peak, dt=args.dt)
    _emit(certificate_fields(cert), args.json, print_certificate)
    return 0 if cert.contracting else 1


def _existing_ancestor(path: str) -> str:
    here = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(here):
        here = os.path.dirname(here)
    return here


def check_output(flag: str, path: str, folder: bool) -> None:
    """Check an output path before the work starts (ValueError naming the flag and rule).

    ``folder``: the path is a folder to create or reuse (else a file to write): a file
    there (a folder there) is refused, and so is a place that cannot be created or written.
    """
    if folder and os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f'{flag}: {path!r} is a file, not a folder')
    if not folder and os.path.isdir(path):
        raise ValueError(f'{flag}: {path!r} is a folder; give the file to write')
    base = _existing_ancestor(path)
    if not os.path.isdir(base):
        raise ValueError(f'{flag}: {path!r} cannot be created: {base!r} is a file')
    if not os.access(base, os.W_OK) or (os.path.exists(path) and not os.access(path, os.W_OK)):
        raise ValueError(f'{flag}: {path!r} is not writable')


def _simulate(args) -> int:
    from .plots import run_figures
    from ..params.config import load_config
    from ..paths import config_file
    from ..sim.simulation import simulate
    _positive('--duration', args.duration)
    _positive('--dt', args.dt)
    check_output('--out', args.out, folder=True)
    cfg = load_config(config_file(args.config), args.node, joint=args.joint)
    dt = args.dt if args.dt is not None else 1.0 / cfg['simulator.rate']
    res = simulate(cfg.design, cfg.scenario(), args.duration, dt, cfg.limits)
    os.makedirs(args.out, exist_ok=True)
    csv = os.path.join(args.out, 'simulation.csv')
    res.write_csv(csv)
    table = res.table()
    err = table['omega_hat'] - table['omega']
    after = table['t'] >= min(args.duration / 2, 0.5)
    summary = {
        'samples': int(len(res.t)), 'accepted': int(len(res.estimate.t)),
        'skipped': {r: sum(1 for _, x in res.estimate.skipped if x == r)
                    for r in sorted({x for _, x in res.estimate.skipped})},
        'velocity_rmse': float(np.sqrt(np.mean(err ** 2))),
        'velocity_rmse_second_half': float(np.sqrt(np.mean(err[after] ** 2))),
        'velocity_max_abs_error_second_half': float(np.max(np.abs(err[after]))),
        'predicted_velocity_noise_std': cfg.prediction.velocity_std,
        'max_error_norm_ratio': float(np.max(res.error_norm_ratio)),
        'final_error_norm_ratio': float(res.error_norm_ratio[-1]),
        'contracting': res.certificate.contracting, 'certified_rate': res.certificate.rate,
        'csv': csv,
    }
    if not args.no_plots:
        summary['figures'] = run_figures(args.out, table, list(cfg.design.system.state_names),
                                         list(cfg.design.system.state_units) or
                                         [''] * cfg.design.system.n, cfg.motor.kind)
    _emit(summary, args.json, _print_summary)
    return 0


def _joints_to_replay(bags, args) -> list:
    """Return, per bag, the joints to replay: --joint, else every joint of a many-joint file."""
    from .bagsamples import joints_for
    from ..io.bag import BagReader
    if args.joint is not None:
        return [[args.joint] for _ in bags]
    out = []
    for bag in bags:
        try:
            reader = BagReader(bag)
            reader.topics()
            out.append(list(joints_for(reader, args.config, args.node)) or [None])
        except (ValueError, OSError):  # the bag's own replay reports it
            out.append([None])
    return out


def _replay(args) -> int:
    from .fleet import plan, run_fleet, table
    from .replay import replay
    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f'--jobs: {args.jobs!r} must be an integer >= 1')
    check_output('--out', args.out, folder=True)
    bags, single = plan(args.bag)
    joints = _joints_to_replay(bags, args)
    if single and len(joints[0]) == 1:
        s = replay(bags[0], args.out, args.config, args.node, args.joint_topic,
                   plots=not args.no_plots, progress=not args.no_progress,
                   joint=joints[0][0])
        with open(os.path.join(args.out, 'summary.json'), 'w', encoding='utf-8') as f:
            json.dump({'status': 'ok', **jsonable(s)}, f, indent=2)
        _emit(s, args.json, _print_summary)
        return 0
    results = run_fleet(bags, args.out, args.jobs, args.config, args.node, args.joint_topic,
                        plots=not args.no_plots, progress=not args.no_progress,
                        joints=joints, single=single, replay_one=replay)
    if args.json:
        json.dump(jsonable(results), sys.stdout, indent=2, allow_nan=False)
        sys.stdout.write('\n')
    else:
        print(table(results))
    return 2 if any(r['status'] != 'ok' for r in results) else 0


def _record(args) -> int:
    from .record import record
    from ..paths import config_file
    _positive('--duration', args.duration)
    check_output('--out', args.out, folder=True)
    _emit(record(config_file(args.config), args.duration, args.out, node=args.node),
          False, _print_summary)
    return 0


def _identify(args) -> int:
    from .identify_bag import identify_bag
    check_output('--out', args.out, folder=False)
    s = identify_bag(args.bag, args.out, args.config, args.model, args.hold_out,
                     args.joint_topic, args.node, args.joint)
    _emit(s, args.json, _print_summary)
    return 0


def _add_tune(sub) -> None:
    """Add the ``tune`` verb."""
    t = sub.add_parser('tune', help='certificate, disturbance bound and noise prediction')
    t.add_argument('config', help='ROS 2 parameter file (config/*.yaml, or a shipped name)')
    t.add_argument('--node', default='observer', help='node section to read besides /**')
    t.add_argument('--joint', help='the joint of a many-joint file (default: each in turn)')
    t.add_argument('--json', action='store_true')
    t.add_argument('--write', metavar='FILE', help='also write the file with the tuned gains '
                   '(observer.tuned_*), which then loads without tuning')
    t.set_defaults(func=_tune)


def _add_analyze(sub) -> None:
    """Add the ``analyze`` verb."""
    a = sub.add_parser('analyze', help='certificate of any square matrix')
    a.add_argument('--matrix', required=True, help="JSON, e.g. '[[-1, 20], [0, -2]]'")
    a.add_argument('--norm', default='spectral', choices=NORMS)
    a.add_argument('--weights', help='JSON list of positive weights (weighted norm)')
    a.add_argument('--max-peak', type=float, default=10.0, help='lyapunov: peak bound (>= 1)')
    a.add_argument('--dt', type=float, help='sample period [s] for the discrete check')
    a.add_argument('--json', action='store_true')
    a.set_defaults(func=_analyze)


def _add_simulate(sub) -> None:
    """Add the ``simulate`` verb."""
    s = sub.add_parser('simulate', help='simulate plant and observer')
    s.add_argument('config')
    s.add_argument('--node', default='observer')
    s.add_argument('--duration', type=float, required=True, help='[s]')
    s.add_argument('--joint', help='the joint of a many-joint file')
    s.add_argument('--dt', type=float, help='sample period [s] (default 1 / simulator.rate)')
    s.add_argument('--out', required=True, help='output folder')
    s.add_argument('--no-plots', action='store_true')
    s.add_argument('--json', action='store_true')
    s.set_defaults(func=_simulate)


def _add_replay(sub) -> None:
    """Add the ``replay`` verb (one bag, or several in parallel)."""
    r = sub.add_parser('replay', help='run the observer over a bag (folder or .mcap), or '
                                      'over several bags in parallel (see fleet.py)')
    r.add_argument('bag', nargs='+', metavar='BAG',
                   help='a bag (folder or .mcap); several, or a folder of bags: each into '
                        'OUT/<bag name>/ in parallel, with a table of them')
    r.add_argument('--config', help='parameter file (default: the one stored in the bag, '
                                    'else config/ctms_pm_motor.yaml, with a warning)')
    r.add_argument('--node', default='observer')
    r.add_argument('--out', required=True)
    r.add_argument('--no-plots', action='store_true')
    r.add_argument('--no-progress', action='store_true')
    r.add_argument('--json', action='store_true')
    r.add_argument('--joint-topic', default='/joint_states')
    r.add_argument('--joint', help='the joint to replay, of a many-joint parameter file '
                                   '(io.joint_names; default: each, into OUT/<joint>/)')
    r.add_argument('--jobs', type=int, default=None,
                   help='bags replayed at once (several bags; default: the number of cores)')
    r.set_defaults(func=_replay)


def _add_record(sub) -> None:
    """Add the ``record`` verb."""
    c = sub.add_parser('record', help='simulate and record the measured topics as a bag')
    c.add_argument('config')
    c.add_argument('--node', default='simulator')
    c.add_argument('--duration', type=float, required=True)
    c.add_argument('--out', required=True, help='bag folder to create')
    c.set_defaults(func=_record)


def _add_identify(sub) -> None:
    """Add the ``identify`` verb."""
    i = sub.add_parser('identify', help='identify the motor and noise from a bag')
    i.add_argument('bag')
    i.add_argument('--config', help='seed parameter file: the motor kind, the joint and '
                                    'topics, and what the data cannot tell (J without a '
                                    'torque constant or voltage; R, L without a voltage)')
    i.add_argument('--out', required=True, help='parameter file to write')
    i.add_argument('--model', default='auto', choices=('auto', 'current_filtered', 'full'),
                   help='observer model to fit the noise for (auto: full when the bag has '
                        'the voltage, else current_filtered)')
    i.add_argument('--hold-out', type=float, default=0.25,
                   help='fraction of the data, at its end, kept out of the fit to judge it')
    i.add_argument('--joint-topic', default='/joint_states')
    i.add_argument('--joint', help='the joint to identify, of a many-joint seed file '
                                   '(default: each; the file written has them all)')
    i.add_argument('--node', default='observer')
    i.add_argument('--json', action='store_true')
    i.set_defaults(func=_identify)


def parser() -> argparse.ArgumentParser:
    """Return the argument parser of every verb."""
    p = argparse.ArgumentParser(prog='python -m dcmotor_observer',
                                description='Contraction-certified DC motor velocity '
                                            'observers (all values SI).')
    sub = p.add_subparsers(dest='verb', required=True)
    for add in (_add_tune, _add_analyze, _add_simulate, _add_replay, _add_record,
                _add_identify):
        add(sub)
    return p


def main(argv: Optional[List[str]] = None) -> int:
    """Run one verb; return the exit status (2: bad input)."""
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError) as e:
        sys.stderr.write(f'error: {e}\n')
        return 2
    except BrokenPipeError:
        return 0
    except KeyboardInterrupt:
        return 130


def _verb(name: str):
    def run() -> int:
        return main([name] + sys.argv[1:])
    run.__name__ = f'{name}_main'
    return run


tune_main = _verb('tune')
analyze_main = _verb('analyze')
simulate_main = _verb('simulate')
replay_main = _verb('replay')
record_main = _verb('record')
identify_main = _verb('identify')


if __name__ == '__main__':
    sys.exit(main())
