"""Command line: ``python -m dcmotor_observer <verb>`` (also ``ros2 run dcmotor_observer <verb>``).

Verbs:
  tune CONFIG [--json]          the certificate of the configured observer
  analyze --matrix M [--json]   the same certificate fields for any square matrix
  simulate CONFIG --duration S --out DIR
                                plant + observer: DIR/simulation.csv and the figures
  replay BAG [--config C] --out DIR
                                the observer over a recorded bag (see replay.py)
  record CONFIG --duration S --out BAG
                                simulate and write the measured topics as a bag

No ROS needed for any of them. Exit status 2 on bad input, with a message
naming the field, the value and the rule.
"""

import argparse
import json
import os
import sys
from typing import List, Optional

import numpy as np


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
    """Print a certificate as a readable table."""
    lines = []
    for key in ('motor', 'observer', 'structure', 'free_gains'):
        if key in fields:
            lines.append(f'{key:>22}: {fields[key]}')
    for key in ('A', 'C', 'G', 'error_matrix'):
        if key in fields:
            lines += _matrix_lines(key, fields[key])
    eig = ', '.join(f'{re:.6g}' + (f'{im:+.6g}j' if abs(im) > 0 else '')
                    for re, im in fields['eigenvalues'])
    rows = [
        ('norm', fields['norm']),
        ('log norm (certified)', f'{_fmt(fields["log_norm"])} 1/s'),
        ('log norm mu2 (10)', f'{_fmt(fields["log_norm_spectral"])} 1/s'),
        ('Gershgorin bound', f'{_fmt(fields["gershgorin_bound"])} 1/s'),
        ('Proposition 2', f'{fields["proposition2"]} (alpha (16) = '
                          f'{_fmt(fields["proposition2_alpha"])})'),
        ('eigenvalues', eig),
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
    for c in fields.get('conditions', []):
        rows.append(('condition', c))
    lines += [f'{k:>22}: {v}' for k, v in rows]
    lines.append(f'{"verdict":>22}: {fields["reason"]}')
    out.write('\n'.join(lines) + '\n')


def _tune(args) -> int:
    from .config import load_config
    cfg = load_config(args.config, args.node)
    d = cfg.design
    cert = d.certificate()
    s = d.system
    fields = {
        'motor': cfg.motor.kind, 'observer': d.model.name, 'structure': d.model.equation,
        'free_gains': {'gains': list(d.gains), 'velocity_gain': d.velocity_gain,
                       'load_gain': d.load_gain, 'estimate_load': d.estimate_load},
        'states': list(s.state_names), 'outputs': list(s.output_names),
        'A': s.A.tolist(), 'B': s.B.tolist(), 'C': s.C.tolist(), 'Z': s.Z.tolist(),
        'G': d.G.tolist(),
    }
    fields.update(certificate_fields(cert))
    if args.json:
        json.dump(fields, sys.stdout, indent=2)
        sys.stdout.write('\n')
    else:
        print_certificate(fields)
    return 0 if cert.contracting or cfg['observer.allow_non_contracting'] else 1


def _analyze(args) -> int:
    from .contraction import certify
    try:
        M = json.loads(args.matrix)
    except json.JSONDecodeError as e:
        raise ValueError(f'--matrix: {args.matrix!r} is not JSON ({e.msg}); write e.g. '
                         "'[[-1, 20], [0, -2]]'") from e
    M = np.asarray(M, dtype=float)
    weights = json.loads(args.weights) if args.weights else None
    cert = certify(M, norm=args.norm, weights=weights, max_peak=args.max_peak, dt=args.dt)
    fields = certificate_fields(cert)
    if args.json:
        json.dump(fields, sys.stdout, indent=2)
        sys.stdout.write('\n')
    else:
        print_certificate(fields)
    return 0


def _simulate(args) -> int:
    from .config import load_config
    from .plots import run_figures
    from .simulation import simulate
    cfg = load_config(args.config, args.node)
    dt = args.dt or 1.0 / cfg['simulator.rate']
    res = simulate(cfg.design, cfg.plant(), cfg.plant_initial_state(), cfg.plant_inputs(),
                   cfg.profile('simulator.load'), args.duration, dt, cfg.sensors(), cfg.limits)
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
        'max_error_norm_ratio': float(np.max(res.error_norm_ratio)),
        'final_error_norm_ratio': float(res.error_norm_ratio[-1]),
        'contracting': res.certificate.contracting, 'certified_rate': res.certificate.rate,
        'csv': csv,
    }
    if not args.no_plots:
        summary['figures'] = run_figures(args.out, table, list(cfg.design.system.state_names),
                                         list(cfg.design.system.state_units) or
                                         [''] * cfg.design.system.n, cfg.motor.kind)
    if args.json:
        json.dump(summary, sys.stdout, indent=2)
        sys.stdout.write('\n')
    else:
        for k, v in summary.items():
            print(f'{k:>34}: {_fmt(v) if not isinstance(v, list) else ", ".join(v)}')
    return 0


def _replay(args) -> int:
    from .replay import replay_main
    return replay_main(args)


def _record(args) -> int:
    from .replay import record_main
    return record_main(args)


def parser() -> argparse.ArgumentParser:
    """Return the argument parser of every verb."""
    p = argparse.ArgumentParser(prog='python -m dcmotor_observer',
                                description='Contraction-tuned DC motor velocity observers '
                                            '(all values SI).')
    sub = p.add_subparsers(dest='verb', required=True)
    t = sub.add_parser('tune', help='certificate of the configured observer')
    t.add_argument('config', help='ROS 2 parameter file (config/*.yaml)')
    t.add_argument('--node', default='observer', help='node section to read besides /**')
    t.add_argument('--json', action='store_true')
    t.set_defaults(func=_tune)
    a = sub.add_parser('analyze', help='certificate of any square matrix')
    a.add_argument('--matrix', required=True, help="JSON, e.g. '[[-1, 20], [0, -2]]'")
    a.add_argument('--norm', default='spectral', choices=('spectral', 'weighted', 'lyapunov'))
    a.add_argument('--weights', help='JSON list of positive weights (weighted norm)')
    a.add_argument('--max-peak', type=float, default=10.0, help='lyapunov: peak bound')
    a.add_argument('--dt', type=float, help='sample period [s] for the discrete check')
    a.add_argument('--json', action='store_true')
    a.set_defaults(func=_analyze)
    s = sub.add_parser('simulate', help='simulate plant and observer')
    s.add_argument('config')
    s.add_argument('--node', default='observer')
    s.add_argument('--duration', type=float, required=True, help='[s]')
    s.add_argument('--dt', type=float, help='sample period [s] (default 1 / simulator.rate)')
    s.add_argument('--out', required=True, help='output folder')
    s.add_argument('--no-plots', action='store_true')
    s.add_argument('--json', action='store_true')
    s.set_defaults(func=_simulate)
    r = sub.add_parser('replay', help='run the observer over a bag (folder or .mcap)')
    r.add_argument('bag')
    r.add_argument('--config', help='parameter file (default: the one stored in the bag, '
                                    'else config/ctms_pm_motor.yaml)')
    r.add_argument('--node', default='observer')
    r.add_argument('--out', required=True)
    r.add_argument('--no-plots', action='store_true')
    r.add_argument('--no-progress', action='store_true')
    r.add_argument('--json', action='store_true')
    r.add_argument('--joint-topic', default='/joint_states')
    r.set_defaults(func=_replay)
    c = sub.add_parser('record', help='simulate and record the measured topics as a bag')
    c.add_argument('config')
    c.add_argument('--node', default='simulator')
    c.add_argument('--duration', type=float, required=True)
    c.add_argument('--out', required=True, help='bag folder to create')
    c.set_defaults(func=_record)
    return p


def main(argv: Optional[List[str]] = None) -> int:
    """Run one verb; return the exit status (2: bad input)."""
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except ValueError as e:
        sys.stderr.write(f'error: {e}\n')
        return 2
    except BrokenPipeError:
        return 0


def _verb(name: str):
    def run() -> int:
        return main([name] + sys.argv[1:])
    run.__name__ = f'{name}_main'
    return run


tune_main = _verb('tune')
analyze_main = _verb('analyze')
simulate_main = _verb('simulate')
replay_cli_main = _verb('replay')
record_cli_main = _verb('record')


if __name__ == '__main__':
    sys.exit(main())
