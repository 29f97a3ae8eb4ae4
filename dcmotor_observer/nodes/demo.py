"""The demo: simulator and observer as two processes, compared against the truth.

``ros2 run dcmotor_observer demo`` (or ``python -m dcmotor_observer.nodes.demo``)
starts the simulator and the observer node with one parameter file, listens
to the simulator's truth and the observer's estimate, and after
``--duration`` seconds prints the velocity-estimate error and the
certificate, and writes ``demo.csv`` and ``demo.png``.

DDS discovery stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
unless you set that variable yourself.
"""

import argparse
import os
import signal
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from .conversions import SENSOR_QOS, stamp_ns  # noqa: E402
from ..config import load_config  # noqa: E402
from ..errors import eigenvalues_text  # noqa: E402
from ..paths import config_file  # noqa: E402
from ..report import disturbance_report  # noqa: E402


class Monitor(Node):
    """Collect truth and estimate by stamp, and the observer's diagnostics."""

    def __init__(self):
        """Subscribe to true_state, estimate and /diagnostics."""
        super().__init__('demo_monitor')
        self.truth, self.estimate = {}, {}
        self.diagnostics = None
        self.last_truth = None
        q = SENSOR_QOS
        self.create_subscription(JointState, 'true_state', self._truth, q)
        self.create_subscription(JointState, 'estimate', self._estimate, q)
        self.create_subscription(DiagnosticArray, '/diagnostics', self._diag, 10)

    def _truth(self, m):
        self.truth[stamp_ns(m.header.stamp)] = m.velocity[0]
        self.last_truth = time.monotonic()

    def _estimate(self, m):
        self.estimate[stamp_ns(m.header.stamp)] = m.velocity[0]

    def _diag(self, m):
        # keep the diagnostics seen while the simulation runs (after it, they go STALE)
        running = self.last_truth is not None and time.monotonic() - self.last_truth < 0.2
        for st in m.status:
            if 'velocity observer' in st.name and running:
                self.diagnostics = st


def _node_cmd(module: str, params_file: str, extra):
    return [sys.executable, '-m', f'dcmotor_observer.nodes.{module}', '--ros-args',
            '--params-file', params_file] + sum((['-p', e] for e in extra), [])


def run_demo(config: str, duration: float, out: str, settle: float = 0.5) -> dict:
    """Run the demo; return the summary it prints."""
    cfg = load_config(config, 'observer')
    cert = cfg.design.certificate()
    for name in ('demo.csv', 'demo.png'):  # a failed run must not leave an old result
        path = os.path.join(out, name)
        if os.path.exists(path):
            os.remove(path)
    rclpy.init()
    mon = Monitor()
    env = dict(os.environ)
    procs = [subprocess.Popen(_node_cmd('observer_node', config, []), env=env)]
    # the observer first, so that it is listening when the first sample comes
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and mon.count_publishers('estimate') == 0:
        rclpy.spin_once(mon, timeout_sec=0.05)
    procs.append(subprocess.Popen(_node_cmd('simulator_node', config,
                                            [f'simulator.duration:={duration}',
                                             'simulator.wait_for_truth_subscriber:=true']),
                                  env=env))
    try:
        end = time.monotonic() + duration / cfg['simulator.speed'] + 30.0
        while time.monotonic() < end:
            rclpy.spin_once(mon, timeout_sec=0.01)
            if mon.last_truth is not None and time.monotonic() - mon.last_truth > 1.0:
                break  # the simulation has finished
            for p in procs:
                if p.poll() is not None:
                    raise RuntimeError(f'{p.args[2]} exited with status {p.returncode}')
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
        mon.destroy_node()
        rclpy.try_shutdown()
    keys = sorted(set(mon.truth) & set(mon.estimate))
    if not keys:
        raise RuntimeError('no estimate matched the truth: did the nodes start? '
                           f'({len(mon.truth)} truth, {len(mon.estimate)} estimates)')
    t = (np.array(keys) - keys[0]) * 1e-9
    w = np.array([mon.truth[k] for k in keys])
    w_hat = np.array([mon.estimate[k] for k in keys])
    err = w_hat - w
    late = t >= settle
    os.makedirs(out, exist_ok=True)
    np.savetxt(os.path.join(out, 'demo.csv'), np.column_stack([t, w, w_hat, err]),
               delimiter=',', header='t,omega,omega_hat,error', comments='', fmt='%.10g')
    from ..plots import overview
    png = overview(os.path.join(out, 'demo.png'), {'t': t, 'omega': w, 'omega_hat': w_hat},
                   f'{cfg.motor.kind} motor, live nodes')
    d = mon.diagnostics
    return {
        'config': config, 'samples_truth': len(mon.truth), 'samples_estimated': len(keys),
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
        'plot': png, 'csv': os.path.join(out, 'demo.csv'),
    }


def main(argv=None) -> None:
    """Entry point of ``ros2 run dcmotor_observer demo``."""
    p = argparse.ArgumentParser(description='Simulator + observer, compared to the truth.')
    p.add_argument('--config', default='ctms_pm_motor.yaml',
                   help='parameter file, or the name of a shipped one (config/)')
    p.add_argument('--duration', type=float, default=5.0, help='simulated seconds')
    p.add_argument('--out', default='demo_out', help='folder for demo.csv and demo.png')
    args = p.parse_args(argv)
    try:
        summary = run_demo(config_file(args.config), args.duration, args.out)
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
