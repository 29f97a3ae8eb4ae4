"""The ROS 2 shell: nodes that translate messages and parameters into calls of the core.

Importing this package

* sets OPENBLAS_NUM_THREADS=1 (unless the user set it) before numpy loads:
  multithreaded BLAS causes rare multi-millisecond stalls in the small matrix calls of a
  node;
* makes SIGINT and SIGTERM end the process quietly with status 0 while it is still
  starting (importing numpy, scipy, rclpy can take seconds on a busy machine), until
  :func:`dcmotor_observer.nodes.runner.run` installs the handlers that stop a running
  node cleanly.
"""

import os
import signal
import sys

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')


def _quit_while_starting(signum, frame):
    sys.exit(0)


if __name__ != '__main__':
    for _sig in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(_sig) in (signal.default_int_handler, signal.SIG_DFL):
            signal.signal(_sig, _quit_while_starting)
