"""Run the observer offline over a bag: the live node's path, in blocks.

``replay BAG [--config C] --out DIR`` reads the measured topics of a bag (a folder or a
lone .mcap), feeds them in log-time order through
:class:`~dcmotor_observer.stream.SampleStream` (the live node's assembly of samples),
estimates in blocks of :data:`BLOCK` samples with the estimator's vectorised path (equal
to the live per-sample path), and writes ``DIR/estimates`` (a bag with the topics the
live node publishes), ``DIR/replay.csv`` and ``DIR/replay.png``; the summary says which
configuration it used, what was skipped, the certificate, the disturbance bound, the
noise-predicted error, what the residual monitor found, and the RMSE against the truth
when the bag has ``/true_state``.

Pieces: :class:`BagSamples` (topics -> samples), :class:`EstimateWriter` (bag + CSV),
:class:`ReplaySummary` (the numbers); :func:`read_samples` gives ``identify`` the same
samples as arrays. Memory stays bounded: blocks in, blocks out; the plot keeps at most
:data:`PLOT_POINTS` points.
"""

import io
import math
import os
import shutil
import sys
import tempfile
import time
from typing import Dict, Iterator, List, Optional, Tuple

import numpy as np

from .bag import BagReader, BagWriter, joint_state
from .config import Config, load_config
from .paths import config_file
from .record import CONFIG_KEY, FLOAT, JOINT
from .report import disturbance_report, inconsistency, noise_report
from .stream import ESTIMATED_SIGNALS, JOINT_TOPIC, NS, SampleStream

BLOCK = 20000
PLOT_POINTS = 20000
DEFAULT_CONFIG = 'ctms_pm_motor.yaml'


def config_for(reader: BagReader, config: Optional[str], node: str) -> Tuple[Config, str]:
    """Return the configuration to run and where it came from (said in the summary).

    The --config file; else the parameter file stored in the bag; else the shipped
    default, with a warning that it is a guess.
    """
    if config is not None:
        path = config_file(config)
        return load_config(path, node), path
    if CONFIG_KEY in reader.report.custom_data:
        with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as f:
            f.write(reader.report.custom_data[CONFIG_KEY])
        try:
            return load_config(f.name, node), 'the parameter file stored in the bag'
        finally:
            os.unlink(f.name)
    path = config_file(DEFAULT_CONFIG)
    return load_config(path, node), (f'{path} (the shipped default: the bag stores no parameter '
                                     'file and no --config was given)')


def match_topics(types: Dict[str, str], stream: SampleStream,
                 joint_topic: str = '/' + JOINT_TOPIC) -> Dict[str, str]:
    """Map each bag topic the stream needs to its signal name (by its last name component)."""
    out = {}
    for name in stream.topics:
        want = joint_topic.strip('/').split('/')[-1] if name == JOINT_TOPIC else name
        cands = [t for t in types if t.strip('/').split('/')[-1] == want]
        if name == JOINT_TOPIC and joint_topic in types:
            cands = [joint_topic]
        if not cands:
            if name == 'load_torque':
                continue
            raise ValueError(f'bag: no topic {want!r}, needed by this observer; the bag has '
                             f'{", ".join(sorted(types)) or "no topics"}')
        if len(cands) > 1:
            raise ValueError(f'bag: {len(cands)} topics end in {want!r} ({", ".join(cands)}); '
                             'pass --joint-topic or remap when recording')
        expected = JOINT if name == JOINT_TOPIC else FLOAT
        if types[cands[0]] != expected:
            raise ValueError(f'bag: topic {cands[0]} is {types[cands[0]]}, expected {expected}')
        out[cands[0]] = name
    return out


def _stamp(msg) -> int:
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


class BagSamples:
    """The samples of a bag, assembled by a SampleStream from its messages in log-time order.

    ``blocks(size)`` yields lists of samples (dicts with 't', 'stamp_ns' and signals);
    ``truth`` holds the bag's true velocity by stamp (pruned as blocks are consumed).
    """

    def __init__(self, reader: BagReader, stream: SampleStream, joint_topic: str,
                 progress=None):
        """Match the topics; the truth topic is /true_state when the bag has one."""
        self.reader, self.stream, self.progress = reader, stream, progress
        self.topic_map = match_topics(reader.report.types, stream, joint_topic)
        self.truth_topic = next((t for t in reader.report.types if t.endswith('true_state')),
                                None)
        self.truth: Dict[int, float] = {}
        self.messages = 0

    def blocks(self, size: int = BLOCK) -> Iterator[List[dict]]:
        """Yield blocks of assembled samples."""
        topics = list(self.topic_map) + ([self.truth_topic] if self.truth_topic else [])
        pending: List[dict] = []
        stream = self.stream
        for m in self.reader.messages(topics, progress=self.progress):
            self.messages += 1
            try:
                msg = m.decode()
            except Exception as e:  # a corrupt message: counted, never fatal
                key = f'undecodable:{m.topic}'
                stream.skips[key] += 1
                if stream.skips[key] == 1:
                    self.reader.report.warnings.append(f'{m.topic}: undecodable message ({e})')
                continue
            if m.topic == self.truth_topic:
                if len(msg.velocity):
                    self.truth[_stamp(msg)] = float(msg.velocity[0])
                continue
            name = self.topic_map[m.topic]
            if name == JOINT_TOPIC:
                sample = stream.joint_state(_stamp(msg), msg.name, msg.position, msg.effort,
                                            m.log_time)
            else:
                sample = stream.scalar(name, msg.data, m.log_time)
            if sample is not None:
                pending.append(sample)
                if len(pending) >= size:
                    yield pending
                    pending = []
        if pending:
            yield pending


def _arrays(samples: List[dict]) -> Dict[str, np.ndarray]:
    keys = [k for k in samples[0] if k != 'stamp_ns']
    out = {k: np.array([s[k] for s in samples], dtype=float) for k in keys}
    out['stamp_ns'] = np.array([s['stamp_ns'] for s in samples], dtype=np.int64)
    return out


def read_samples(bag: str, config: Optional[str] = None, node: str = 'observer',
                 joint_topic: str = '/' + JOINT_TOPIC, observer_model: Optional[str] = None
                 ) -> Tuple[Dict[str, np.ndarray], BagReader, Config, str]:
    """Return a bag's samples as arrays (as the live node would assemble them), for identify.

    ``observer_model`` overrides the configuration's observer.model, so that the topics
    read are those that model needs (identify reads the voltage if the bag has it).
    """
    reader = BagReader(bag)
    reader.topics()
    cfg, used = config_for(reader, config, node)
    if observer_model is not None and observer_model != cfg['observer.model']:
        from .config import build
        values = dict(cfg.values)
        values.update({'observer.model': observer_model, 'observer.tuning': 'paper',
                       'observer.gains': [], 'observer.gain_matrix': [],
                       'observer.estimate_load': False, 'observer.certificate_norm':
                       'spectral'})
        cfg = build(values)
    src = BagSamples(reader, SampleStream(cfg), joint_topic)
    rows = [s for block in src.blocks(BLOCK) for s in block]
    if not rows:
        raise ValueError(f'bag: no usable sample in {bag} (read {src.messages} messages; '
                         f'skipped: {dict(src.stream.counts) or "none"}; '
                         f'{"; ".join(reader.report.warnings) or "no warnings"})')
    return _arrays(rows), reader, cfg, used


class EstimateWriter:
    """The replay's outputs: an estimates bag with the live node's topics, and a CSV."""

    COLUMNS = ('stamp_ns', 't', 'omega_hat', 'omega_true', 'omega_fd', 'position_hat')

    def __init__(self, out: str, joint: str):
        """Create DIR/estimates (replaced if it exists) and DIR/replay.csv."""
        os.makedirs(out, exist_ok=True)
        self.bag_path = os.path.join(out, 'estimates')
        if os.path.exists(self.bag_path):
            shutil.rmtree(self.bag_path)
        self.csv_path = os.path.join(out, 'replay.csv')
        self.joint = joint
        self._bag = BagWriter(self.bag_path)
        self._csv = open(self.csv_path, 'w', encoding='utf-8')
        self._csv.write(','.join(self.COLUMNS) + '\n')

    def write(self, stamps: np.ndarray, table: Dict[str, np.ndarray],
              physical: Dict[str, np.ndarray]) -> None:
        """Write one block: the estimates' messages and the CSV rows."""
        w = self._bag
        has_pos = 'position' in physical
        has_load = 'load_torque' in physical
        for j, ns in enumerate(stamps.tolist()):
            w_hat = float(physical['velocity'][j])
            w.write('/velocity', FLOAT, {'data': w_hat}, ns)
            w.write('/estimate', JOINT, joint_state(
                ns, self.joint, [float(physical['position'][j])] if has_pos else [], [w_hat],
                [float(physical['load_torque'][j])] if has_load else []), ns)
            for name in ESTIMATED_SIGNALS:
                if name in physical:
                    w.write(f'/estimate/{name}', FLOAT, {'data': float(physical[name][j])}, ns)
        rows = np.column_stack([table[c] for c in self.COLUMNS[1:]])
        buf = io.StringIO()
        np.savetxt(buf, rows, fmt='%.10g', delimiter=',')
        lines = buf.getvalue().splitlines()
        self._csv.write(''.join(f'{ns},{line}\n' for ns, line in zip(stamps.tolist(), lines)))

    def close(self) -> None:
        """Finish the bag and the CSV."""
        self._bag.close()
        self._csv.close()

    def __enter__(self):
        """Return the writer."""
        return self

    def __exit__(self, *exc):
        """Close (also on an exception, so what was written stays readable)."""
        self.close()


class ReplaySummary:
    """The replay's numbers: estimates, errors against the truth and against differences."""

    def __init__(self):
        """Start empty."""
        self.n = 0
        self.sq = self.sq_fd = 0.0
        self.n_truth = self.n_fd = 0
        self.max_err = 0.0
        self.prev: Optional[Tuple[float, float]] = None  # last (t, position) for differences
        self.plot = {c: [] for c in EstimateWriter.COLUMNS}
        self.every = 1

    def table(self, batch, stamps: np.ndarray, positions: np.ndarray,
              truth: Dict[int, float]) -> Dict[str, np.ndarray]:
        """Return the block's CSV columns, and account for its errors."""
        t = batch.t
        w_hat = batch.physical['velocity']
        w_true = np.array([truth.pop(ns, math.nan) for ns in stamps.tolist()])
        fd = np.full(len(t), math.nan)
        if len(t) and np.any(np.isfinite(positions)):
            tp = np.concatenate([[self.prev[0] if self.prev else math.nan], t])
            pp = np.concatenate([[self.prev[1] if self.prev else math.nan], positions])
            with np.errstate(invalid='ignore', divide='ignore'):
                fd = np.diff(pp) / np.diff(tp)
            fd[~(np.diff(tp) > 0)] = math.nan
            self.prev = (float(t[-1]), float(positions[-1]))
        pos_hat = batch.physical.get('position', np.full(len(t), math.nan))
        self.n += len(t)
        e = w_hat - w_true
        ok = np.isfinite(e)
        self.sq += float(np.sum(e[ok] ** 2))
        self.n_truth += int(ok.sum())
        if ok.any():
            self.max_err = max(self.max_err, float(np.max(np.abs(e[ok]))))
        e_fd = w_hat - fd
        ok = np.isfinite(e_fd)
        self.sq_fd += float(np.sum(e_fd[ok] ** 2))
        self.n_fd += int(ok.sum())
        table = {'stamp_ns': stamps, 't': t, 'omega_hat': w_hat, 'omega_true': w_true,
                 'omega_fd': fd, 'position_hat': pos_hat}
        self._keep(table)
        return table

    def _keep(self, table: Dict[str, np.ndarray]) -> None:
        """Keep every ``every``-th row for the plot; thin by 2 when it grows too long."""
        first = (-len(self.plot['t'])) % self.every if self.plot['t'] else 0
        for c in EstimateWriter.COLUMNS:
            self.plot[c].extend(np.asarray(table[c])[first::self.every].tolist())
        while len(self.plot['t']) >= PLOT_POINTS:
            for c in EstimateWriter.COLUMNS:
                self.plot[c] = self.plot[c][::2]
            self.every *= 2

    def errors(self) -> Dict[str, Optional[float]]:
        """Return the error figures (None where there was nothing to compare with)."""
        return {
            'velocity_rmse_vs_truth [rad/s]': math.sqrt(self.sq / self.n_truth)
            if self.n_truth else None,
            'velocity_max_error_vs_truth [rad/s]': self.max_err if self.n_truth else None,
            'rms_difference_vs_finite_difference [rad/s]':
                math.sqrt(self.sq_fd / self.n_fd) if self.n_fd else None,
        }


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
           joint_topic: str = '/' + JOINT_TOPIC, plots: bool = True,
           progress: bool = True) -> dict:
    """Run the observer over a bag; write estimates (bag, CSV, plot); return the summary."""
    reader = BagReader(bag)
    reader.topics()
    cfg, used = config_for(reader, config, node)
    stream = SampleStream(cfg)
    source = BagSamples(reader, stream, joint_topic, _Progress(progress))
    summary = ReplaySummary()
    t0 = time.perf_counter()
    with EstimateWriter(out, cfg['io.joint_name']) as writer:
        for samples in source.blocks(BLOCK):
            arrays = _arrays(samples)
            batch = stream.estimator.process({k: v for k, v in arrays.items()
                                              if k != 'stamp_ns'})
            stamps = arrays['stamp_ns'][batch.index]
            positions = arrays.get('position', np.full(len(samples), math.nan))[batch.index]
            writer.write(stamps, summary.table(batch, stamps, positions, source.truth),
                         batch.physical)
            if len(stamps):  # truth without an estimate (a skipped sample) is dropped
                last = int(stamps[-1])
                for ns in [k for k in source.truth if k < last]:
                    del source.truth[ns]
    elapsed = time.perf_counter() - t0
    rep = reader.report
    if summary.n == 0:
        raise ValueError(f'bag: no usable sample in {bag} (read {source.messages} messages; '
                         f'skipped: {dict(stream.counts) or "none"}; '
                         f'{"; ".join(rep.warnings) or "no warnings"})')
    cert = cfg.design.certificate()
    warnings = list(rep.warnings) + list(cfg.warnings)
    est = stream.estimator
    finding = inconsistency(est.monitor.state, est.monitor.s, cfg.design.estimate_load)
    if finding:
        warnings.append(finding)
    if not cert.contracting:
        warnings.append(f'the gains do not contract: {cert.reason}')
    s = {
        'bag': bag, 'config': used, 'observer': cfg.design.model.name,
        'messages_read': source.messages, 'samples_estimated': summary.n,
        'skipped': dict(sorted(stream.counts.items())),
        'events': dict(sorted(est.events.items())),
        'duration [s]': ((rep.end_ns or 0) - (rep.start_ns or 0)) / 1e9,
        **summary.errors(),
        'certificate': cert.reason,
        **noise_report(cfg),
        'monitor.max_residual_ratio': est.monitor.state.max_ratio,
        'monitor.inconsistent_time [s]': est.monitor.state.inconsistent_time,
        **disturbance_report(cfg, cert),
        'warnings': warnings, 'elapsed [s]': elapsed,
        'samples_per_s': summary.n / elapsed if elapsed > 0 else None,
        'estimates_bag': writer.bag_path, 'csv': writer.csv_path,
    }
    if plots:
        s['plot'] = _plot(out, summary.plot, cfg.motor.kind)
    return s


def _plot(out: str, plot: Dict[str, list], motor: str) -> str:
    from .plots import pyplot, save
    plt = pyplot()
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
    return save(fig, os.path.join(out, 'replay.png'))
