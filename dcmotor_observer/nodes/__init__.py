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
