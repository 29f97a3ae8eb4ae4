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

"""Many joints: CPU of one observer node for six joints, against one joint and six nodes.

    python benchmarks/joints.py [--quick] [--json OUT]

A source process publishes one sensor_msgs/JointState per sample with every joint
(position, and the current as effort) at 1 kHz in real time, stamped 1 ms apart: the
measured signals of the simulated motors (small_servo.yaml's, current_filtered with a load
state, auto tuning; joint k with (1 + 0.1 (k - 1)) times its inertia), computed before it
starts (the simulator node runs six plants more slowly than real time here, and a slower
stream changes what a message costs). Three set-ups run side by side in one run, each
with the same source:

  one joint     one observer node, one joint (estimate only: io.publish_velocity and
                io.publish_signal_estimates false, as the many-joint node publishes)
  six joints    one observer node with io.joint_names of six joints
  six nodes     six single-joint observer nodes, one per joint, on the same JointState

Measured: the observer processes' CPU time (utime + stime from /proc) while the source
runs, per JointState sent, after the nodes have started (tuning is start-up work), and
the estimates received per joint. Reported: CPU per sample and the ratios to one joint.
Every executor is the EventsExecutor (the nodes' --executor events; the counter's). Noisy:
the set-ups alternate, and each is run --repeat times (the median is reported).
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', '94')

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

from dcmotor_observer.entry import bound_threads  # noqa: E402 (before numpy loads)
bound_threads()
import numpy as np  # noqa: E402, I100, I201
from live import cpu_seconds  # noqa: E402, I100, I202 (utime + stime, from /proc)

JOINTS = 6


def files(tmp: str) -> dict:
    """Write the parameter files of the three set-ups; return their paths."""
    from dcmotor_observer.params import paramfile
    from dcmotor_observer.tools.demo import joints_file
    base = os.path.join(ROOT, 'config', 'small_servo.yaml')
    six = joints_file(base, JOINTS, tmp)
    params = paramfile.load(six)
    singles = []
    for k in range(JOINTS):
        name = f'joint_{k + 1}'
        one = {n: v for n, v in params.items() if not n.startswith('joint_')}
        one.pop('io.joint_names')
        one['io.joint_name'] = name
        for n, v in params.items():
            if n.startswith(name + '.'):
                one[n[len(name) + 1:]] = v
        one['io.publish_velocity'] = False
        one['io.publish_signal_estimates'] = False
        path = os.path.join(tmp, f'{name}.yaml')
        with open(path, 'w', encoding='utf-8') as f:
            f.write(paramfile.dump_values(one))
        singles.append(path)
    return {'six': six, 'singles': singles}


class Counter:
    """Count the estimates per joint: a subscriber, as a controller would be, on the cheap
    EventsExecutor (on 2 cores its own CPU competes with the nodes')."""

    def __init__(self):
        """Subscribe to estimate."""
        import rclpy
        from rclpy.experimental import EventsExecutor
        from sensor_msgs.msg import JointState
        from dcmotor_observer.nodes.conversions import SENSOR_QOS
        rclpy.init()
        self.node = rclpy.create_node('bench_joint_counter')
        self.counts = {}
        self.last = None  # [s, monotonic] of the last estimate
        self.node.create_subscription(JointState, 'estimate', self._on, SENSOR_QOS)
        self.executor = EventsExecutor()
        self.executor.add_node(self.node)

    def _on(self, m):
        self.last = time.monotonic()
        for name in m.name:
            self.counts[name] = self.counts.get(name, 0) + 1

    def spin(self, seconds: float) -> None:
        """Take messages for ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)


def source(path: str, duration: float, subscribers: int) -> int:
    """Publish the measured JointStates of a simulated run at 1 kHz, in real time.

    The plants are simulated first (record()'s run_plant, every joint of ``path``), so
    that the source keeps 1 kHz whatever the joint count: the simulator node runs six
    plants more slowly than real time on this machine, and a slower stream would change
    what a message costs. Waits for ``subscribers`` subscriptions; prints what it sent.
    """
    import rclpy
    from sensor_msgs.msg import JointState
    from dcmotor_observer.nodes.conversions import SENSOR_QOS
    from dcmotor_observer.params import paramfile
    from dcmotor_observer.params.config import load_joints
    from dcmotor_observer.params.joints import is_multi
    from dcmotor_observer.sim.simulation import run_plant
    cfgs = load_joints(path, 'simulator', observer=False)
    multi = is_multi(paramfile.load(path, 'simulator'))
    runs = [run_plant(c.scenario(), duration, 1e-3, seed=[c['simulator.seed'], k] if multi
                      else None) for k, c in enumerate(cfgs.values())]
    pos = np.array([r.measured['position'] for r in runs]).T.tolist()
    cur = np.array([r.measured['armature_current'] / c['io.effort_scale']
                    for r, c in zip(runs, cfgs.values())]).T.tolist()
    rclpy.init()
    node = rclpy.create_node('bench_joint_source')
    pub = node.create_publisher(JointState, 'joint_states', SENSOR_QOS)
    while pub.get_subscription_count() < subscribers:
        time.sleep(0.05)
    time.sleep(0.5)  # discovery completes both ways
    js = JointState(name=list(cfgs))
    start = time.time_ns() // 10 ** 9 * 10 ** 9
    t0 = time.perf_counter()
    for k in range(len(pos)):
        deadline = t0 + k * 1e-3
        while True:
            wait = deadline - time.perf_counter()
            if wait <= 0:
                break
            time.sleep(wait if wait > 2e-4 else 0)
        ns = start + k * 1_000_000
        js.header.stamp.sec, js.header.stamp.nanosec = ns // 10 ** 9, ns % 10 ** 9
        js.position, js.effort = pos[k], cur[k]
        pub.publish(js)
    print(json.dumps({'sent': len(pos), 'seconds': time.perf_counter() - t0}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _start(cmd):
    return subprocess.Popen([sys.executable, '-m', *cmd], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)


def run_setup(name: str, observer_files, sim_file: str, duration: float, counter: Counter,
              startup: float) -> dict:
    """Run one set-up; return CPU per sample [us] and the estimates counted."""
    obs = [_start(['dcmotor_observer.entry', 'observer', '--executor', 'events',
                   '--ros-args', '--params-file', f, '-r', f'__node:=observer_{i}'])
           for i, f in enumerate(observer_files)]
    sim = None
    try:
        t_start = time.monotonic()
        deadline = t_start + startup
        while time.monotonic() < deadline and \
                counter.node.count_publishers('estimate') < len(obs):
            counter.spin(0.1)
        started = time.monotonic() - t_start
        counter.spin(1.0)
        counter.counts = {}
        before = sum(cpu_seconds(p.pid) for p in obs)
        sim = subprocess.Popen([sys.executable, os.path.abspath(__file__), '--role', 'source',
                                '--file', sim_file, '--duration', str(duration),
                                '--subscribers', str(len(obs))], cwd=ROOT,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        t0 = time.monotonic()
        counter.last = None
        # done when the source has sent all and no estimate came for 1 s after the first
        trace = []  # (s since the source started, observer CPU [s], estimates so far)
        while time.monotonic() - t0 < duration + 120 and (
                sim.poll() is None or counter.last is None or
                time.monotonic() - counter.last < 1.0):
            counter.spin(0.1)
            trace.append((time.monotonic() - t0, sum(cpu_seconds(p.pid) for p in obs) - before,
                          sum(counter.counts.values())))
        cpu = sum(cpu_seconds(p.pid) for p in obs) - before
        report = json.loads(sim.communicate(timeout=30)[0].strip().splitlines()[-1])
    finally:
        from dcmotor_observer.tools.demo import stop_processes
        stop_processes(obs + ([sim] if sim else []), timeout=20.0)
    sent = report['sent']
    return {'setup': name, 'cpu_s': cpu, 'sent': sent, 'startup_s': started, 'trace': trace,
            'source_rate_hz': sent / report['seconds'],
            'cpu_per_sample_us': cpu / sent * 1e6, 'estimates': dict(counter.counts)}


def markdown(out: dict) -> str:
    """Return the result as a markdown table (for BENCHMARKS.md)."""
    med = out['median_cpu_per_sample_us']
    lines = [f'Observer CPU (utime + stime of the observer processes, from /proc) per '
             f'JointState at 1 kHz, EventsExecutor; {out["duration_s"]:g} s runs, median of '
             f'{out["repeat"]}, the set-ups alternating. Motors: small_servo.yaml '
             '(current_filtered, load state, auto), current as effort.', '',
             '| set-up | CPU per sample [us] | / one joint | estimates per joint (of sent) | '
             'start-up [s] |', '|---|---|---|---|---|']
    for name, rs in out['runs'].items():
        counts = sorted(c for r in rs for c in r['estimates'].values())
        got = f'{counts[0]} .. {counts[-1]} of {rs[0]["sent"]}' if counts else 'none'
        start = sorted(r['startup_s'] for r in rs)[len(rs) // 2]
        lines.append(f'| {name} | {med[name]:.0f} | {med[name] / med["one joint"]:.2f} | '
                     f'{got} | {start:.2f} |')
    lines += ['', 'Start-up: from starting the observer process(es) to every one of them '
              "advertising its estimate (imports, parameters, each joint's tuning), median."]
    ok = out['six_joints_over_one'] <= 1.5
    lines += ['', f'Six joints in one node cost {out["six_joints_over_one"]:.2f} x one joint '
              f'(target <= 1.5: {"met" if ok else "missed"}) and '
              f'{out["six_joints_over_six_nodes"]:.2f} x six single-joint nodes.']
    return '\n'.join(lines)


def main(argv=None) -> int:
    """Run the three set-ups --repeat times; print (and --json) the medians and ratios."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--quick', action='store_true', help='short runs (CI): proves it works')
    p.add_argument('--duration', type=float, default=None, help='simulated seconds per run')
    p.add_argument('--repeat', type=int, default=None)
    p.add_argument('--json', help='write the results here')
    p.add_argument('--role', choices=('bench', 'source'), default='bench',
                   help=argparse.SUPPRESS)
    p.add_argument('--file', help=argparse.SUPPRESS)
    p.add_argument('--subscribers', type=int, default=1, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.role == 'source':
        return source(args.file, args.duration, args.subscribers)
    duration = args.duration or (3.0 if args.quick else 20.0)
    repeat = args.repeat or (1 if args.quick else 3)
    tmp = tempfile.mkdtemp(prefix='dcmotor_joints_')
    f = files(tmp)
    counter = Counter()
    setups = [('one joint', [f['singles'][0]], f['singles'][0]),
              ('six joints', [f['six']], f['six']),
              ('six nodes', f['singles'], f['six'])]
    runs = {name: [] for name, _, _ in setups}
    for _ in range(repeat):
        for name, obs_files, sim_file in setups:
            r = run_setup(name, obs_files, sim_file, duration, counter, 120.0)
            runs[name].append(r)
            print(f'{name:>10}: {r["cpu_per_sample_us"]:7.0f} us/sample, estimates '
                  f'{sorted(r["estimates"].values())} of {r["sent"]} at '
                  f'{r["source_rate_hz"]:.0f} Hz (started in {r["startup_s"]:.1f} s)',
                  flush=True)
    med = {name: float(np.median([r['cpu_per_sample_us'] for r in rs]))
           for name, rs in runs.items()}
    out = {'duration_s': duration, 'repeat': repeat, 'median_cpu_per_sample_us': med,
           'six_joints_over_one': med['six joints'] / med['one joint'],
           'six_nodes_over_one': med['six nodes'] / med['one joint'],
           'six_joints_over_six_nodes': med['six joints'] / med['six nodes'], 'runs': runs}
    print(markdown(out))
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as fh:
            json.dump(out, fh, indent=1)
    counter.node.destroy_node()
    return 0


if __name__ == '__main__':
    sys.exit(main())
