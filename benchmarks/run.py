"""Benchmarks: accuracy and speed against what users would use instead; writes BENCHMARKS.md.

    python benchmarks/run.py [--quick] [--out BENCHMARKS.md]

Every comparison runs side by side in one process on the same data; speed is reported
as ratios (machines are noisy). The live-node part is benchmarks/live.py (three
processes per run; --no-live skips it). --quick (CI) uses short runs: it proves the scripts
work, its numbers are not the ones to quote.

Accuracy, per motor and scenario (encoder 4096 counts/rev, current noise, voltage
square wave; an unmodelled load step; a motor parameter J off by +-20 %): velocity RMSE
and maximum error after the initial transient (t > 0.5 s), and the peak of
||e(t)|| / ||e(0)|| (in the norm a design is certified in, ||T e||, and in the plain norm
of the observer coordinates) for
  paper        this package, the paper's gains (26)/(31)/(41)
  auto         this package, auto-tuned in the lyapunov norm; its bandwidth bound the
               best of pi/(10 dt) x 1, 1/2, 1/4, 1/8 on the tuning run
  auto+load    this package, auto-tuned with load estimation, the bound picked alike
  fd           backward finite difference of the encoder
  fd+lowpass   fd through a first-order low-pass, cutoff the best of a sweep on this run
  luenberger   the same output-injection form, G placed by python-control's place at the
               eigenvalues of the paper design (a repeated one perturbed by 1 %)
  kalman       a steady-state Kalman filter (control.dlqe) on the same form, process noise
               tuned on a different run (other seed, other voltage profile)
"""

import argparse
from dataclasses import replace
import datetime
import json
import math
import os
import platform
import sys
import tempfile
import time

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import numpy as np  # noqa: E402
from scipy.linalg import expm  # noqa: E402
from scipy.signal import lfilter  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, ROOT)
sys.path.insert(0, HERE)

from dcmotor_observer.config import load_config  # noqa: E402
from dcmotor_observer.estimator import Estimator  # noqa: E402
from dcmotor_observer.motors import make_observer_model  # noqa: E402
from dcmotor_observer.observer import Observer  # noqa: E402
from dcmotor_observer.profiles import Profile  # noqa: E402
from dcmotor_observer.simulation import run_plant, SensorModel  # noqa: E402
from dcmotor_observer.tuning import auto_tune  # noqa: E402

MOTORS = {  # config, load step [N*m] (unmodelled), current noise [A]
    'armature (CTMS)': ('ctms_pm_motor.yaml', 0.005, 0.001),
    'series (Chiasson-Mehta)': ('series_chiasson_mehta.yaml', 0.02, 0.005),
    'field, sensorless (Modelica)': ('field_modelica.yaml', 5.0, 0.05),
}
SETTLE = 0.5


def _run(cfg, duration, dt, load, seed, noise, profile=None):
    inputs = cfg.plant_inputs()
    if profile is not None:
        inputs['armature_voltage'] = profile
    return run_plant(cfg.plant(), cfg.plant_initial_state(), inputs, load, duration, dt,
                     SensorModel(4096, noise, seed))


def _estimate(design, run):
    sig = {k: v for k, v in run.measured.items() if k in design.model.signals}
    est = Estimator(design).process({'t': run.t, **sig})
    w = np.full(len(run.t), np.nan)
    w[est.index] = est.physical['velocity']
    S = np.full((len(run.t), design.system.n), np.nan)
    S[est.index] = est.states
    return w, S


def _linear_observer(design, G, run):
    obs = Observer(design.system, G, x0_default=design.x0_default())
    Y, U, tau = design.model.measurements({k: v for k, v in run.measured.items()
                                           if k in design.model.signals})
    S = obs.run(run.t, Y, U, tau)
    return S[:, design.model.velocity_index], S


def _kalman(design, run, q, dt, noise):
    """Steady-state discrete KF on the output-injection form, process noise q on omega."""
    import control
    s = design.system
    n = s.n
    Ad = expm(s.A * dt)
    Gam = _gamma(s.A, dt)
    W = np.eye(n) * 1e-6  # a little on every state: the integrators need it for the DARE
    W[design.model.velocity_index, design.model.velocity_index] = q
    qpos = (2 * math.pi / 4096) ** 2 / 12
    Rn = np.diag([qpos if name == 'position' else max(noise, 1e-6) ** 2
                  for name in s.output_names])
    if design.model.name == 'series':
        Rn[1, 1] = (noise / 1.0) ** 2  # ln|i| noise ~ noise / |i| (|i| ~ 1 A)
    if design.model.name == 'field':
        Rn[0, 0] = (noise / 1.0) ** 2
    L, _, _ = control.dlqe(Ad, np.eye(n), s.C, W, Rn)
    Y, U, tau = design.model.measurements({k: v for k, v in run.measured.items()
                                           if k in design.model.signals})
    drive = U @ s.B.T + s.g(Y, U) + np.outer(tau, s.Z[:, 0])
    x = np.linalg.pinv(s.C) @ Y[0]
    out = np.empty((len(run.t), n))
    out[0] = x
    for k in range(1, len(run.t)):
        if not np.all(np.isfinite(x)):
            out[k:] = np.nan  # diverged (this q is then not chosen)
            break
        xp = Ad @ x + Gam @ drive[k - 1]
        x = xp + L @ (Y[k] - s.C @ xp)
        out[k] = x
    return out[:, design.model.velocity_index], out


def _gamma(A, dt):
    n = A.shape[0]
    E = np.zeros((2 * n, 2 * n))
    E[:n, :n] = A * dt
    E[:n, n:] = np.eye(n) * dt
    return expm(E)[:n, n:]


def _fd(run):
    th = run.measured['position']
    w = np.empty_like(th)
    w[1:] = np.diff(th) / np.diff(run.t)
    w[0] = 0.0
    return w


def _lowpass(w, dt, fc):
    a = math.exp(-2 * math.pi * fc * dt)
    return lfilter([1 - a], [1, -a], w)


def _peak(S_hat, S, T=None):
    E = S - S_hat
    if T is not None:
        E = E @ np.asarray(T, dtype=float).T
    err = np.linalg.norm(E, axis=1)
    return float(np.nanmax(err / err[0])) if err[0] > 0 else float('nan')


def _metrics(t, w_hat, w, S_hat=None, S=None, T=None):
    """RMSE and max error after SETTLE; peak ||e(t)||/||e(0)|| (plain, and in ||T e||)."""
    late = t > SETTLE
    e = w_hat - w
    out = {'rmse': float(np.sqrt(np.nanmean(e[late] ** 2))),
           'max': float(np.nanmax(np.abs(e[late])))}
    if S_hat is not None:
        out['peak'] = _peak(S_hat, S)
        if T is not None:
            out['peak_certified'] = _peak(S_hat, S, T)
    return out


def _bandwidths(dt, quick):
    """Bandwidth bounds [rad/s] the auto designs are tuned at (the best is picked)."""
    bw = math.pi / (10 * dt)
    return [bw] if quick else [bw, bw / 2, bw / 4, bw / 8]


def accuracy(quick: bool) -> list:
    """Return the accuracy table rows."""
    duration = 2.0 if quick else 6.0
    dt = 1e-3
    rows = []
    for motor, (cfile, load_nm, noise) in MOTORS.items():
        cfg = load_config(os.path.join(ROOT, 'config', cfile))
        base = cfg.design
        scenarios = {
            'nominal': (Profile(), {}),
            'unmodelled load step': (Profile('step', 0.0, load_nm, 1.0, 1.0), {}),
            'J +20 %': (Profile(), {'J': cfg.motor.J * 1.2}),
            'J -20 %': (Profile(), {'J': cfg.motor.J * 0.8}),
        }
        if quick:
            scenarios = dict(list(scenarios.items())[:2])
        wrong_cache = {}
        for scen, (load, wrong) in scenarios.items():
            run = _run(cfg, duration, dt, load, seed=1, noise=noise)
            tune_run = _run(cfg, duration, dt, load, seed=2, noise=noise,
                            profile=Profile('sine', 0.0, 12.0, 0.7)
                            if cfg.motor.kind != 'field' else None)
            key = tuple(sorted(wrong.items()))
            if key not in wrong_cache:
                motor_p = replace(cfg.motor, **wrong)
                model = make_observer_model(
                    motor_p, 'current_fed' if base.model.name == 'current_fed' else 'full')
                paper = replace(base, model=model)
                tuned = {}
                for load_state in (False, True):
                    for bw in _bandwidths(dt, quick):
                        try:
                            tuned[(load_state, bw)] = auto_tune(replace(
                                paper, norm='lyapunov', max_peak=10.0,
                                estimate_load=load_state), dt, bw)
                        except ValueError:
                            pass  # no contracting gains within this bound
                wrong_cache[key] = (paper, tuned)
            paper, tuned = wrong_cache[key]

            def best(load_state):
                """The auto design whose bandwidth bound did best on the tuning run."""
                cands = {bw: d for (ls, bw), d in tuned.items() if ls == load_state}
                score = {bw: _metrics(tune_run.t, _estimate(d, tune_run)[0],
                                      tune_run.true['velocity'])['rmse']
                         for bw, d in cands.items()}
                bw = min(score, key=score.get)
                return cands[bw], bw
            (auto, bw_auto), (autol, bw_autol) = best(False), best(True)
            truth = run.true['velocity']
            S_true = paper.model.from_plant(run.X)
            S_true_l = np.column_stack([S_true, run.true['load_torque'] / cfg.motor.J])
            res = {}
            for name, d, bw in (('paper', paper, None), ('auto', auto, bw_auto),
                                ('auto+load', autol, bw_autol)):
                w_hat, S_hat = _estimate(d, run)
                res[name] = _metrics(run.t, w_hat, truth, S_hat,
                                     S_true_l if d.estimate_load else S_true,
                                     d.certificate().transform)
                if bw is not None:
                    res[name]['bandwidth'] = bw
            if 'position' in paper.model.signals:  # a sensorless motor has no encoder
                fd = _fd(run)
                res['fd'] = _metrics(run.t, fd, truth)
                best = min((_metrics(run.t, _lowpass(fd, dt, fc), truth)['rmse'], fc)
                           for fc in (1, 2, 5, 10, 20, 50, 100, 200))
                res['fd+lowpass'] = {**_metrics(run.t, _lowpass(fd, dt, best[1]), truth),
                                     'cutoff_hz': best[1]}
            import control
            eig = np.linalg.eigvals(paper.error_matrix)
            # place() needs distinct eigenvalues: spread a repeated real one by 1 %
            # (complex ones are distinct conjugate pairs, kept as they are)
            spread = []
            for e in eig:
                while any(abs(e - f) < 1e-6 * max(abs(e), 1.0) for f in spread):
                    e = e * 1.01 if abs(e.imag) < 1e-12 else e
                    if abs(e.imag) >= 1e-12:
                        break
                spread.append(e)
            eig = np.array(spread)
            G = control.place(paper.system.A.T, paper.system.C.T, eig).T
            w_hat, S_hat = _linear_observer(paper, G, run)
            res['luenberger'] = _metrics(run.t, w_hat, truth, S_hat, S_true)
            scores = {}
            for q in [10.0 ** k for k in range(-2, 9)]:
                try:
                    w_q = _kalman(paper, tune_run, q, dt, noise)[0]
                except np.linalg.LinAlgError:
                    continue  # no stabilising Riccati solution for this q
                rmse = _metrics(tune_run.t, w_q, tune_run.true['velocity'])['rmse']
                if math.isfinite(rmse):
                    scores[q] = rmse
            best_q = min(scores, key=scores.get)
            w_hat, S_hat = _kalman(paper, run, best_q, dt, noise)
            res['kalman'] = {**_metrics(run.t, w_hat, truth, S_hat, S_true), 'q': best_q}
            rows.append({'motor': motor, 'scenario': scen, 'results': res})
            print(f'  accuracy: {motor}, {scen}: done', file=sys.stderr)
    return rows


def _timeit(fn, n):
    t0 = time.perf_counter()
    fn(n)
    return (time.perf_counter() - t0) / n


def speed(quick: bool) -> dict:
    """Return the speed measurements (seconds per sample and ratios)."""
    from filterpy.kalman import KalmanFilter
    cfg = load_config(os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'))
    design = cfg.design
    n_steps = 2000 if quick else 20000
    obs = design.make_observer()
    y, u = np.array([0.1, 0.2]), np.array([1.0])
    yl, ul = y.tolist(), u.tolist()
    clock = [0]

    def ours(n):  # the live path: Observer.step_one, plain floats
        for _ in range(n):
            clock[0] += 1
            obs.step_one(1e-3 * clock[0], yl, ul)

    def ours_batch(n):
        t = 1e-3 * np.arange(n)
        Observer(design.system, design.G).run(t, np.tile(y, (n, 1)), np.tile(u, (n, 1)))
    kf = KalmanFilter(dim_x=3, dim_z=2)
    kf.F = expm(design.system.A * 1e-3)
    kf.H = design.system.C
    kf.Q *= 1e-3
    kf.R *= 1e-4

    def filterpy_kf(n):
        for _ in range(n):
            kf.predict()
            kf.update(y)
    rounds = []
    for _ in range(3):  # interleaved, side by side
        rounds.append((_timeit(ours, n_steps), _timeit(filterpy_kf, n_steps),
                       _timeit(ours_batch, n_steps * 10)))
    o, f, b = (min(r[i] for r in rounds) for i in range(3))
    out = {'step (step_one) [us]': o * 1e6, 'filterpy predict+update [us]': f * 1e6,
           'batch per sample [us]': b * 1e6, 'filterpy / step': f / o,
           'filterpy / batch': f / b}
    # replay throughput: end to end (decode, estimate, write) and compute only
    from dcmotor_observer.replay import record, replay
    seconds = 5.0 if quick else 60.0
    with tempfile.TemporaryDirectory() as tmp:
        bag = os.path.join(tmp, 'bag')
        record(os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'), seconds, bag)
        t0 = time.perf_counter()
        s = replay(bag, os.path.join(tmp, 'out'), None, plots=False, progress=False)
        e2e = time.perf_counter() - t0
        from dcmotor_observer.bag import BagReader
        t0 = time.perf_counter()
        n_read = sum(1 for m in BagReader(bag).messages() if m.decode() is not None)
        read = time.perf_counter() - t0
        run = _run(cfg, seconds, 1e-3, Profile(), 1, 0.001)
        sig = {k: v for k, v in run.measured.items() if k in design.model.signals}
        t0 = time.perf_counter()
        Estimator(design).process({'t': run.t, **sig})
        comp = time.perf_counter() - t0
    out.update({'replay samples': s['samples_estimated'],
                'replay messages read (4 per sample) + written (3 per sample)':
                    n_read + 3 * s['samples_estimated'],
                'replay end-to-end [samples/s]': s['samples_estimated'] / e2e,
                'replay: read + decode only, share of end-to-end': read / e2e,
                'estimator compute only (Estimator.process) [samples/s]': len(run.t) / comp,
                'estimator compute only, share of end-to-end':
                    (s['samples_estimated'] / (len(run.t) / comp)) / e2e})
    return out


def _fmt(x):
    if isinstance(x, float):
        return f'{x:.3g}'
    return str(x)


def markdown(acc: list, spd: dict, quick: bool) -> str:
    """Return BENCHMARKS.md."""
    import numpy
    import scipy
    lines = ['# Benchmarks', '',
             f'Generated by `python benchmarks/run.py{" --quick" if quick else ""}` on '
             f'{datetime.date.today().isoformat()}: {platform.machine()}, '
             f'{os.cpu_count()} cores, {platform.processor() or "cpu"}, Python '
             f'{platform.python_version()}, numpy {numpy.__version__}, scipy '
             f'{scipy.__version__}.', '']
    if quick:
        lines += ['**Quick mode: short runs that prove the scripts work; not the numbers '
                  'to quote.**', '']
    lines += ['## Accuracy', '',
              'Velocity RMSE / max |error| [rad/s] after t = 0.5 s; peak = max '
              '||e(t)||/||e(0)|| over the whole run, in the norm the design is certified '
              'in (||T e||, T from its certificate: "certified") and in the plain norm of '
              'the observer coordinates ("plain"); the differences have no state, so no '
              'peak. Encoder 4096 counts/rev, current noise as in the config. See the '
              "docstring of `benchmarks/run.py` for the methods; the auto designs' "
              'bandwidth bounds and the Kalman q were picked on the tuning run:', '']
    methods = ['paper', 'auto', 'auto+load', 'fd', 'fd+lowpass', 'luenberger', 'kalman']
    lines.append('| motor | scenario | ' + ' | '.join(methods) + ' |')
    lines.append('|---|---|' + '---|' * len(methods))
    for r in acc:
        cells = []
        for m in methods:
            x = r['results'].get(m)
            if x is None:
                cells.append('n/a')
                continue
            peak, cert = x.get('peak'), x.get('peak_certified')
            extra = []
            if cert is not None and math.isfinite(cert):
                extra.append(f'peak {cert:.3g} certified')
            if peak is not None and math.isfinite(peak):
                extra.append(f'{peak:.3g} plain')
            cells.append(f'{x["rmse"]:.3g} / {x["max"]:.3g}' +
                         (f' ({", ".join(extra)})' if extra else ''))
        lines.append(f'| {r["motor"]} | {r["scenario"]} | ' + ' | '.join(cells) + ' |')
    lines += ['', 'Picked on the tuning run (other seed, sine voltage): bandwidth bound '
              '[rad/s] of auto / auto+load, fd+lowpass cutoff [Hz] (on this run), '
              'Kalman q:', '', '| motor | scenario | auto | auto+load | fd+lowpass | '
              'kalman q |', '|---|---|---|---|---|---|']
    for r in acc:
        x = r['results']
        lines.append(f'| {r["motor"]} | {r["scenario"]} | {x["auto"]["bandwidth"]:.3g} | '
                     f'{x["auto+load"]["bandwidth"]:.3g} | '
                     f'{x["fd+lowpass"]["cutoff_hz"] if "fd+lowpass" in x else "n/a"} | '
                     f'{x["kalman"]["q"]:.3g} |')
    lines += ['', '## Speed', '', 'Measured side by side in one process (step, filterpy, '
              'batch; replay on one 60 s bag).', '', '| quantity | value |', '|---|---|']
    for k, v in spd.items():
        if k != 'live':
            lines.append(f'| {k} | {_fmt(v)} |')
    if 'live' in spd:
        from live import table as live_table
        lines += ['', '## Live node', '', 'Three processes per run: source -> node -> sink '
                  '(`benchmarks/live.py`), CTMS config; latency = sink receive time - source '
                  'stamp; CPU from /proc (all threads of the node). At 1 kHz: median of '
                  f'{"1 run" if quick else "3 runs"} of {"2" if quick else "10"} s each, '
                  'the nodes alternating; the rate sweep runs each rate once.', '']
        lines += live_table(spd['live'])
    return '\n'.join(lines) + '\n'


def main(argv=None) -> int:
    """Run the benchmarks and write the report."""
    p = argparse.ArgumentParser(description='accuracy and speed benchmarks')
    p.add_argument('--quick', action='store_true', help='short runs (CI)')
    p.add_argument('--out', default=os.path.join(ROOT, 'BENCHMARKS.md'))
    p.add_argument('--json', help='also write the raw results here')
    p.add_argument('--no-live', action='store_true',
                   help='skip the live-node benchmark (it needs rclpy)')
    args = p.parse_args(argv)
    acc = accuracy(args.quick)
    spd = speed(args.quick)
    if not args.no_live:
        import live
        spd['live'] = live.run_all(args.quick)
    text = markdown(acc, spd, args.quick)
    with open(args.out, 'w') as f:
        f.write(text)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'accuracy': acc, 'speed': spd}, f, indent=2)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
