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

"""Live benchmark: the observer node against a bare relay node, side by side in one run.

    python benchmarks/live.py [--quick] [--json OUT]

The nodes under test (DUT) publish one JointState per trigger: the relay republishes the
trigger message as it came (as an rclpy message, or serialized bytes: ``--raw``, which is
how the observer node takes joint_states and publishes its estimate), the observer
publishes its estimate (and velocity and estimate/armature_current to their subscribers,
of which the sink is none). The relay and
the CTMS observer subscribe to joint_states, armature_current and armature_voltage (three
messages in per sample); the relay "joint_states only" and the servo observer with its
current in JointState.effort to joint_states alone (one in, one out), and each observer
is compared with the relay that takes the same messages. Each run has three processes,
so that no GIL is shared:

  source  publishes the held inputs, then joint_states stamped with the send time
          (time.time_ns), at a fixed rate for a fixed time
  DUT     the observer node (python -m dcmotor_observer.nodes.observer_node) or the relay
  sink    records receive time - stamp of every output (SingleThreadedExecutor) and the
          DUT's count of processed samples from its /diagnostics

Reported per DUT and executor: at 1 kHz the latency (sink receive - source stamp) p50/p99,
the DUT's CPU share (utime + stime from /proc over the run) and CPU per sample; and the
highest rate of a sweep at which the DUT processed >= 99.9 % of the samples sent. The
observer's *added* latency is its percentile minus the relay's, and its cost ratio is its
CPU per sample over the relay's, both from the same run. Machines are noisy: runs
alternate relay, observer at every point.

The roles run as ``live.py source|sink|relay ...``; they are internal.
"""

import argparse
import json
import os
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', '93')

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CONFIG = os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml')
SERVO = os.path.join(ROOT, 'config', 'small_servo.yaml')  # the current in JointState.effort
HELD = ('armature_current', 'armature_voltage')
CLK_TCK = os.sysconf('SC_CLK_TCK')
from dcmotor_observer.entry import bound_threads  # noqa: E402 (before numpy loads)
bound_threads()
import numpy as np  # noqa: E402, I100, I201
# the nodes under test (config, extra arguments): the relay; the CTMS observer as
# configured (three messages in a sample: current, voltage, joint_states; its optional
# velocity and estimate/<signal> topics are published only to subscribers, and the sink
# subscribes to the estimate alone); the same with the optional topics off; and the servo
# observer, its current in JointState.effort: one message in, one out, as the relay that
# subscribes to joint_states alone
DUTS = {'relay': None, 'relay, joint_states only': None,
        'relay, joint_states only, serialized': None, 'observer': (CONFIG, []),
        'observer, estimate only': (CONFIG, ['-p', 'io.publish_velocity:=false',
                                             '-p', 'io.publish_signal_estimates:=false']),
        'observer, current in effort': (SERVO, ['-p', 'io.current_source:=effort'])}


# ------------------------------------------------------------------------- roles
def _qos():
    from dcmotor_observer.nodes.conversions import SENSOR_QOS
    return SENSOR_QOS


def _executor(kind):
    from rclpy.executors import SingleThreadedExecutor
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def source(args) -> int:
    """Publish held inputs and stamped joint_states at --rate for --duration from --start-at."""
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    rclpy.init()
    node = rclpy.create_node('bench_source')
    qos = _qos()
    held = [node.create_publisher(Float64, name, qos) for name in HELD]
    trig = node.create_publisher(JointState, 'joint_states', qos)
    pubs = held + [trig]
    while time.time() < args.start_at:
        time.sleep(0.01)
    matched = all(p.get_subscription_count() > 0 for p in pubs)
    n = int(round(args.rate * args.duration))
    period = 1.0 / args.rate
    cur, volt = Float64(data=0.1), Float64(data=1.0)
    js = JointState(name=['motor_joint'], position=[0.0], effort=[0.1])
    t0 = time.perf_counter()
    for k in range(n):
        deadline = t0 + k * period
        while True:
            wait = deadline - time.perf_counter()
            if wait <= 0:
                break
            time.sleep(wait if wait > 2e-4 else 0)
        held[0].publish(cur)
        held[1].publish(volt)
        js.position[0] = 1e-3 * k
        ns = time.time_ns()
        js.header.stamp.sec = ns // 1_000_000_000
        js.header.stamp.nanosec = ns % 1_000_000_000
        trig.publish(js)
    elapsed = time.perf_counter() - t0
    print(json.dumps({'sent': n, 'seconds': elapsed, 'matched': matched}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def sink(args) -> int:
    """Record latency of --topic messages and the DUT's processed count, for --seconds."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    rclpy.init()
    node = rclpy.create_node('bench_sink')
    lat = []

    def on_msg(msg):
        rx = time.time_ns()
        lat.append(rx - (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec))

    diag = {}

    def on_diag(msg):
        for st in msg.status:
            for kv in st.values:
                if kv.key == 'samples.accepted':
                    diag['processed'] = int(kv.value)
    node.create_subscription(JointState, args.topic, on_msg, _qos())
    node.create_subscription(DiagnosticArray, '/diagnostics', on_diag, 10)
    ex = _executor(args.executor)
    ex.add_node(node)
    end = time.time() + args.seconds
    while time.time() < end:
        ex.spin_once(timeout_sec=0.05)
    print(json.dumps({'latency_ns': lat, 'processed': diag.get('processed', -1)}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def relay(args) -> int:
    """Bare relay: hold the scalar inputs, republish each joint_states on ``relayed``.

    ``--no-held``: joint_states alone (one message in, one out).
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64
    rclpy.init()
    node = rclpy.create_node('bench_relay')
    qos = _qos()
    latest = {}
    count = [0]
    for name in () if args.no_held else HELD:
        node.create_subscription(Float64, name,
                                 lambda m, name=name: latest.__setitem__(name, m.data), qos)
    pub = node.create_publisher(JointState, 'relayed', qos)

    def on_js(msg):
        count[0] += 1
        pub.publish(msg)
    node.create_subscription(JointState, 'joint_states', on_js, qos, raw=args.raw)
    diag = node.create_publisher(DiagnosticArray, '/diagnostics', 10)

    def report():  # the same once-a-second count the observer publishes
        st = DiagnosticStatus(name='relay', values=[
            KeyValue(key='samples.accepted', value=str(count[0]))])
        diag.publish(DiagnosticArray(status=[st]))
    node.create_timer(1.0, report)
    ex = _executor(args.executor)
    ex.add_node(node)
    try:
        while rclpy.ok():  # the events executor's spin() runs no callback (rclpy 7.1.x)
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# ------------------------------------------------------------------- orchestration
def cpu_seconds(pid: int) -> float:
    """Return a process's utime + stime [s] (all its threads, from /proc)."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime, stime


def one_run(dut: str, executor: str, rate: float, duration: float,
            warmup: float = 5.0) -> dict:
    """Run source -> DUT -> sink once; return the measurements."""
    me = [sys.executable, os.path.abspath(__file__)]
    if DUTS[dut] is None:
        cmd, topic = me + ['relay', '--executor', executor], 'relayed'
        if dut != 'relay':
            cmd.append('--no-held')
        if 'serialized' in dut:
            cmd.append('--raw')
    else:
        config, extra = DUTS[dut]
        cmd = [sys.executable, '-m', 'dcmotor_observer.entry', 'observer', '--executor',
               executor, '--ros-args', '--params-file', config] + extra
        topic = 'estimate'
    dut_p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
    start_at = time.time() + warmup
    sink_p = subprocess.Popen(me + ['sink', '--topic', topic, '--seconds',
                                    str(warmup + duration + 3.5)],
                              stdout=subprocess.PIPE, text=True)
    src_p = subprocess.Popen(me + ['source', '--rate', str(rate), '--duration', str(duration),
                                   '--start-at', repr(start_at)],
                             stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(max(0.0, start_at - time.time()))
        cpu0, w0 = cpu_seconds(dut_p.pid), time.monotonic()
        src_out, _ = src_p.communicate(timeout=duration * 5 + 60)
        cpu1, w1 = cpu_seconds(dut_p.pid), time.monotonic()
        sink_out, _ = sink_p.communicate(timeout=60)
    finally:
        from dcmotor_observer.tools.demo import stop_processes
        stop_processes([src_p, sink_p, dut_p], timeout=15.0)
    src = json.loads(src_out.strip().splitlines()[-1])
    snk = json.loads(sink_out.strip().splitlines()[-1])
    lat = sorted(snk['latency_ns'])
    sent = src['sent']

    def pct(q):
        return lat[min(len(lat) - 1, int(q * len(lat)))] * 1e-3 if lat else float('nan')
    return {'dut': dut, 'executor': executor, 'rate': rate, 'sent': sent,
            'source_rate': sent / src['seconds'], 'matched': src['matched'],
            'processed': snk['processed'], 'received': len(lat),
            'processed_share': snk['processed'] / sent if sent else float('nan'),
            'p50_us': pct(0.50), 'p99_us': pct(0.99),
            'cpu_share': (cpu1 - cpu0) / (w1 - w0),
            'cpu_per_sample_us': (cpu1 - cpu0) / max(snk['processed'], 1) * 1e6}


def run_all(quick: bool, executors=None, sweep: bool = True) -> dict:
    """Latency and cost at 1 kHz (median of repeats), then the rate sweep, per executor."""
    duration = 2.0 if quick else 10.0
    repeats = 1 if quick else 3
    sweep_s = 1.0 if quick else 3.0
    rates = () if quick or not sweep else (2000.0, 3000.0, 5000.0, 7000.0, 10000.0)
    executors = executors or (('single',) if quick else ('single', 'events'))
    out = {'at_1khz': [], 'runs_1khz': [], 'sweep': [], 'quick': quick}
    for ex in executors:
        runs = {dut: [] for dut in DUTS}
        for _ in range(repeats):  # alternate the nodes: slow drifts of the machine hit all
            for dut in DUTS:
                r = one_run(dut, ex, 1000.0, duration)
                runs[dut].append(r)
                print(f'  live 1 kHz {dut}/{ex}: {_brief(r)}', file=sys.stderr)
        for dut, rs in runs.items():
            out['runs_1khz'] += rs
            med = dict(rs[0])
            for key in ('p50_us', 'p99_us', 'cpu_share', 'cpu_per_sample_us',
                        'processed_share'):
                med[key] = float(np.median([r[key] for r in rs]))
            med['processed'] = sum(r['processed'] for r in rs)
            med['sent'] = sum(r['sent'] for r in rs)
            out['at_1khz'].append(med)
        failed = set()
        for rate in rates:
            for dut in DUTS:
                if dut in failed:
                    continue
                r = one_run(dut, ex, rate, sweep_s)
                out['sweep'].append(r)
                print(f'  live sweep {dut}/{ex} {rate:.0f} Hz: {_brief(r)}', file=sys.stderr)
                if r['processed_share'] < 0.999 or r['source_rate'] < 0.98 * rate:
                    failed.add(dut)
    return out


def _brief(r):
    return (f'processed {r["processed"]}/{r["sent"]}, source {r["source_rate"]:.0f} Hz, '
            f'p50 {r["p50_us"]:.0f} us, p99 {r["p99_us"]:.0f} us, cpu {r["cpu_share"]:.2f}, '
            f'{r["cpu_per_sample_us"]:.0f} us/sample')


def max_rate(sweep: list, dut: str, ex: str):
    """Return the highest swept rate with >= 99.9 % processed (1 kHz counts as the floor)."""
    ok = [r['rate'] for r in sweep if r['dut'] == dut and r['executor'] == ex and
          r['processed_share'] >= 0.999 and r['source_rate'] >= 0.98 * r['rate']]
    return max(ok) if ok else None


def _max_rate_text(sweep: list, dut: str, ex: str) -> str:
    runs = [r for r in sweep if r['dut'] == dut and r['executor'] == ex]
    m = max_rate(sweep, dut, ex)
    best = f'{m:.0f}' if m is not None else '< ' + (f'{runs[0]["rate"]:.0f}' if runs else '?')
    if not runs:
        return 'not swept'
    last = runs[-1]
    if last['source_rate'] < 0.98 * last['rate']:
        return (f'>= {best} (at {last["rate"]:.0f} Hz the source reached only '
                f'{last["source_rate"]:.0f} Hz)')
    if last['processed_share'] < 0.999:
        return f'{best} ({last["processed_share"]:.1%} processed at {last["rate"]:.0f} Hz)'
    return f'>= {best} (highest swept)'


def table(res: dict) -> list:
    """Return the markdown lines of the live results."""
    lines = ['| executor | node | p50 latency [us] | p99 latency [us] | CPU share at 1 kHz | '
             'CPU per sample [us] | processed at 1 kHz | max rate, >= 99.9 % processed [Hz] |',
             '|---|---|---|---|---|---|---|---|']
    by = {(r['dut'], r['executor']): r for r in res['at_1khz']}
    for ex in dict.fromkeys(r['executor'] for r in res['at_1khz']):
        for dut in DUTS:
            r = by[(dut, ex)]
            mtxt = _max_rate_text(res['sweep'], dut, ex)
            lines.append(f'| {ex} | {dut} | {r["p50_us"]:.0f} | {r["p99_us"]:.0f} | '
                         f'{r["cpu_share"]:.1%} | {r["cpu_per_sample_us"]:.0f} | '
                         f'{r["processed"]}/{r["sent"]} | {mtxt} |')
    lines.append('')
    lines.append('| executor | node | against | added p50 [us] | added p99 [us] | CPU per '
                 'sample, node / relay |')
    lines.append('|---|---|---|---|---|---|')
    for ex in dict.fromkeys(r['executor'] for r in res['at_1khz']):
        for dut in [d for d in DUTS if DUTS[d] is not None]:
            # the relay with the same messages in: three (CTMS) or joint_states alone, as
            # rclpy messages (what a relay is written as) and serialized (as the observer)
            bases = ('relay, joint_states only', 'relay, joint_states only, serialized') \
                if 'effort' in dut else ('relay',)
            for base in bases:
                r, o = by[(base, ex)], by[(dut, ex)]
                lines.append(f'| {ex} | {dut} | {base} | {o["p50_us"] - r["p50_us"]:.0f} | '
                             f'{o["p99_us"] - r["p99_us"]:.0f} | '
                             f'{o["cpu_per_sample_us"] / r["cpu_per_sample_us"]:.2f} |')
    return lines


def main(argv=None) -> int:
    """Dispatch a role, or run the whole live benchmark."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest='role')
    s = sub.add_parser('source')
    s.add_argument('--rate', type=float, required=True)
    s.add_argument('--duration', type=float, required=True)
    s.add_argument('--start-at', type=float, required=True)
    k = sub.add_parser('sink')
    k.add_argument('--topic', required=True)
    k.add_argument('--seconds', type=float, required=True)
    k.add_argument('--executor', default='single', choices=('single', 'events'))
    r = sub.add_parser('relay')
    r.add_argument('--executor', default='single', choices=('single', 'events'))
    r.add_argument('--no-held', action='store_true', help='subscribe to joint_states only')
    r.add_argument('--raw', action='store_true', help='take and publish serialized bytes')
    p.add_argument('--quick', action='store_true', help='short runs (CI)')
    p.add_argument('--executor', choices=('single', 'events'), action='append',
                   help='only this executor (repeatable; default both, quick: single)')
    p.add_argument('--no-sweep', action='store_true', help='1 kHz only, no rate sweep')
    p.add_argument('--json', help='write the raw results here')
    args = p.parse_args(argv)
    if args.role:
        return {'source': source, 'sink': sink, 'relay': relay}[args.role](args)
    res = run_all(args.quick, tuple(args.executor or ()), not args.no_sweep)
    print('\n'.join(table(res)))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(res, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
