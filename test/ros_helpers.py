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

"""Helpers for the ROS tests: an rclpy context per test, node processes, waiting."""

import os
import signal
import struct
import subprocess
import sys
import time
from typing import Callable, List

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from conftest import ROOT
from dcmotor_observer.nodes.conversions import SENSOR_QOS
from dcmotor_observer.params.paramfile import load as load_params_file


def overrides(config: str, **extra) -> List[Parameter]:
    """Return parameter overrides from a config file plus keyword changes (dots as __)."""
    vals = load_params_file(os.path.join(ROOT, 'config', config))
    vals.update({k.replace('__', '.'): v for k, v in extra.items()})
    return [Parameter(k, value=v) for k, v in vals.items()]


# A spin_until timeout only bounds a failure (a passing test returns as soon as its
# condition holds). Several nodes on one SingleThreadedExecutor beside busy processes run
# far below real time (~64 ms per simulated 1 ms sample was seen with two busy loops on
# two cores), so the timeouts written in the tests, sized for a quiet machine, are
# stretched by this factor.
SLOW = 4.0


def spin_until(executor: SingleThreadedExecutor, cond: Callable[[], bool],
               timeout: float) -> bool:
    """Spin until cond() holds or SLOW x timeout [s] passes; return cond()."""
    return _spin(executor, cond, SLOW * timeout)


def _spin(executor: SingleThreadedExecutor, cond: Callable[[], bool], timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        executor.spin_once(timeout_sec=0.01)
    return cond()


def spin_for(executor: SingleThreadedExecutor, seconds: float) -> None:
    """Spin for a while (not stretched: it waits for nothing)."""
    _spin(executor, lambda: False, seconds)


class NodeProcess:
    """A node run as its own process, as ``ros2 run`` would: through its console script's
    entry (dcmotor_observer.entry: the BLAS threads bounded, a quiet Ctrl-C while it
    starts), then the node's main() with ``--ros-args ...``."""

    def __init__(self, module: str, *ros_args: str, args=()):
        """Start the process; it inherits this test's ROS_DOMAIN_ID and LOCALHOST range.

        module: 'observer_node', 'simulator_node' or 'player_node'; args go before
        --ros-args (e.g. --executor events), ros_args after it.
        """
        entry = module[:-len('_node')] if module.endswith('_node') else module
        cmd = [sys.executable, '-m', 'dcmotor_observer.entry', entry, *args, '--ros-args',
               *ros_args]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True,
                                     env=dict(os.environ))
        self._seen: List[str] = []

    def wait_for_line(self, text: str, timeout: float) -> bool:
        """Read the output until a line contains text (kept for stop()); False on timeout."""
        import selectors
        sel = selectors.DefaultSelector()
        sel.register(self.proc.stdout, selectors.EVENT_READ)
        end = time.monotonic() + timeout
        while time.monotonic() < end and self.proc.poll() is None:
            if sel.select(timeout=0.1):
                line = self.proc.stdout.readline()
                self._seen.append(line)
                if text in line:
                    return True
        return False

    def stop(self) -> str:
        """Stop with SIGINT (as Ctrl-C does) and return everything it printed."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            out, _ = self.proc.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        return ''.join(self._seen) + out


def wait_for_service(client, executor, timeout=20.0) -> bool:
    """Spin until a service client sees its server."""
    return spin_until(executor, lambda: client.service_is_ready(), timeout)


def call(client, request, executor, timeout=20.0):
    """Call a service and spin until the answer comes; return it."""
    future = client.call_async(request)
    assert spin_until(executor, future.done, timeout), 'service call timed out'
    return future.result()


def driver(executor, topics) -> dict:
    """Return publishers {topic: publisher} of a test node, once each one is matched.

    topics maps a topic name to its message type; the node joins the executor.
    """
    node = Node('test_driver')
    executor.add_node(node)
    pubs = {t: node.create_publisher(cls, t, SENSOR_QOS) for t, cls in topics.items()}
    assert spin_until(executor, lambda: all(p.get_subscription_count() for p in
                                            pubs.values()), 20.0), 'no subscriber matched'
    return pubs


class Busy:
    """Processes that keep the CPU busy (a loaded machine), as a context manager."""

    def __init__(self, n: int = 2):
        """Start n busy processes."""
        self.procs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'])
                      for _ in range(n)]

    def __enter__(self):
        """Return the load."""
        return self

    def __exit__(self, *exc):
        """Stop the load."""
        for p in self.procs:
            p.kill()
            p.wait()


def big_endian_joint_state(ns: int, names, position, effort) -> bytes:
    """Return a sensor_msgs/JointState serialized as CDR big endian (no velocity)."""
    buf = bytearray(b'\x00\x00\x00\x00')  # CDR, big endian

    def pad(n):
        buf.extend(b'\x00' * (-(len(buf) - 4) % n))

    def u32(v):
        pad(4)
        buf.extend(struct.pack('>I', v))

    def string(text):
        u32(len(text) + 1)
        buf.extend(text.encode() + b'\x00')

    buf.extend(struct.pack('>iI', *divmod(ns, 1_000_000_000)))
    string('')
    u32(len(names))
    for n in names:
        string(n)
    for values in (position, [], effort):
        u32(len(values))
        if values:
            pad(8)
            buf.extend(struct.pack(f'>{len(values)}d', *values))
    return bytes(buf)
