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

r"""Replay a fleet of bags in parallel processes: one output folder per bag, one table.

``replay BAG [BAG ...] --out DIR [--jobs N]`` with several bags, or with a folder of bags,
replays each bag (:func:`~dcmotor_observer.commands.replay.replay`, which the verb hands
to :func:`run_fleet`: the fleet does not import the replay) in a process of its own, at most N at
once (default: the number of cores this process may use), into ``DIR/<bag name>/``
(``estimates``, ``replay.csv``, ``replay.png``, and ``summary.json``: the bag's summary,
or its error), and prints a table: bag, status, samples, skipped, RMSE against the truth
(when the bag has one), warnings, elapsed time and the job's peak memory. A bag that
fails (unreadable, no usable sample, a crash of its process) is reported in the table and
in its summary.json and does not stop the others; the exit status is then 2. Memory is
bounded per job: the replay holds a block of messages and two blocks of estimates,
whatever the bag's length (the table's peak RSS shows it), so N jobs need about N times
that.

What is a bag: an .mcap file (also .mcap.zstd), or a folder with metadata.yaml (rosbag2's
bag folder). Any other folder is a folder of bags: each of its entries that is a bag (an
.mcap file, a folder with metadata.yaml or with .mcap files of its own) is replayed on its
own, named after the entry (without .mcap). One lone bag argument keeps the one-bag
behaviour: its outputs go straight into DIR.

On a cluster with shared storage, run the same command on every node over its share of
the bag list; each bag writes only its own ``DIR/<bag name>/`` (with its summary.json),
so the nodes never collide (bag names must be unique across the list). With a job array
(SLURM; 16 tasks, each replaying every 16th bag of the list with the 2 cores it asks
for; paths without spaces)::

    ls -d /cluster/bags/* > /cluster/bags.txt; mkdir -p /cluster/replays
    sbatch --array=0-15 --cpus-per-task=2 --wrap 'python -m dcmotor_observer replay \
        $(awk -v k=$SLURM_ARRAY_TASK_ID "(NR - 1) % 16 == k" /cluster/bags.txt) \
        --out /cluster/replays --jobs 2 --no-plots --no-progress \
        > /cluster/replays/table_$SLURM_ARRAY_TASK_ID.md'

or one bag per job with GNU parallel over the nodes' ssh logins (2 jobs per node; a lone
bag writes straight into its --out folder: the same layout; ``{/.}`` is the bag's name
for an .mcap file or a bag folder)::

    parallel --sshloginfile nodes.txt --jobs 2 --joblog replays.log \
        'python -m dcmotor_observer replay {} --out /cluster/replays/{/.} --no-progress' \
        :::: /cluster/bags.txt

Afterwards ``/cluster/replays/*/summary.json`` hold the bags' numbers (status 'ok' or
'failed' and the error), and each command's exit status (the job array's, GNU
parallel's joblog) says whether any of its bags failed.
"""

import json
import math
import multiprocessing
from multiprocessing.connection import wait
import os
import resource
import sys
import time
import traceback
from typing import Callable, Dict, List, Optional, Sequence, Tuple

BAG_SUFFIXES = ('.mcap', '.mcap.zstd')


def is_bag(path: str) -> bool:
    """Return whether a path is one bag: an .mcap file, or a folder with metadata.yaml."""
    if os.path.isfile(path):
        return True
    return os.path.isdir(path) and os.path.exists(os.path.join(path, 'metadata.yaml'))


def _bag_entry(path: str) -> bool:
    """Return whether an entry of a folder of bags is a bag."""
    if os.path.isfile(path):
        return path.endswith(BAG_SUFFIXES)
    if not os.path.isdir(path):
        return False
    if os.path.exists(os.path.join(path, 'metadata.yaml')):
        return True
    return any(p.endswith(BAG_SUFFIXES) for p in os.listdir(path))


def bag_name(path: str) -> str:
    """Return a bag's name: its file or folder name without .mcap (or .mcap.zstd)."""
    name = os.path.basename(os.path.normpath(path))
    for suffix in sorted(BAG_SUFFIXES, key=len, reverse=True):
        if name.endswith(suffix) and len(name) > len(suffix):
            return name[:-len(suffix)]
    return name


def plan(args: Sequence[str]) -> Tuple[List[str], bool]:
    """Return (the bags to replay, whether it is the one-bag case) for the BAG arguments.

    Raises ValueError naming the argument for a path that does not exist or a folder
    that holds no bag. One argument that is not a folder of bags is the one-bag case (its
    errors are the replay's own).
    """
    if len(args) == 1 and (is_bag(args[0]) or not os.path.isdir(args[0])):
        return [args[0]], True
    bags: List[str] = []
    for a in args:
        if is_bag(a):
            bags.append(a)
        elif os.path.isdir(a):
            found = [os.path.join(a, p) for p in sorted(os.listdir(a))
                     if _bag_entry(os.path.join(a, p))]
            if not found:
                raise ValueError(f'BAG {a!r}: the folder holds no bag (no metadata.yaml, no '
                                 '.mcap file, no bag folder)')
            bags += found
        else:
            raise ValueError(f'BAG {a!r}: no such file or folder')
    return bags, False


def out_names(bags: Sequence[str]) -> List[str]:
    """Return one output folder name per bag: its name, made unique with _2, _3, ...

    A bag keeps its own name unless an earlier bag has it; a renamed bag never takes the
    name of another bag (``a/run``, ``b/run``, ``c/run_2``: run, run_3, run_2).
    """
    own = [bag_name(b) for b in bags]
    natural, taken, out = set(own), set(), []
    for name in own:
        candidate, k = name, 1
        while candidate in taken or (candidate != name and candidate in natural):
            k += 1
            candidate = f'{name}_{k}'
        taken.add(candidate)
        out.append(candidate)
    return out


def default_jobs() -> int:
    """Return the number of cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def jsonable(v):
    """Return v as JSON can hold it (NaN and infinities as strings)."""
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, (str, int, float, bool)) or v is None:
        return v
    if hasattr(v, 'item'):
        return jsonable(v.item())
    return str(v)


def _peak_rss() -> float:
    """Return this process's peak resident memory [bytes] (VmHWM; else ru_maxrss)."""
    try:
        with open('/proc/self/status') as f:
            for line in f:
                if line.startswith('VmHWM:'):
                    return int(line.split()[1]) * 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0


def _job(conn, replay_one: Callable[..., dict], bag: str, out: str, options: dict) -> None:
    """Replay one bag (in its own process); send ('ok', summary) or ('failed', message)."""
    t0 = time.perf_counter()
    try:
        s = replay_one(bag, out, progress=False, **options)
        result = {'status': 'ok', **jsonable(s)}
    except Exception as e:  # any failure of one bag is reported, never fatal to the fleet
        kind = '' if isinstance(e, ValueError) else f'{type(e).__name__}: '
        result = {'status': 'failed', 'bag': bag, 'error': f'{kind}{e}'}
        if not isinstance(e, (ValueError, OSError)):
            result['traceback'] = traceback.format_exc()
    result['wall [s]'] = time.perf_counter() - t0
    result['peak_rss [MB]'] = _peak_rss() / 1e6
    try:
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, 'summary.json'), 'w', encoding='utf-8') as f:
            json.dump(result, f, indent=2)
    except OSError:
        pass
    conn.send(result)
    conn.close()


def _context(module: str):
    """Return the process start method: a fork server with ``module`` imported once."""
    if 'forkserver' in multiprocessing.get_all_start_methods():
        ctx = multiprocessing.get_context('forkserver')
        ctx.set_forkserver_preload([module])
        return ctx
    return multiprocessing.get_context('spawn')


_Task = Tuple[str, Optional[str], str, str]  # (bag, joint, output folder, label)


def _tasks(bags: Sequence[str], out: str, joints: Optional[Sequence[Sequence[Optional[str]]]],
           single: bool) -> List[_Task]:
    """Return one task per bag, or per joint of each bag (see :func:`run_fleet`)."""
    names = out_names(bags)
    joints = [[None]] * len(bags) if joints is None else [list(j) or [None] for j in joints]
    tasks = []
    for bag, name, js in zip(bags, names, joints):
        for j in js:
            where = out if single and j is not None else os.path.join(out, name)
            where = os.path.join(where, j) if j is not None else where
            tasks.append((bag, j, where, name if j is None else f'{name} {j}'))
    return tasks


def _start(ctx, replay_one: Callable[..., dict], task: _Task, options: dict):
    """Start the process of one task; return (it, the pipe its result comes by)."""
    bag, joint, where, label = task
    rx, tx = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_job, args=(tx, replay_one, bag, where, {**options, 'joint': joint}),
                    name=f'replay {label}')
    p.start()
    tx.close()
    return p, rx


def _result(p, rx, task: _Task) -> dict:
    """Return the result of a finished task's process (a failure when it died without one)."""
    res = None
    try:
        if rx.poll():
            res = rx.recv()
    except (EOFError, OSError):
        res = None
    p.join()
    if res is None:
        code = p.exitcode
        why = f'killed by signal {-code}' if code is not None and code < 0 else \
            f'exit status {code}'
        res = {'status': 'failed', 'bag': task[0],
               'error': f'the replay process died ({why}): out of memory?'}
    res['bag'], res['joint'], res['out'] = task[0], task[1], task[2]
    return res


def run_fleet(bags: Sequence[str], out: str, jobs: Optional[int] = None,
              config: Optional[str] = None, node: str = 'observer',
              joint_topic: str = '/joint_states', plots: bool = True,
              progress: bool = True,
              joints: Optional[Sequence[Sequence[Optional[str]]]] = None,
              single: bool = False, *, replay_one: Callable[..., dict]) -> List[dict]:
    """Replay the bags in parallel processes into out/<name>/; return one result per task.

    ``replay_one``: what replays one bag into a folder and returns its summary (the replay
    verb passes :func:`~dcmotor_observer.commands.replay.replay`); it runs in the task's
    process, its module imported once by the fork server.
    ``joints``: per bag, the joints of a many-joint parameter file to replay, each a task
    of its own into out/<name>/<joint>/ (``single``: one bag, into out/<joint>/); None
    (the default) is one task per bag. Each result: 'status' ('ok' or 'failed'), 'bag',
    'joint' (or None), 'out', and the summary (ok) or 'error' (failed), 'wall [s]',
    'peak_rss [MB]'. In the order of ``bags``, then of their joints.
    """
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f'--jobs: {jobs!r} must be an integer >= 1')
    options = {'config': config, 'node': node, 'joint_topic': joint_topic, 'plots': plots}
    tasks = _tasks(bags, out, joints, single)
    ctx = _context(replay_one.__module__)
    todo = list(range(len(tasks)))
    running: Dict[object, Tuple[int, object, object]] = {}  # sentinel: (i, process, pipe)
    results: List[Optional[dict]] = [None] * len(tasks)
    done = 0
    try:
        while todo or running:
            while todo and len(running) < jobs:
                i = todo.pop(0)
                p, rx = _start(ctx, replay_one, tasks[i], options)
                running[p.sentinel] = (i, p, rx)
            for sentinel in wait(list(running)):
                i, p, rx = running.pop(sentinel)
                results[i] = res = _result(p, rx, tasks[i])
                done += 1
                if progress:
                    sys.stderr.write(f'replay [{done}/{len(tasks)}] {tasks[i][3]}: '
                                     f'{res["status"]} ({res.get("wall [s]", 0.0):.1f} s)\n')
                    sys.stderr.flush()
    finally:
        for i, p, rx in running.values():  # interrupted: stop the jobs this call started
            p.terminate()
            p.join()
    return results


def _number(v, fmt: str) -> str:
    return '-' if v is None else format(v, fmt)


def table(results: Sequence[dict]) -> str:
    """Return the fleet's results as a markdown table, one row per task, then the errors."""
    rows = [('bag', 'joint', 'status', 'samples', 'skipped', 'RMSE [rad/s]', 'warnings',
             'elapsed [s]', 'peak RSS [MB]')]
    errors = []
    for r in results:
        ok = r['status'] == 'ok'
        rmse = r.get('velocity_rmse_vs_truth [rad/s]') if ok else None
        rows.append((bag_name(r['bag']), r.get('joint') or '-', 'ok' if ok else 'FAILED',
                     str(r['samples_estimated']) if ok else '-',
                     str(sum(r['skipped'].values())) if ok else '-',
                     _number(rmse if isinstance(rmse, float) else None, '.4g'),
                     str(len(r['warnings'])) if ok else '-',
                     _number(r.get('wall [s]'), '.2f'),
                     _number(r.get('peak_rss [MB]'), '.0f')))
        if not ok:
            where = f'{r["bag"]} ({r["joint"]})' if r.get('joint') else r['bag']
            errors.append(f'{where}: {r["error"]}')
    widths = [max(len(row[j]) for row in rows) for j in range(len(rows[0]))]
    lines = ['| ' + ' | '.join(c.ljust(w) for c, w in zip(row, widths)) + ' |'
             for row in rows]
    lines.insert(1, '|' + '|'.join('-' * (w + 2) for w in widths) + '|')
    failed = len(errors)
    lines.append('')
    what = 'replays' if any(r.get('joint') for r in results) else 'bags replayed'
    lines.append(f'{len(results) - failed} of {len(results)} {what}'
                 + (f', {failed} failed:' if failed else ''))
    lines += errors
    return '\n'.join(lines)
