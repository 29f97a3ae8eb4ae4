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

"""Running a node as a process: init, executor, spin, and every way of stopping, in one place.

Shaped like the ros2/demos ``main()``: parse our own arguments, ``rclpy.init``, make
the node, spin, destroy, shut down. What it adds is a clean stop at any moment:

* rclpy's own SIGINT handler shuts the context down *while* callbacks may be running, so
  a timer that publishes at that moment raises ("publisher's context is invalid"), and
  a second Ctrl-C lands as KeyboardInterrupt inside ``destroy_node``. Here rclpy is
  initialised without its signal handlers; SIGINT and SIGTERM (what ``ros2 launch``
  sends after SIGINT) only set a flag, the spin loop checks it between callbacks, and
  the node is destroyed and the context shut down after the loop: exit status 0, no
  traceback, however many signals arrive and however busy the machine is.
* The EventsExecutor of the Jazzy wheels' rclpy (7.1.x) runs no callback in ``spin()``
  (it loops at full CPU), so every executor is driven by ``spin_once`` with a timeout.
* The stop is bounded: see :func:`teardown`.
* A node that cannot start (bad parameters) exits 1 with the reason logged.
"""

import argparse
import faulthandler
import gc
import signal
import sys
import threading
from typing import Callable, Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from .params import StartupError

SPIN_TIMEOUT = 0.1  # [s]: how soon the loop sees a stop request when nothing arrives
TEARDOWN_TIMEOUT = 4.0  # [s]: the longest a stop may take before the process is ended


class StopFlag:
    """Set by SIGINT / SIGTERM (or a node that has finished), read by the spin loop."""

    def __init__(self):
        """Start unset."""
        self._event = threading.Event()
        self.reason = ''

    def set(self, reason: str = 'stop requested') -> None:
        """Ask the loop to stop (signal-safe: only sets a flag)."""
        if not self._event.is_set():
            self.reason = reason
        self._event.set()

    def __bool__(self) -> bool:
        """Return whether a stop was asked for."""
        return self._event.is_set()


def make_executor(kind: str):
    """Return the executor: 'single' (SingleThreadedExecutor) or 'events' (EventsExecutor)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin(executor, stop: StopFlag) -> None:
    """Run callbacks until ``stop`` is set or the context shuts down."""
    while not stop and rclpy.ok():
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)


def teardown(executor, node) -> None:
    """Shut the executor down, destroy the node, shut rclpy down: in this order, bounded.

    An executor holds the entities of its nodes until it is shut down: the EventsExecutor
    kept them past ``destroy_node``, so the node's DDS participant was only deleted when
    ``run()`` returned and the executor was collected, after the context's shutdown and
    with the signals already ignored. Deleting a participant can hang in the Fast DDS of
    the Jazzy wheels (2.14) while it handles another participant's departure (both nodes
    of a launch stop on the same Ctrl-C): twice in 202 demo launches stopped here, the
    main thread spinning in ``DomainParticipant::set_listener`` with the GIL held, so
    that no Python code ran again and launch had to SIGKILL the node 15 s later.
    faulthandler's watchdog is a C thread: after TEARDOWN_TIMEOUT it writes the stack of
    every thread to stderr (where it hung) and ends the process with status 1.
    """
    faulthandler.dump_traceback_later(TEARDOWN_TIMEOUT, exit=True)
    try:
        if executor is not None:
            executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    finally:
        faulthandler.cancel_dump_traceback_later()


def _install(stop: StopFlag) -> None:
    def handler(signum, frame):
        stop.set(signal.Signals(signum).name)
    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def run(node_factory: Callable, argv: Optional[list] = None) -> int:
    """Make a node with ``node_factory(stop)`` and spin it; return the exit status.

    The factory gets the :class:`StopFlag`, so that a node with a natural end (the
    player at the end of its bag, a simulator with a duration) can finish the process.
    """
    argv = list(sys.argv if argv is None else argv)
    args = rclpy.utilities.remove_ros_args(argv)[1:]
    p = argparse.ArgumentParser()
    p.add_argument('--executor', choices=('single', 'events'), default='single',
                   help='rclpy executor (events: experimental, about 5x cheaper per message)')
    opts, _ = p.parse_known_args(args)
    stop = StopFlag()
    _install(stop)
    node = executor = None
    status = 0
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        node = node_factory(stop)
        # the start-up objects (rclpy, numpy, scipy: ~60,000) never become garbage: moved
        # out of the collector's reach, its passes get cheaper (8 us of 49 per sample here)
        gc.freeze()
        executor = make_executor(opts.executor)
        executor.add_node(node)
        spin(executor, stop)
    except StartupError as e:
        rclpy.logging.get_logger('dcmotor_observer').fatal(str(e))
        status = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # nothing below may be interrupted: the signal handlers only set the flag
        teardown(executor, node)
        # and from here on a signal is ignored: at exit Python puts its own handlers back
        # to the default, under which a late Ctrl-C would kill the process (status -2)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
    return status


def main_for(node_class) -> Callable[[Optional[list]], None]:
    """Return the ``main(argv)`` entry point of a node class (the ros2/demos shape)."""
    def main(argv=None) -> None:
        sys.exit(run(lambda stop: node_class(stop=stop), argv))
    main.__doc__ = f'Entry point of the {node_class.__name__} process.'
    return main
