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

"""Replay speed, side by side in one run: mcap's iteration, the per-message and the fast replay.

    python benchmarks/replay_speed.py [--seconds 600] [--config config/ctms_pm_motor.yaml]
                                      [--dir DIR] [--record] [--json] [--rounds 1]

Writes the bag ``record('config/ctms_pm_motor.yaml', seconds, bag)`` writes (the same
topics, messages, order and custom data; with --record by record() itself, else from the
same ``run_plant`` output with :meth:`BagWriter.write_columns`, which takes seconds
instead of minutes: :func:`write_bag`), then times on it

  (a) mcap's own reader merely iterating: ``for _ in make_reader(f).iter_messages(): pass``
  (b) the per-message replay: ``replay(bag, out, method='messages')``
  (c) the fast replay end to end: ``replay(bag, out)`` (columns, vectorised assembly,
      Estimator.process per block, write_columns and the vectorised CSV)

each in a fresh process (so each has its own peak RSS; imports not timed), and reports
the ratio (c) / (a) (target <= 0.2, goal 0.05), the compute-only rate (the replay's
assembly + estimation + tables, samples/s), the read / compute / write shares of (c), the
fixed cost of the summary (certificate, disturbance bound: not per sample), and the peak
memory (the peak RSS, VmHWM, over the process's RSS after its imports; also of (c) on a
bag 10 times shorter: bounded memory does not grow with the bag). Checks that (b) and (c)
wrote the same CSV, byte for byte. Prints a markdown table. Wall times; no assertions.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

FLOAT = 'std_msgs/msg/Float64'
JOINT = 'sensor_msgs/msg/JointState'
START = 1_700_000_000_000_000_000
BLOCK = 20000  # samples per write_columns block


def write_bag(config: str, seconds: float, path: str, start_ns: int = START) -> dict:
    """Write what ``record(config, seconds, path, start_ns)`` writes, with write_columns.

    The same topics and per-sample order (held inputs, the trigger, the truth, the true
    currents), the same values, stamps, log times and custom data (test_replay_fast
    checks the messages equal record's).
    """
    import numpy as np
    from dcmotor_observer.io.bag import CONFIG_KEY
    from dcmotor_observer.io.bag import BagWriter
    from dcmotor_observer.params.config import load_config
    from dcmotor_observer.sim.simulation import run_plant
    cfg = load_config(config, 'simulator', observer=False)
    run = run_plant(cfg.scenario(), seconds, 1.0 / cfg['simulator.rate'])
    joint = cfg['io.joint_name']
    effort = cfg['io.current_source'] == 'effort'
    with open(config, encoding='utf-8') as f:
        custom = {CONFIG_KEY: f.read()}
    voltages = [n for n in cfg.plant().input_names if n in run.measured]
    currents = [n for n in ('armature_current', 'field_current') if n in run.measured]
    scalars = voltages + [n for n in currents if not (effort and n == 'armature_current')]
    ns_all = start_ns + np.array([int(round(tk * 1e9)) for tk in run.stamps], dtype=np.int64)
    with BagWriter(path, custom) as w:
        for a in range(0, len(run.t), BLOCK):
            b = min(len(run.t), a + BLOCK)
            ns = ns_all[a:b]
            for n in scalars:
                w.write_columns('/' + n, FLOAT, ns, data=run.measured[n][a:b])
            eff = run.measured['armature_current'][a:b] / cfg['io.effort_scale'] \
                if effort else None
            w.write_columns('/joint_states', JOINT, ns, names=[joint],
                            position=run.measured['position'][a:b], effort=eff)
            w.write_columns('/true_state', JOINT, ns, names=[joint],
                            position=run.true['position'][a:b],
                            velocity=run.true['velocity'][a:b],
                            effort=run.true['load_torque'][a:b])
            for n in currents:
                w.write_columns('/true_' + n, FLOAT, ns, data=run.true[n][a:b])
            w.flush()
    return {'samples': len(run.t), 'messages': sum(w._counts.values())}


_CHILD = r'''
import json, os, sys, time
def status(key):  # VmRSS now, VmHWM its peak (ru_maxrss would count the parent's, forked)
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(key + ':'):
                return int(line.split()[1]) * 1024
what, bag, out = sys.argv[1:4]
from mcap.reader import make_reader
from dcmotor_observer.commands.replay import replay
import numpy, scipy.linalg, scipy.signal  # noqa: imports not timed
base = status('VmRSS')
t0 = time.perf_counter()
res = {}
if what == 'mcap':
    n = 0
    mcap = next(os.path.join(bag, f) for f in sorted(os.listdir(bag)) if f.endswith('.mcap'))
    with open(mcap, 'rb') as f:
        for _ in make_reader(f).iter_messages():
            n += 1
    res['messages'] = n
else:
    s = replay(bag, out, None, plots=False, progress=False, method=what)
    res.update({k: s[k] for k in ('samples_estimated', 'messages_read', 'skipped',
                                   'read_path', 'time [s]', 'time_shares', 'elapsed [s]')})
res['wall [s]'] = time.perf_counter() - t0
peak = status('VmHWM')
res['peak_rss [MB]'] = peak / 1e6
res['peak_over_imports [MB]'] = (peak - base) / 1e6
print(json.dumps(res))
'''


def _child(what: str, bag: str, out: str) -> dict:
    env = dict(os.environ, OPENBLAS_NUM_THREADS='1')
    r = subprocess.run([sys.executable, '-c', _CHILD, what, bag, out], capture_output=True,
                       text=True, env=env, check=False)
    if r.returncode != 0:
        raise RuntimeError(f'{what}: {r.stderr.strip()[-2000:]}')
    return json.loads(r.stdout.strip().splitlines()[-1])


def run(seconds: float, config: str, folder: str, use_record: bool, rounds: int) -> dict:
    """Write the bag, time (a), (b), (c) in fresh processes; return the figures."""
    bag = os.path.join(folder, 'bag')
    t0 = time.perf_counter()
    if use_record:
        from dcmotor_observer.commands.record import record
        info = record(config, seconds, bag, start_ns=START)
        info = {'samples': info['samples']}
    else:
        info = write_bag(config, seconds, bag)
    made = time.perf_counter() - t0
    size = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag))
    best: dict = {}
    for _ in range(rounds):  # interleaved rounds; the fastest of each kept
        for what in ('mcap', 'messages', 'columns'):
            out = os.path.join(folder, what)
            shutil.rmtree(out, ignore_errors=True)
            res = _child(what, bag, out)
            if what not in best or res['wall [s]'] < best[what]['wall [s]']:
                best[what] = res
    short = os.path.join(folder, 'bag_short')  # memory: the same replay, 10 x shorter
    write_bag(config, seconds / 10, short)
    tenth = _child('columns', short, os.path.join(folder, 'columns_short'))
    with open(os.path.join(folder, 'messages', 'replay.csv'), 'rb') as f:
        a = f.read()
    with open(os.path.join(folder, 'columns', 'replay.csv'), 'rb') as f:
        b = f.read()
    mc, ms, co = best['mcap'], best['messages'], best['columns']
    t = co['time [s]']
    return {
        'bag': {'seconds': seconds, 'samples': info['samples'], 'messages': mc['messages'],
                'size [MB]': size / 1e6, 'written in [s]': made,
                'written by': 'record()' if use_record else 'write_columns'},
        '(a) mcap iterate [s]': mc['wall [s]'],
        '(b) per-message replay [s]': ms['wall [s]'],
        '(c) fast replay [s]': co['wall [s]'],
        '(c) / (a)': co['wall [s]'] / mc['wall [s]'],
        '(b) / (a)': ms['wall [s]'] / mc['wall [s]'],
        '(b) / (c)': ms['wall [s]'] / co['wall [s]'],
        '(c) streaming part (read + compute + write) [s]': sum(t.values()),
        '(c) fixed part (config, certificate, disturbance bound, summary) [s]':
            co['wall [s]'] - sum(t.values()),
        '(c) read / compute / write [s]': t,
        '(c) shares of read / compute / write': co['time_shares'],
        '(b) read (+ per-message assembly) / compute / write [s]': ms['time [s]'],
        'compute only [samples/s]': co['samples_estimated'] / t['compute'],
        'end to end (c) [samples/s]': co['samples_estimated'] / co['wall [s]'],
        'read path (c)': co['read_path'],
        'peak RSS over imports [MB]': {k: v['peak_over_imports [MB]'] for k, v in best.items()},
        'peak RSS [MB]': {k: v['peak_rss [MB]'] for k, v in best.items()},
        'peak RSS over imports of (c) on a bag 10 x shorter [MB]':
            tenth['peak_over_imports [MB]'],
        'samples estimated (b), (c)': (ms['samples_estimated'], co['samples_estimated']),
        'CSV of (b) and (c) byte-equal': a == b,
    }


def _markdown(res: dict) -> str:
    b = res['bag']
    lines = [f'Replay speed on a {b["seconds"]:g} s bag ({b["samples"]} samples, '
             f'{b["messages"]} messages, {b["size [MB]"]:.0f} MB, written by '
             f'{b["written by"]}); wall times, each in a fresh process.', '',
             '| quantity | value |', '|---|---|']
    for k, v in res.items():
        if k == 'bag':
            continue
        if isinstance(v, float):
            v = f'{v:.4g}'
        elif isinstance(v, dict):
            v = ', '.join(f'{kk}: {vv:.3g}' if isinstance(vv, float) else f'{kk}: {vv}'
                          for kk, vv in v.items())
        lines.append(f'| {k} | {v} |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    """Run the benchmark; print the markdown table (or JSON)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--seconds', type=float, default=600.0)
    p.add_argument('--config', default=os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'))
    p.add_argument('--dir', help='work folder (default: a temporary one, removed)')
    p.add_argument('--record', action='store_true', help='write the bag with record()')
    p.add_argument('--rounds', type=int, default=1, help='interleaved rounds (fastest kept)')
    p.add_argument('--json', action='store_true')
    args = p.parse_args(argv)
    if not args.seconds > 0:
        p.error(f'--seconds: {args.seconds!r} must be > 0')
    if args.rounds < 1:
        p.error(f'--rounds: {args.rounds!r} must be >= 1')
    folder = args.dir or tempfile.mkdtemp(prefix='replay_speed_')
    os.makedirs(folder, exist_ok=True)
    try:
        res = run(args.seconds, args.config, folder, args.record, args.rounds)
    finally:
        if not args.dir:
            shutil.rmtree(folder, ignore_errors=True)
    print(json.dumps(res, indent=2) if args.json else _markdown(res))
    return 0


if __name__ == '__main__':
    sys.exit(main())
