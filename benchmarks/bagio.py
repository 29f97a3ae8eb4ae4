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

"""Bag input/output speed, side by side in one run: mcap's reader, messages(), columns().

    python benchmarks/bagio.py [--seconds 600] [--rate 1000] [--dir DIR] [--json]

Writes a bag like the simulator's (``/joint_states`` with one joint, ``/armature_current``,
``/armature_voltage``, ``/true_state``; ``seconds * rate + 1`` samples, 4 messages each)
with :meth:`BagWriter.write_columns`, then times on it

  (a) mcap's own Python reader merely iterating: ``for _ in make_reader(f).iter_messages()``
  (b) ``BagReader.messages()`` with ``decode()`` of every message
  (c) ``BagReader.columns()`` of the four topics (blocks of 100 000 messages)

and the peak memory of (c) (in a fresh process: peak RSS over its RSS after the imports, and
tracemalloc's peak of Python/numpy allocations), then writing the replay's estimates
(``/estimate`` JointState + ``/velocity`` Float64 per sample) per message with
:meth:`BagWriter.write` against :meth:`BagWriter.write_columns` (blocks of 20 000 samples),
checking that both bags hold the same messages. Wall times; no assertions on them.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from dcmotor_observer.io.bag import BagReader, BagWriter, joint_state

HERE = os.path.dirname(os.path.abspath(__file__))

FLOAT = 'std_msgs/msg/Float64'
JOINT = 'sensor_msgs/msg/JointState'
TOPICS = {'/joint_states': JOINT, '/armature_current': FLOAT, '/armature_voltage': FLOAT,
          '/true_state': JOINT}
START = 1_700_000_000_000_000_000


def signals(n: int, rate: float) -> dict:
    """Return the samples of a smooth motor-like run (SI units)."""
    t = np.arange(n) / rate
    return {'t_ns': START + np.round(t * 1e9).astype(np.int64),
            'position': 0.5 * t + 0.1 * np.sin(3 * t),  # rad
            'velocity': 0.5 + 0.3 * np.cos(3 * t),  # rad/s
            'load': 0.01 * np.sin(0.2 * t),  # N m
            'current': 0.2 + 0.05 * np.sin(7 * t),  # A
            'voltage': 6.0 * np.sign(np.sin(0.5 * t))}  # V


def make_bag(path: str, seconds: float, rate: float, block: int = 20000) -> dict:
    """Write the input bag with write_columns; return its size and the time taken."""
    n = int(round(seconds * rate)) + 1
    s = signals(n, rate)
    t0 = time.perf_counter()
    with BagWriter(path) as w:
        for a in range(0, n, block):
            b = min(n, a + block)
            ns = s['t_ns'][a:b]
            w.write_columns('/armature_voltage', FLOAT, ns, data=s['voltage'][a:b])
            w.write_columns('/armature_current', FLOAT, ns, data=s['current'][a:b])
            w.write_columns('/joint_states', JOINT, ns, names=['motor_joint'],
                            position=s['position'][a:b])
            w.write_columns('/true_state', JOINT, ns, names=['motor_joint'],
                            position=s['position'][a:b], velocity=s['velocity'][a:b],
                            effort=s['load'][a:b])
            w.flush()
    return {'samples': n, 'messages': 4 * n, 'write [s]': time.perf_counter() - t0,
            'size [MB]': sum(os.path.getsize(os.path.join(path, f))
                             for f in os.listdir(path)) / 1e6}


def mcap_iterate(path: str) -> dict:
    """(a): mcap's reader, iterating the messages without decoding."""
    from mcap.reader import make_reader
    mcap = next(os.path.join(path, f) for f in os.listdir(path) if f.endswith('.mcap'))
    t0 = time.perf_counter()
    n = 0
    with open(mcap, 'rb') as f:
        for _ in make_reader(f).iter_messages():
            n += 1
    return {'messages': n, 'time [s]': time.perf_counter() - t0}


def messages_decode(path: str) -> dict:
    """(b): BagReader.messages() and decode() of each."""
    t0 = time.perf_counter()
    n = 0
    for m in BagReader(path).messages():
        m.decode()
        n += 1
    return {'messages': n, 'time [s]': time.perf_counter() - t0}


def columns_read(path: str) -> dict:
    """(c): BagReader.columns() of the four topics."""
    t0 = time.perf_counter()
    r = BagReader(path)
    n = 0
    blocks = 0
    checksum = 0.0
    for b in r.columns(TOPICS):
        blocks += 1
        n += len(b)
        checksum += float(b['/true_state'].velocity.sum())
    return {'messages': n, 'blocks': blocks, 'time [s]': time.perf_counter() - t0,
            'fast_path': r.report.fast_path, 'bytes_read': r.report.bytes_read,
            'checksum': checksum}


def _status(key: str) -> float:
    """Return a /proc/self/status value [MB] (VmRSS: now, VmHWM: the peak so far)."""
    with open('/proc/self/status') as f:
        for line in f:
            if line.startswith(key + ':'):
                return int(line.split()[1]) / 1024
    return float('nan')


def columns_memory(path: str) -> dict:
    """Peak memory of (c), in a fresh process (RSS, and tracemalloc in a second pass)."""
    code = (  # run in this folder: -c puts it on sys.path, for import bagio
        'import json, tracemalloc\n'
        'import bagio\n'
        'base = bagio._status("VmRSS")\n'
        f'bagio.columns_read({os.path.abspath(path)!r})\n'
        'peak = bagio._status("VmHWM")\n'
        'tracemalloc.start()\n'
        f'bagio.columns_read({os.path.abspath(path)!r})\n'
        'traced = tracemalloc.get_traced_memory()[1]\n'
        'print(json.dumps({"rss before [MB]": base, "peak rss [MB]": peak, '
        '"peak rss - rss before [MB]": peak - base, "tracemalloc peak [MB]": traced / 1e6}))\n')
    r = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                       check=True, cwd=HERE, env=dict(os.environ, OPENBLAS_NUM_THREADS='1'))
    return json.loads(r.stdout.strip().splitlines()[-1])


def write_estimates(folder: str, seconds: float, rate: float, block: int = 20000) -> dict:
    """Write /estimate + /velocity per message and by columns; check both bags agree."""
    n = int(round(seconds * rate)) + 1
    s = signals(n, rate)
    one = os.path.join(folder, 'per_message')
    t0 = time.perf_counter()
    with BagWriter(one) as w:
        ns_all = s['t_ns'].tolist()
        pos, vel, load = s['position'].tolist(), s['velocity'].tolist(), s['load'].tolist()
        for j, ns in enumerate(ns_all):
            w.write('/velocity', FLOAT, {'data': vel[j]}, ns)
            w.write('/estimate', JOINT, joint_state(ns, 'motor_joint', [pos[j]], [vel[j]],
                                                    [load[j]]), ns)
    t_one = time.perf_counter() - t0
    cols = os.path.join(folder, 'columnar')
    t0 = time.perf_counter()
    with BagWriter(cols) as w:
        for a in range(0, n, block):
            b = min(n, a + block)
            ns = s['t_ns'][a:b]
            w.write_columns('/velocity', FLOAT, ns, data=s['velocity'][a:b])
            w.write_columns('/estimate', JOINT, ns, names=['motor_joint'],
                            position=s['position'][a:b], velocity=s['velocity'][a:b],
                            effort=s['load'][a:b])
            w.flush()
    t_cols = time.perf_counter() - t0
    same = _same_messages(one, cols)
    return {'samples': n, 'messages': 2 * n, 'per message [s]': t_one, 'columnar [s]': t_cols,
            'speed-up': t_one / t_cols, 'same messages': same}


def _same_messages(a: str, b: str) -> bool:
    """Compare two bags' messages (topic, log time, sequence, data) in file order.

    mcap's StreamReader, not ``iter_messages(log_time_order=False)``: that one decodes
    every chunk of the file before it yields the first message (all of it in memory).
    """
    from itertools import zip_longest
    from mcap.records import Channel, Message
    from mcap.stream_reader import StreamReader

    def raw(path):
        mcap = next(os.path.join(path, f) for f in os.listdir(path) if f.endswith('.mcap'))
        topics = {}
        with open(mcap, 'rb') as f:
            for r in StreamReader(f).records:
                if isinstance(r, Channel):
                    topics[r.id] = r.topic
                elif isinstance(r, Message):
                    yield topics[r.channel_id], r.log_time, r.sequence, r.data
    return all(x == y for x, y in zip_longest(raw(a), raw(b)))


def main(argv=None) -> int:
    """Run the benchmark and print the numbers."""
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--seconds', type=float, default=600.0, help='bag length [s]')
    ap.add_argument('--rate', type=float, default=1000.0, help='sample rate [Hz]')
    ap.add_argument('--dir', default=None, help='work folder (default: a temporary one)')
    ap.add_argument('--json', action='store_true', help='print JSON')
    args = ap.parse_args(argv)
    work = args.dir or tempfile.mkdtemp(prefix='bagio_')
    os.makedirs(work, exist_ok=True)
    bag = os.path.join(work, 'input')
    if os.path.exists(bag):
        shutil.rmtree(bag)
    out = {'input bag': make_bag(bag, args.seconds, args.rate)}
    out['(a) mcap iter_messages'] = mcap_iterate(bag)
    out['(b) BagReader.messages + decode'] = messages_decode(bag)
    out['(c) BagReader.columns'] = columns_read(bag)
    out['(c) memory'] = columns_memory(bag)
    ta = out['(a) mcap iter_messages']['time [s]']
    out['ratios'] = {'(a) / (c)': ta / out['(c) BagReader.columns']['time [s]'],
                     '(b) / (c)': out['(b) BagReader.messages + decode']['time [s]'] /
                     out['(c) BagReader.columns']['time [s]']}
    est = os.path.join(work, 'estimates')
    if os.path.exists(est):
        shutil.rmtree(est)
    os.makedirs(est)
    out['write estimates'] = write_estimates(est, args.seconds, args.rate)
    out['process peak rss [MB]'] = _status('VmHWM')
    if args.dir is None:
        shutil.rmtree(work)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f'{k}:')
            for kk, vv in (v.items() if isinstance(v, dict) else [('', v)]):
                print(f'  {kk:>32}: {vv:.4g}' if isinstance(vv, float) else f'  {kk:>32}: {vv}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
