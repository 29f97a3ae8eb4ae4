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

"""The processes' entry points: bound the BLAS threads, then start the real ``main()``.

Every matrix here is at most a few dozen entries wide. A multithreaded BLAS on such
matrices spends its time waking threads: on a 2-core machine ``tune`` ran 7x slower with
OpenBLAS's default thread count than with one thread, and a node's sample callback had
multi-millisecond stalls. The thread count of OpenBLAS, MKL, BLIS and OpenMP is read once,
when numpy loads, so it must be set before anything imports numpy: that is why the
console scripts of setup.py (``ros2 run dcmotor_observer observer``, ``tune``, ...) start
here, in a module that imports nothing but the standard library, and only then import
the module that holds ``main()``. Importing the package itself changes nothing.

``DCMOTOR_BLAS_THREADS`` (default 1) sets the count; it wins over OPENBLAS_NUM_THREADS
and its kin, which may be set machine-wide for other programs. An entry point called
from a Python that has already loaded numpy leaves its thread pools as they are (they are
sized when numpy loads; threadpoolctl could resize them, but no rosdep key exists for it
and every process of this package starts here anyway).

While a node process starts (importing numpy, scipy and rclpy can take seconds on a
busy machine), SIGINT and SIGTERM end it at once with status 0 (however many arrive);
the node's own handlers (:func:`dcmotor_observer.nodes.runner.run`) take over before it
makes its node. The verbs (exit status 130) and the demo handle Ctrl-C themselves.
"""

import importlib
import os
import signal
import sys

THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS',
                    'BLIS_NUM_THREADS', 'VECLIB_MAXIMUM_THREADS', 'NUMEXPR_NUM_THREADS')


def blas_threads() -> int:
    """Return the BLAS thread count asked for by DCMOTOR_BLAS_THREADS (default 1)."""
    text = os.environ.get('DCMOTOR_BLAS_THREADS', '1').strip()
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        sys.stderr.write(f'DCMOTOR_BLAS_THREADS = {text!r} is not a whole number >= 1: '
                         'using 1 BLAS thread\n')
        n = 1
    return n


def bound_threads() -> str:
    """Bound the BLAS / OpenMP threads of this process; return how it was done."""
    n = blas_threads()
    if 'numpy' not in sys.modules:
        for name in THREAD_VARIABLES:
            os.environ[name] = str(n)
        return f'environment ({n} thread{"s" * (n > 1)})'
    return 'not bounded: numpy was already loaded (its thread pools are sized at load)'


def _quit_while_starting(signum, frame):
    # Nothing has been written yet, so nothing needs cleaning up: end at once. Raising
    # SystemExit instead unwinds whatever import is running and then runs the exit
    # handlers, and the second SIGINT that ros2 launch forwards ms after the terminal's
    # lands in the middle of that.
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(0)


def start(target: str, node: bool = False) -> int:
    """Bound the threads, import ``module:function`` and return what it returns.

    ``node``: a node process (its main() is :func:`dcmotor_observer.nodes.runner.run`,
    which installs its own handlers before it makes the node): until then a signal ends
    it at once. The verbs and the demo keep Python's KeyboardInterrupt, which they turn
    into their own ending (exit status 130; the demo stops its children).
    """
    bound_threads()
    if node:
        for sig in (signal.SIGINT, signal.SIGTERM):
            if signal.getsignal(sig) in (signal.default_int_handler, signal.SIG_DFL):
                signal.signal(sig, _quit_while_starting)
    module, _, function = target.partition(':')
    return getattr(importlib.import_module(module), function)()


def observer():
    """``ros2 run dcmotor_observer observer``."""
    return start('dcmotor_observer.nodes.observer_node:main', node=True)


def simulator():
    """``ros2 run dcmotor_observer simulator``."""
    return start('dcmotor_observer.nodes.simulator_node:main', node=True)


def player():
    """``ros2 run dcmotor_observer player``."""
    return start('dcmotor_observer.nodes.player_node:main', node=True)


def demo():
    """``ros2 run dcmotor_observer demo``."""
    return start('dcmotor_observer.tools.demo:main')


def cli():
    """``python -m dcmotor_observer <verb>``."""
    return start('dcmotor_observer.commands.cli:main')


def _verb(name):
    def run():
        return start(f'dcmotor_observer.commands.cli:{name}_main')
    run.__name__ = name
    run.__doc__ = f'``ros2 run dcmotor_observer {name}``.'
    return run


tune = _verb('tune')
analyze = _verb('analyze')
simulate = _verb('simulate')
replay = _verb('replay')
record = _verb('record')
identify = _verb('identify')


ENTRIES = {'observer': observer, 'simulator': simulator, 'player': player, 'demo': demo,
           'cli': cli, 'tune': tune, 'analyze': analyze, 'simulate': simulate,
           'replay': replay, 'record': record, 'identify': identify}

if __name__ == '__main__':  # python -m dcmotor_observer.entry <name> [arguments]
    if len(sys.argv) < 2 or sys.argv[1] not in ENTRIES:
        sys.stderr.write(f'usage: python -m dcmotor_observer.entry {{{",".join(ENTRIES)}}} '
                         '[arguments]\n')
        sys.exit(2)
    sys.exit(ENTRIES[sys.argv.pop(1)]())
