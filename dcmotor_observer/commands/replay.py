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

"""Run the observer offline over a bag: the live node's path, in blocks.

``replay BAG [--config C] --out DIR`` reads the measured topics of a bag (a folder or a
lone .mcap) and writes ``DIR/estimates`` (a bag with the topics the live node
publishes), ``DIR/replay.csv`` and ``DIR/replay.png``; the summary says which
configuration it used, what was skipped, the certificate, the disturbance bound, the
noise-predicted error, what the residual monitor found, the RMSE against the truth when
the bag has ``/true_state``, how the bag was read and the read / compute / write shares
of the time. Several bags, or a folder of bags, run in parallel: :mod:`.fleet`.

The path (``method='columns'``, the default): :meth:`BagReader.columns` reads the topics
as numpy blocks (chunks decoded in bulk; where it cannot, e.g. a file without index or
message compression, it reads message by message itself and says why: ``read_path`` in
the summary), :meth:`SampleStream.assemble` turns each block into samples (the live
node's assembly, vectorised), :meth:`Estimator.process` estimates them in blocks of
:data:`BLOCK` samples, and :class:`EstimateWriter` writes each block with
:meth:`BagWriter.write_columns` and the CSV with a vectorised formatter.

``method='messages'`` is the live node's path over a bag: every message decoded and fed
one by one through :meth:`SampleStream.joint_state` / :meth:`SampleStream.scalar`. The two
give the same samples, skip counts, estimates (bit for bit: the same :data:`BLOCK`
samples go into each ``Estimator.process`` call), the same estimates bag (read back) and
a byte-equal CSV (test_replay_fast): offline and live assemble samples alike. One
difference: a message that does not decode is counted as ``undecodable:<topic>`` by both,
but warned about as columns() words it.

The CSV: ``stamp_ns`` as an integer, the other columns as C's ``'%.10g'``, formatted
by :mod:`dcmotor_observer.io.csvtext`.

The truth (``/true_state``'s velocity, matched by stamp): an estimate takes the latest
truth message with its stamp read by the time the next block of :data:`BLOCK` samples is
complete (so a truth message recorded after its sample's trigger is found), truth older
than the block's last estimate is then forgotten; both methods do exactly this.

Pieces: :mod:`.bagsamples` (the configuration and topics of a bag, blocks of samples),
:class:`EstimateWriter` (bag + CSV), :class:`ReplaySummary` (the numbers). Memory stays
bounded: blocks in, blocks out (a read block of ``bagsamples.READ_MESSAGES`` messages,
two blocks of estimates); the plot keeps at most :data:`PLOT_POINTS` points.
"""

import math
import os
import shutil
import sys
import time
from typing import Dict, Optional, Tuple

import numpy as np

from .bagsamples import BagSamples, BLOCK, ColumnSamples, config_for, TimeShares
from ..estimation.report import data_causes, disturbance_report, inconsistency, losses, \
    noise_report, optimism
from ..estimation.stream import ESTIMATED_SIGNALS, JOINT_TOPIC
from ..estimation.timing import wraps
from ..io.bag import BagReader, BagWriter, FLOAT64, JOINT_STATE
from ..io.csvtext import csv_rows

PLOT_POINTS = 20000
CHUNK_BYTES = 768 * 1024  # the estimates bag's chunks: rosbag2's default size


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
        self._bag = BagWriter(self.bag_path, chunk_size=CHUNK_BYTES)
        self._csv = open(self.csv_path, 'wb')
        self._csv.write((','.join(self.COLUMNS) + '\n').encode('ascii'))

    def write(self, stamps: np.ndarray, table: Dict[str, np.ndarray],
              physical: Dict[str, np.ndarray]) -> None:
        """Write one block: BagWriter.write_columns and the vectorised CSV.

        What writing each message with BagWriter.write and each row with '%.10g' gives
        (test_bagio, test_replay_fast).
        """
        n = len(stamps)
        if n:
            w = self._bag
            lt = np.asarray(stamps, dtype=np.int64)
            w_hat = physical['velocity']
            w.write_columns('/velocity', FLOAT64, lt, data=w_hat)
            w.write_columns('/estimate', JOINT_STATE, lt, names=[self.joint], stamp_ns=lt,
                            position=physical.get('position'), velocity=w_hat,
                            effort=physical.get('load_torque'))
            for name in ESTIMATED_SIGNALS:
                if name in physical:
                    w.write_columns(f'/estimate/{name}', FLOAT64, lt, data=physical[name])
            w.flush()
        self._csv.write(csv_rows(stamps, [table[c] for c in self.COLUMNS[1:]]))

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
              w_true: np.ndarray) -> Dict[str, np.ndarray]:
        """Return the block's CSV columns, and account for its errors.

        ``w_true``: the true velocity of each estimate (NaN where the bag has none).
        """
        t = batch.t
        w_hat = batch.physical['velocity']
        w_true = np.asarray(w_true, dtype=float)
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


METHODS = ('columns', 'messages')


def replay(bag: str, out: str, config: Optional[str] = None, node: str = 'observer',
           joint_topic: str = '/' + JOINT_TOPIC, plots: bool = True,
           progress: bool = True, method: str = 'columns', joint: Optional[str] = None) -> dict:
    """Run the observer over a bag; write estimates (bag, CSV, plot); return the summary.

    ``method``: 'columns' (bulk reading, vectorised assembly and writing) or 'messages'
    (the per-message reference); they give the same outputs (module docstring).
    ``joint``: the joint of a many-joint parameter file to run (the CLI runs each).
    """
    if method not in METHODS:
        raise ValueError(f'method: {method!r} is not one of {", ".join(METHODS)}')
    reader = BagReader(bag)
    reader.topics()
    cfg, used = config_for(reader, config, node, joint)
    stream = cfg.stream()
    fast = method == 'columns'
    kind = ColumnSamples if fast else BagSamples
    source = kind(reader, stream, joint_topic, _Progress(progress))
    summary = ReplaySummary()
    clock = TimeShares()
    est = stream.estimator
    t0 = time.perf_counter()
    with EstimateWriter(out, cfg['io.joint_name']) as writer:
        wrapped = _estimate_blocks(source, est, summary, clock, writer.write, fast)
    elapsed = time.perf_counter() - t0
    rep = reader.report
    if summary.n == 0:
        raise ValueError(f'bag: no usable sample in {bag} (read {source.messages} messages; '
                         f'skipped: {dict(stream.counts) or "none"}; '
                         f'{"; ".join(rep.warnings) or "no warnings"})')
    cert = cfg.design.certificate()
    warnings = _warnings(rep, cfg, stream, summary, wrapped, cert)
    s = {
        'bag': bag, 'config': used, **({'joint': joint} if joint else {}),
        'observer': cfg.design.model.name,
        'messages_read': source.messages, 'samples_estimated': summary.n,
        'skipped': dict(sorted(stream.counts.items())),
        'samples_missing_by_stamps': est.counts.missing,
        'events': dict(sorted(est.events.items())),
        'duration [s]': ((rep.end_ns or 0) - (rep.start_ns or 0)) / 1e9,
        **summary.errors(),
        'certificate': cert.reason,
        **noise_report(cfg),
        **_monitor_summary(est.monitor),
        **disturbance_report(cfg, cert),
        'warnings': warnings, 'elapsed [s]': elapsed,
        'samples_per_s': summary.n / elapsed if elapsed > 0 else None,
        'estimates_bag': writer.bag_path, 'csv': writer.csv_path,
        'read_path': source.read_path,
        'time [s]': {'read': clock.read, 'compute': clock.compute, 'write': clock.write},
        'time_shares': clock.shares(),
    }
    if plots:
        s['plot'] = _plot(out, summary.plot, cfg.motor.kind)
    return s


def _estimate_blocks(source, est, summary: ReplaySummary, clock: TimeShares, write,
                     fast: bool) -> int:
    """Estimate the bag's samples in blocks of :data:`BLOCK` and write each; return the wraps.

    A block is written once the next one is estimated: its truth is then complete (module
    docstring). ``write``: the writer's :meth:`EstimateWriter.write`. Returns
    how often the position jumped by about a turn (an angle reported modulo a turn).
    """
    def finish(done: dict, limit: Optional[int]) -> None:
        t1 = time.perf_counter()
        stamps = done['stamps']
        if not len(stamps):  # a block without a usable sample: nothing to write
            return
        table = summary.table(done['batch'], stamps, done['positions'],
                              source.lookup(stamps, limit))
        source.prune(int(stamps[-1]), limit)  # truth without an estimate is dropped
        t2 = time.perf_counter()
        write(stamps, table, done['batch'].physical)
        clock.compute += t2 - t1
        clock.write += time.perf_counter() - t2

    pending = None
    wrapped, last_position = 0, np.empty(0)
    for arrays in source.chunks(BLOCK, clock):
        t1 = time.perf_counter()
        n = len(arrays['t'])
        if 'position' in arrays:  # an angle reported modulo a turn (a driver's wrap)
            wrapped += wraps(np.concatenate([last_position, arrays['position']]))
            last_position = arrays['position'][-1:]
        batch = est.process({k: v for k, v in arrays.items()
                             if k not in ('stamp_ns', 'seq')})
        done = {'batch': batch, 'stamps': arrays['stamp_ns'][batch.index],
                'positions': arrays.get('position', np.full(n, math.nan))[batch.index],
                'limit': int(arrays['seq'][-1]) if fast else None}
        clock.compute += time.perf_counter() - t1
        if pending is not None:  # its truth is complete once the next block is
            finish(pending, done['limit'])
        pending = done
    if pending is not None:
        finish(pending, None)
    return wrapped


def _warnings(rep, cfg, stream, summary: ReplaySummary, wrapped: int, cert) -> list:
    """Return the summary's warnings: the bag's, the configuration's, the data's, the gains'."""
    est = stream.estimator
    warnings = list(rep.warnings) + list(cfg.warnings)
    causes = data_causes(wrapped, stream.counts.get('backwards_stamp', 0), summary.n)
    finding = inconsistency(est.monitor.state, est.monitor.s, cfg.design.estimate_load,
                            causes)
    warnings += [finding] if finding else causes
    # the noise model is judged only on data without such causes
    too_low = None if causes else optimism(est.monitor.state, est.monitor.run_ratio(),
                                           est.monitor.s)
    if too_low:
        warnings.append(too_low)
    if not cert.contracting:
        warnings.append(f'the gains do not contract: {cert.reason}')
    warnings += losses(stream.counts, summary.n, est.counts.missing, cfg.limits.sample_period)
    return warnings


def _monitor_summary(mon) -> dict:
    """Return what the residual monitor saw over the run, for the summary."""
    return {'monitor.max_residual_ratio': mon.state.max_ratio,
            'monitor.max_mean_residual_ratio': mon.state.max_bias,
            'monitor.inconsistent_time [s]': mon.state.inconsistent_time,
            **{f'monitor.run_ratio.{n}': v for n, v in zip(mon.s.output_names,
                                                           mon.run_ratio())},
            **{f'monitor.max_window_ratio.{n}': v for n, v in zip(
                mon.s.output_names, mon.state.max_window_ratio)}}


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
