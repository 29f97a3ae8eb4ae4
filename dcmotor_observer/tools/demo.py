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

"""The demo: simulator and observer as two processes, compared against the truth.

``ros2 run dcmotor_observer demo`` (or ``python -m dcmotor_observer.entry demo``)
starts the simulator and the observer node with one parameter file, listens
to the simulator's truth and the observer's estimate, and after
``--duration`` seconds prints the velocity-estimate error and the
certificate, and writes ``demo.csv`` and ``demo.png``. A file with ``io.joint_names``
(or ``--joints N``) runs every joint in one simulator and one observer, and prints
each joint's error.

DDS discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
unless you set that variable yourself.
"""

import argparse
import os
import signal
import subprocess
import sys
import time
from typing import Dict

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..errors import eigenvalues_text
from ..estimation.report import disturbance_report
from ..nodes.conversions import SENSOR_QOS, stamp_ns
from ..nodes.runner import make_executor
from ..params import paramfile
from ..params.config import load_joints
from ..paths import config_file


class Monitor(Node):
    """Collect truth and estimate of every joint by stamp, and the observer's diagnostics."""

    def __init__(self):
        """Subscribe to true_state, estimate and /diagnostics."""
        super().__init__('demo_monitor')
        self.truth: Dict[str, Dict[int, float]] = {}
        self.estimate: Dict[str, Dict[int, float]] = {}
        self.diagnostics: Dict[str, object] = {}
        self.last_truth = None
        q = SENSOR_QOS
        self.create_subscription(JointState, 'true_state', self._truth, q)
        self.create_subscription(JointState, 'estimate', self._estimate, q)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 10)

    def _truth(self, m):
        ns = stamp_ns(m.header.stamp)
        for name, w in zip(m.name, m.velocity):
            self.truth.setdefault(name, {})[ns] = w
        self.last_truth = time.monotonic()

    def _estimate(self, m):
        ns = stamp_ns(m.header.stamp)
        for name, w in zip(m.name, m.velocity):
            self.estimate.setdefault(name, {})[ns] = w

    def _diag(self, m):
        # keep the diagnostics seen while the simulation runs (after it, they go STALE)
        running = self.last_truth is not None and time.monotonic() - self.last_truth < 0.2
        for st in m.status:
            if 'velocity observer' in st.name and running:
                self.diagnostics[st.hardware_id] = st


def _value(status, key: str) -> str:
    """Return a diagnostic value of the observer's last status while running ('-': none)."""
    if status is None:
        return '-'
    return next((kv.value for kv in status.values if kv.key == key), '-')


def _node_cmd(module: str, params_file: str, extra, executor: str):
    return [sys.executable, '-m', 'dcmotor_observer.entry', module, '--executor', executor,
            '--ros-args', '--params-file', params_file] + sum((['-p', e] for e in extra), [])


def stop_processes(procs, timeout: float = 10.0) -> None:
    """Stop child processes as Ctrl-C does (SIGINT to each, then wait); kill what hangs.

    Output piped from a child is read while waiting, so that a full pipe cannot hold it.
    """
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()


def joints_file(config: str, joints: int, out: str) -> str:
    """Write a parameter file for ``joints`` copies of a single-joint config; return its path.

    The joints are joint_1 ... joint_N; joint k's inertia is (1 + 0.1 (k - 1)) times the
    file's, so every joint is a motor of its own; the current travels as the JointState's
    effort (one stamped message for all joints).
    """
    params = paramfile.load(config)
    if params.get('io.joint_names'):
        raise ValueError(f'--joints: {config} already lists joints '
                         f'({", ".join(params["io.joint_names"])}); give a single-joint file')
    values, _ = paramfile.validate(params)
    names = [f'joint_{k}' for k in range(1, joints + 1)]
    params['io.joint_names'] = names
    params['io.current_source'] = 'effort'
    for k, name in enumerate(names):
        if k:
            params[f'{name}.motor.inertia'] = values['motor.inertia'] * (1.0 + 0.1 * k)
    os.makedirs(out, exist_ok=True)
    path = os.path.join(os.path.abspath(out), 'joints.yaml')
    with open(path, 'w', encoding='utf-8') as f:
        f.write(paramfile.dump_values(params, header=f'{joints} joints from {config} '
                                                     '(written by the demo)'))
    return path


def _remove_results(out: str) -> None:
    """Remove demo.csv and demo.png of an earlier run (a failed run must not leave them)."""
    for name in ('demo.csv', 'demo.png'):
        path = os.path.join(out, name)
        if os.path.exists(path):
            os.remove(path)


def _run_nodes(config: str, duration: float, speed: float, executor: str) -> Monitor:
    """Run the observer and simulator nodes until the simulation ends; return the listener.

    The observer first, so that it is listening when the first sample comes; done when the
    truth has been silent for 1 s (or the simulated time at ``speed`` plus 60 s has
    passed). A node that exits is a RuntimeError. The nodes are stopped as Ctrl-C does.
    """
    # before rclpy.init, so that this process and the nodes it starts inherit it
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init()
    mon = Monitor()
    env = dict(os.environ)
    ex = make_executor(executor)
    ex.add_node(mon)
    procs = [subprocess.Popen(_node_cmd('observer', config, [], executor), env=env)]
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and mon.count_publishers('estimate') == 0:
        ex.spin_once(timeout_sec=0.05)
    procs.append(subprocess.Popen(_node_cmd('simulator', config,
                                            [f'simulator.duration:={duration}',
                                             'simulator.wait_for_truth_subscriber:=true'],
                                            executor), env=env))
    try:
        end = time.monotonic() + duration / speed + 60.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
            if mon.last_truth is not None and time.monotonic() - mon.last_truth > 1.0:
                break  # the simulation has finished
            for p in procs:
                if p.poll() is not None:
                    raise RuntimeError(f'{p.args[2]} exited with status {p.returncode}')
    finally:
        stop_processes(procs)
        ex.remove_node(mon)
        mon.destroy_node()
        rclpy.try_shutdown()
    return mon


def _matched(mon: Monitor, joint: str):
    """Return (t [s] from the first, omega, omega_hat) of the stamps with truth and estimate."""
    truth, est = mon.truth.get(joint, {}), mon.estimate.get(joint, {})
    keys = sorted(set(truth) & set(est))
    if not keys:
        raise RuntimeError(f'no estimate of {joint} matched the truth: did the nodes '
                           f'start? ({len(truth)} truth, {len(est)} estimates)')
    t = (np.array(keys) - keys[0]) * 1e-9
    return t, np.array([truth[k] for k in keys]), np.array([est[k] for k in keys])


def _write_csv(out: str, tables: dict) -> str:
    """Write demo.csv (joint, t, omega, omega_hat, error; every joint); return its path."""
    os.makedirs(out, exist_ok=True)
    csv = os.path.join(out, 'demo.csv')
    with open(csv, 'w', encoding='utf-8') as f:
        f.write('joint,t,omega,omega_hat,error\n')
        for joint, (t, w, w_hat) in tables.items():
            for row in zip(t, w, w_hat, w_hat - w):
                f.write(joint + ',' + ','.join(f'{x:.10g}' for x in row) + '\n')
    return csv


def _joints_lines(config: str, rows: list, settle: float) -> dict:
    """Return the summary of several joints: one line per joint."""
    out_rows = {'config': config}
    for r in rows:
        j = r.pop('joint')
        out_rows[j] = (f'{r["samples_estimated"]} of {r["samples_truth"]} samples, RMSE '
                       f'after {settle:g} s {r[f"velocity_rmse_after_{settle:g}s [rad/s]"]:.3g} '
                       f'rad/s (predicted noise {r["predicted_velocity_noise_std [rad/s]"]:.3g}), '
                       f'certified rate {r["certified_rate [1/s]"]:.3g} 1/s; {r["diagnostics"]}')
    return out_rows


def run_demo(config: str, duration: float, out: str, settle: float = 0.5,
             executor: str = 'events', joints: int = 0) -> dict:
    """Run the demo; return the summary it prints.

    executor: 'events' or 'single', for both nodes and the demo's own listener;
    joints > 0: that many joints from the single-joint ``config`` (:func:`joints_file`).
    """
    _remove_results(out)
    if joints:
        config = joints_file(config, joints, out)
    configs = load_joints(config, 'observer')
    cfg = next(iter(configs.values()))
    mon = _run_nodes(config, duration, cfg['simulator.speed'], executor)
    rows, tables = [], {}
    for joint, jcfg in configs.items():
        t, w, w_hat = tables[joint] = _matched(mon, joint)
        rows.append(_joint_summary(joint, jcfg, t, w, w_hat, len(mon.truth.get(joint, {})),
                                   settle, mon.diagnostics.get(joint)))
    csv = _write_csv(out, tables)
    from ..commands.plots import overview
    first = next(iter(tables))
    t, w, w_hat = tables[first]
    png = overview(os.path.join(out, 'demo.png'), {'t': t, 'omega': w, 'omega_hat': w_hat},
                   f'{cfg.motor.kind} motor, live nodes' + (f', {first}' if joints else ''))
    if len(rows) == 1:
        return {'config': config, **rows[0], 'plot': png, 'csv': csv}
    out_rows = _joints_lines(config, rows, settle)
    out_rows.update({'plot': png + f' ({first})', 'csv': csv})
    return out_rows


def _joint_summary(joint, cfg, t, w, w_hat, n_truth, settle, d) -> dict:
    """Return the summary of one joint (the demo's printout of a single joint)."""
    cert = cfg.design.certificate()
    err = w_hat - w
    late = t >= settle
    return {
        'joint': joint, 'samples_truth': n_truth, 'samples_estimated': len(t),
        'samples_missing_by_stamps': _value(d, 'samples.missing_by_stamps'),
        'velocity_rmse [rad/s]': float(np.sqrt(np.mean(err ** 2))),
        f'velocity_rmse_after_{settle:g}s [rad/s]': float(np.sqrt(np.mean(err[late] ** 2)))
        if np.any(late) else float('nan'),
        'velocity_max_abs_error_after [rad/s]': float(np.max(np.abs(err[late])))
        if np.any(late) else float('nan'),
        'initial_error [rad/s]': float(abs(err[0])),
        'certificate': cert.reason,
        'certified_rate [1/s]': cert.rate,
        'eigenvalues [1/s]': eigenvalues_text(cert.eigenvalues, 4),
        'predicted_velocity_noise_std [rad/s]': cfg.prediction.velocity_std,
        **{k: v for k, v in disturbance_report(cfg, cert).items()
           if k == 'disturbance_bound'},
        'diagnostics': d.message if d is not None else 'none received while running',
    }


def main(argv=None) -> None:
    """Entry point of ``ros2 run dcmotor_observer demo``."""
    p = argparse.ArgumentParser(description='Simulator + observer, compared to the truth.')
    p.add_argument('--config', default='ctms_pm_motor.yaml',
                   help='parameter file, or the name of a shipped one (config/)')
    p.add_argument('--duration', type=float, default=5.0, help='simulated seconds')
    p.add_argument('--out', default='demo_out', help='folder for demo.csv and demo.png')
    p.add_argument('--executor', choices=('events', 'single'), default='events',
                   help='rclpy executor of the nodes and the demo (events: about 5x cheaper '
                        'per message, so a loaded 2-core machine keeps up at 1 kHz)')
    p.add_argument('--joints', type=int, default=0,
                   help='run N joints in one simulator and one observer, from the '
                        'single-joint --config (each a motor of its own)')
    args = p.parse_args(argv)
    if args.joints < 0 or args.joints > 64:
        sys.stderr.write(f'error: --joints: {args.joints} must be between 1 and 64 (0: the '
                         'file as it is)\n')
        sys.exit(2)
    try:
        summary = run_demo(config_file(args.config), args.duration, args.out,
                           executor=args.executor, joints=args.joints)
    except (ValueError, RuntimeError) as e:
        sys.stderr.write(f'error: {e}\n')
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        print(f'{k:>{width}}: {v:.6g}' if isinstance(v, float) else f'{k:>{width}}: {v}')


if __name__ == '__main__':
    main()
