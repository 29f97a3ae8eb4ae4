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

"""Soak: drive the observer node at 1 kHz for a long time; report memory growth and losses.

    python benchmarks/soak.py --duration 1800 [--rate 1000] [--json OUT]

Starts the observer and the simulator as two processes (as on a robot), samples the
observer's resident memory (/proc/<pid>/status VmRSS) every ``--sample`` seconds, and
at the end compares what the simulator sent (duration x rate + 1 samples) with what
the observer accounted for in its diagnostics (accepted + skipped, by reason).
Lost = sent - accounted. Not part of the default test run (pytest -m soak runs it).
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
from dcmotor_observer.entry import bound_threads  # noqa: E402 (before numpy loads)
bound_threads()

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402, I100
import rclpy  # noqa: E402
from rclpy.node import Node  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = os.path.join(os.path.dirname(HERE), 'config', 'ctms_pm_motor.yaml')


def rss_kib(pid: int) -> int:
    """Return the resident set size of a process [KiB]."""
    with open(f'/proc/{pid}/status') as f:
        for line in f:
            if line.startswith('VmRSS:'):
                return int(line.split()[1])
    return -1


def main(argv=None) -> int:
    """Run the soak and print its report."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--duration', type=float, default=1800.0, help='[s] of simulated input')
    p.add_argument('--rate', type=float, default=1000.0, help='input rate [Hz]')
    p.add_argument('--sample', type=float, default=10.0, help='memory sampling period [s]')
    p.add_argument('--executor', default='single', choices=('single', 'events'))
    p.add_argument('--json', help='also write the report as JSON here')
    args = p.parse_args(argv)
    rclpy.init()
    node = Node('soak_monitor')
    last = {}
    node.create_subscription(DiagnosticArray, '/diagnostics',
                             lambda m: last.update({'status': m.status[0]}), 10)
    base = [sys.executable, '-m']
    obs = subprocess.Popen(base + ['dcmotor_observer.entry', 'observer', '--executor',
                                   args.executor, '--ros-args', '--params-file', CONFIG],
                           stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    time.sleep(3.0)
    sim = subprocess.Popen(base + ['dcmotor_observer.entry', 'simulator', '--ros-args',
                                   '--params-file', CONFIG, '-p',
                                   f'simulator.duration:={args.duration}', '-p',
                                   f'simulator.rate:={args.rate}'],
                           stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    memory = []
    t0 = time.monotonic()
    next_sample = t0
    try:
        while time.monotonic() - t0 < args.duration + 20.0:
            rclpy.spin_once(node, timeout_sec=0.2)
            if time.monotonic() >= next_sample:
                memory.append((round(time.monotonic() - t0, 1), rss_kib(obs.pid)))
                next_sample += args.sample
            st = last.get('status')
            if st is not None and 'STALE' in st.message and time.monotonic() - t0 > \
                    args.duration + 5.0:
                break
    finally:
        for proc in (sim, obs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in (sim, obs):
            try:
                proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                proc.kill()
    st = last.get('status')
    values = {kv.key: kv.value for kv in st.values} if st is not None else {}
    skipped = {k[len('skipped.'):]: int(v) for k, v in values.items()
               if k.startswith('skipped.')}
    accepted = int(values.get('samples.accepted', 0))
    sent = int(args.duration * args.rate) + 1
    after_warmup = [m for t, m in memory if t >= 60.0] or [m for _, m in memory]
    report = {
        'duration [s]': args.duration, 'rate [Hz]': args.rate, 'executor': args.executor,
        'samples_sent': sent, 'samples_accepted': accepted, 'skipped': skipped,
        'lost': sent - accepted - sum(skipped.values()),
        'rss_start [KiB]': memory[0][1] if memory else None,
        'rss_after_60s [KiB]': after_warmup[0] if after_warmup else None,
        'rss_end [KiB]': memory[-1][1] if memory else None,
        'rss_growth_after_60s [KiB]': (after_warmup[-1] - after_warmup[0])
        if after_warmup else None,
        'memory_samples': memory,
    }
    node.destroy_node()
    rclpy.try_shutdown()
    for k, v in report.items():
        if k != 'memory_samples':
            print(f'{k:>28}: {v}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
