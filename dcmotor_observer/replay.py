"""Record a simulated run as a bag, and run the observer offline over any bag.

``record CONFIG --duration S --out BAG`` simulates the motor and writes what the
simulator node publishes (measured topics, truth) into a rosbag2 MCAP bag, with the
parameter file in its custom_data.

``replay BAG [--config C] --out DIR`` reads the measured topics of a bag (a folder or a
lone .mcap), feeds them in log-time order through :class:`~dcmotor_observer.stream.
SampleStream` -- the code the live node runs per message -- and estimates in batches of
``CHUNK`` samples; it writes ``DIR/estimates`` (a bag with the topics the live node
publishes), ``DIR/replay.csv``, ``DIR/replay.png`` (estimate against the truth when the
bag has ``true_state``, else against finite differences of the position), and prints a
summary. Memory stays bounded: samples, CSV rows and output messages are streamed; the
plot keeps at most ``PLOT_POINTS`` points.
"""

import io
import math
import os
import shutil
import sys
import tempfile
import time
from typing import Dict, List, Optional

import numpy as np

from .bag import BagReader, BagWriter, joint_state
from .config import load_config
from .paths import config_file
from .simulation import run_plant
from .stream import ESTIMATED_SIGNALS, HELD_SIGNALS, SampleStream

CHUNK = 20000
PLOT_POINTS = 20000
JOINT = 'sensor_msgs/msg/JointState'
FLOAT = 'std_msgs/msg/Float64'
CONFIG_KEY = 'dcmotor_observer.params_file'


def record(config_path: str, duration: float, out: str, start_ns: Optional[int] = None,
           node: str = 'simulator') -> dict:
    """Simulate the configured motor and write the simulator's topics to bag ``out``."""
    cfg = load_config(config_path, node)
    dt = 1.0 / cfg['simulator.rate']
    run = run_plant(cfg.plant(), cfg.plant_initial_state(), cfg.plant_inputs(),
                    cfg.profile('simulator.load'), duration, dt, cfg.sensors())
    start = time.time_ns() // 10 ** 9 * 10 ** 9 if start_ns is None else int(start_ns)
    joint = cfg['io.joint_name']
    with open(config_path, encoding='utf-8') as f:
        custom = {CONFIG_KEY: f.read()}
    inputs = cfg.plant().input_names
    currents = [n for n in ('armature_current', 'field_current') if n in run.measured]
    with BagWriter(out, custom) as w:
        for k, tk in enumerate(run.t):
            ns = start + int(round(tk * 1e9))
            # the simulator node's order: held inputs, then the trigger, then the truth
            for n in inputs + tuple(currents):
                w.write('/' + n, FLOAT, {'data': float(run.measured[n][k])}, ns)
            w.write('/joint_states', JOINT,
                    joint_state(ns, joint, [float(run.measured['position'][k])]), ns)
            w.write('/true_state', JOINT,
                    joint_state(ns, joint, [float(run.true['position'][k])],
                                [float(run.true['velocity'][k])],
                                [float(run.true['load_torque'][k])]), ns)
            for n in currents:
                w.write('/true_' + n, FLOAT, {'data': float(run.true[n][k])}, ns)
    return {'bag': out, 'samples': len(run.t), 'duration [s]': duration,
            'topics': sorted(w._counts)}


def _match_topics(reader: BagReader, needed: List[str], joint_topic: str) -> Dict[str, str]:
    """Map each needed signal topic name to a bag topic (by its last name component)."""
    types = reader.report.types
    out = {}
    for name in needed:
        want = joint_topic.strip('/').split('/')[-1] if name == 'joint_states' else name
        cands = [t for t in types if t.strip('/').split('/')[-1] == want]
        if name == 'joint_states' and joint_topic in types:
            cands = [joint_topic]
        if not cands:
            if name == 'load_torque':
                continue
            raise ValueError(f'bag: no topic {want!r}, needed by this observer; the bag has '
                             f'{", ".join(sorted(types)) or "no topics"}')
        if len(cands) > 1:
            raise ValueError(f'bag: {len(cands)} topics end in {want!r} ({", ".join(cands)}); '
                             'pass --joint-topic or remap when recording')
        expected = JOINT if name == 'joint_states' else FLOAT
        if types[cands[0]] != expected:
            raise ValueError(f'bag: topic {cands[0]} is {types[cands[0]]}, expected {expected}')
        out[cands[0]] = name
    return out


class _Progress:
    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.last = -1

    def __call__(self, done: int, total: int) -> None:
        if not self.enabled or total <= 0:
            return
        pct = int(100 * done / total)
        step = 1 if sys.stderr.isatty() else 10
        if pct // step != self.last // step:
            self.last = pct
            bar = '#' * (pct // 4)
            end = '\r' if sys.stderr.isatty() and pct < 100 else '\n'
            sys.stderr.write(f'replay [{bar:<25}] {pct:3d}%{end}')
            sys.stderr.flush()


def replay(bag: str, out: str, config: Optional[str] = None, node: str = 'observer',
           joint_topic: str = '/joint_states', plots: bool = True,
           progress: bool = True) -> dict:
    """Run the observer over a bag; write estimates (bag, CSV, plot); return the summary."""
    reader = BagReader(bag)
    reader.topics()
    if config is None and CONFIG_KEY in reader.report.custom_data:
        with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as f:
            f.write(reader.report.custom_data[CONFIG_KEY])
        try:
            cfg = load_config(f.name, node)
        finally:
            os.unlink(f.name)
        config_used = 'the parameter file stored in the bag'
    else:
        config_used = config_file(config or 'ctms_pm_motor.yaml')
        cfg = load_config(config_used, node)
    stream = SampleStream(cfg.design, cfg.limits, cfg['io.joint_name'])
    needed = ['joint_states'] if stream.trigger == ('position',) else []
    needed += [n for n in HELD_SIGNALS if n in cfg.design.model.signals or n == 'load_torque']
    topic_map = _match_topics(reader, needed, joint_topic)
    truth_topic = next((t for t in reader.report.types if t.endswith('true_state')), None)
    topics = list(topic_map) + ([truth_topic] if truth_topic else [])
    os.makedirs(out, exist_ok=True)
    est_bag = os.path.join(out, 'estimates')
    if os.path.exists(est_bag):
        shutil.rmtree(est_bag)
    writer = BagWriter(est_bag)
    csv = open(os.path.join(out, 'replay.csv'), 'w', encoding='utf-8')
    cols = ['stamp_ns', 't', 'omega_hat', 'omega_true', 'omega_fd', 'position_hat']
    csv.write(','.join(cols) + '\n')
    truth: Dict[int, float] = {}
    stats = {'n': 0, 'sq': 0.0, 'n_truth': 0, 'max': 0.0, 'sq_fd': 0.0, 'n_fd': 0}
    plot = {c: [] for c in cols}
    every = [1]
    prev_pos = [None, None]  # last (t, position) for finite differences
    pending: List[dict] = []
    joint = cfg['io.joint_name']

    def flush():
        if not pending:
            return
        batch = stream.process(pending)
        stamps = np.array([s['stamp_ns'] for s in pending], dtype=np.int64)[batch.index]
        positions = np.array([s.get('position', np.nan) for s in pending])[batch.index]
        rows = io.StringIO()
        for j, ns in enumerate(stamps.tolist()):
            phys = {k: float(v[j]) for k, v in batch.physical.items()}
            w_hat = phys['velocity']
            w_true = truth.pop(ns, math.nan)
            fd = math.nan
            if not math.isnan(positions[j]):
                if prev_pos[0] is not None and batch.t[j] > prev_pos[0]:
                    fd = (positions[j] - prev_pos[1]) / (batch.t[j] - prev_pos[0])
                prev_pos[0], prev_pos[1] = batch.t[j], positions[j]
            writer.write('/velocity', FLOAT, {'data': w_hat}, ns)
            writer.write('/estimate', JOINT, joint_state(
                ns, joint, [phys['position']] if 'position' in phys else [], [w_hat],
                [phys['load_torque']] if 'load_torque' in phys else []), ns)
            for name in ESTIMATED_SIGNALS:
                if name in phys:
                    writer.write(f'/estimate/{name}', FLOAT, {'data': phys[name]}, ns)
            stats['n'] += 1
            if not math.isnan(w_true):
                stats['sq'] += (w_hat - w_true) ** 2
                stats['n_truth'] += 1
                stats['max'] = max(stats['max'], abs(w_hat - w_true))
            if not math.isnan(fd):
                stats['sq_fd'] += (w_hat - fd) ** 2
                stats['n_fd'] += 1
            row = [ns, batch.t[j], w_hat, w_true, fd, phys.get('position', math.nan)]
            rows.write(f'{ns},' + ','.join(f'{x:.10g}' for x in row[1:]) + '\n')
            if stats['n'] % every[0] == 0:
                for c, x in zip(cols, row):
                    plot[c].append(x)
                if len(plot['t']) >= PLOT_POINTS:  # keep memory bounded: thin by 2
                    for c in cols:
                        plot[c] = plot[c][::2]
                    every[0] *= 2
        csv.write(rows.getvalue())
        pending.clear()
        for ns in [k for k in truth if k < (stamps[-1] if len(stamps) else 0)]:
            del truth[ns]  # truth without an estimate (a skipped sample)

    t0 = time.perf_counter()
    n_msgs = 0
    for m in reader.messages(topics, progress=_Progress(progress)):
        n_msgs += 1
        try:
            msg = m.decode()
        except Exception as e:  # a corrupt message: counted, never fatal
            stream.skips[f'undecodable:{m.topic}'] += 1
            if stream.skips[f'undecodable:{m.topic}'] == 1:
                reader.report.warnings.append(f'{m.topic}: undecodable message ({e})')
            continue
        if m.topic == truth_topic:
            ns = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            if len(msg.velocity):
                truth[ns] = float(msg.velocity[0])
            continue
        name = topic_map[m.topic]
        if name == 'joint_states':
            ns = msg.header.stamp.sec * 10 ** 9 + msg.header.stamp.nanosec
            sample = stream.joint_state(ns, msg.name, msg.position, m.log_time)
        else:
            sample = stream.scalar(name, msg.data, m.log_time)
        if sample is not None:
            pending.append(sample)
            if len(pending) >= CHUNK:
                flush()
    flush()
    writer.close()
    csv.close()
    elapsed = time.perf_counter() - t0
    rep = reader.report
    if stats['n'] == 0:
        raise ValueError(f'bag: no usable sample in {bag} (read {n_msgs} messages; skipped: '
                         f'{dict(stream.counts) or "none"}; '
                         f'{"; ".join(rep.warnings) or "no warnings"})')
    summary = {
        'bag': bag, 'config': config_used, 'observer': cfg.design.model.name,
        'messages_read': n_msgs, 'samples_estimated': stats['n'],
        'skipped': dict(sorted(stream.counts.items())),
        'events': dict(stream.estimator.events),
        'duration [s]': ((rep.end_ns or 0) - (rep.start_ns or 0)) / 1e9,
        'velocity_rmse_vs_truth [rad/s]': math.sqrt(stats['sq'] / stats['n_truth'])
        if stats['n_truth'] else None,
        'velocity_max_error_vs_truth [rad/s]': stats['max'] if stats['n_truth'] else None,
        'rms_difference_vs_finite_difference [rad/s]':
            math.sqrt(stats['sq_fd'] / stats['n_fd']) if stats['n_fd'] else None,
        'certificate': cfg.design.certificate().reason,
        'warnings': rep.warnings, 'elapsed [s]': elapsed,
        'samples_per_s': stats['n'] / elapsed if elapsed > 0 else None,
        'estimates_bag': est_bag, 'csv': os.path.join(out, 'replay.csv'),
    }
    if plots:
        summary['plot'] = _plot(out, plot, cfg.motor.kind)
    return summary


def _plot(out: str, plot: Dict[str, list], motor: str) -> str:
    from .plots import _pyplot, _save
    plt = _pyplot()
    t = np.array(plot['t'])
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    w_hat = np.array(plot['omega_hat'])
    truth = np.array(plot['omega_true'])
    ref, label = (truth, 'omega (truth in the bag)') if np.any(np.isfinite(truth)) else \
        (np.array(plot['omega_fd']), 'finite difference of the position')
    axes[0].plot(t, ref, color='0.6', lw=0.8, label=label)
    axes[0].plot(t, w_hat, '--', label='omega_hat (replay)')
    axes[0].set_ylabel('rad/s')
    axes[0].legend(loc='best')
    axes[0].set_title(f'{motor}: offline replay')
    axes[1].plot(t, w_hat - ref, color='C3')
    axes[1].set_ylabel('omega_hat - reference\n[rad/s]')
    axes[1].set_xlabel('t [s]')
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return _save(fig, os.path.join(out, 'replay.png'))


def _print(summary: dict) -> None:
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        if isinstance(v, float):
            v = f'{v:.6g}'
        elif isinstance(v, list):
            v = '; '.join(v) if v else 'none'
        print(f'{k:>{width}}: {v}')


def replay_main(args) -> int:
    """CLI verb ``replay``."""
    import json
    s = replay(args.bag, args.out, args.config, args.node, args.joint_topic,
               plots=not args.no_plots, progress=not args.no_progress)
    if args.json:
        json.dump(s, sys.stdout, indent=2, default=str)
        sys.stdout.write('\n')
    else:
        _print(s)
    return 0


def record_main(args) -> int:
    """CLI verb ``record``."""
    _print(record(config_file(args.config), args.duration, args.out, node=args.node))
    return 0
