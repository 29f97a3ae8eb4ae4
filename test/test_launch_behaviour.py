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

"""What the launch files do when a node fails: the whole launch stops, ros2 launch exits 1.

Before, a node that could not start (bad parameters: it logs the reason and exits 1)
was reported by launch as "process has died", the other node kept running, and
``ros2 launch`` exited 0. launch and launch_ros are not on PyPI, so CI runs each launch
file against stand-ins of the few launch classes it uses and calls the exit handler its
nodes get. Jazzy's LaunchService returns 1 exactly when an action or an event handler
raises, and logs the exception's message without the traceback ("Caught exception in
launch (see debug for traceback): ..."): the handler raising is what makes the exit
status 1. Where the real ``ros2`` and this package's install are found (a colcon
workspace sourced), a test runs ``ros2 launch`` itself.

And how a node process stops (:func:`dcmotor_observer.nodes.runner.teardown`): the node
is gone before the context shuts down, and a stop that hangs (in Fast DDS: twice in 202
demo launches stopped with Ctrl-C, until launch's SIGKILL 15 s later) ends the process
with status 1 instead.
"""

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import types

import pytest

from conftest import ROOT

LAUNCH_DIR = os.path.join(ROOT, 'launch')
LAUNCH_FILES = sorted(f for f in os.listdir(LAUNCH_DIR) if f.endswith('.launch.py'))


class _Recorded:
    """A stand-in of a launch class: keeps what it was made with."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context.launch_configurations[self.name]


class _Context:
    def __init__(self, configurations, is_shutdown=False):
        self.launch_configurations = dict(configurations)
        self.is_shutdown = is_shutdown


class _Exited:
    """What launch's ProcessExited event carries that a handler may read."""

    def __init__(self, process_name, returncode):
        self.process_name, self.returncode = process_name, returncode


def _stand_ins(monkeypatch):
    kinds = {'launch': {'LaunchDescription': type('LaunchDescription', (_Recorded,), {})},
             'launch.actions': {n: type(n, (_Recorded,), {}) for n in
                                ('DeclareLaunchArgument', 'OpaqueFunction')},
             'launch.substitutions': {'LaunchConfiguration': _LaunchConfiguration},
             'launch_ros': {},
             'launch_ros.actions': {'Node': type('Node', (_Recorded,), {})}}
    for name, attributes in kinds.items():
        module = types.ModuleType(name)
        module.__dict__.update(attributes)
        monkeypatch.setitem(sys.modules, name, module)


def _nodes(monkeypatch, filename):
    """Return the Node stand-ins the launch file makes with its default arguments."""
    _stand_ins(monkeypatch)
    spec = importlib.util.spec_from_file_location(filename.replace('.', '_'),
                                                  os.path.join(LAUNCH_DIR, filename))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    entities = module.generate_launch_description().args[0]
    defaults = {e.args[0]: e.kwargs['default_value'] for e in entities
                if type(e).__name__ == 'DeclareLaunchArgument'}
    opaque = [e for e in entities if type(e).__name__ == 'OpaqueFunction']
    nodes = [n for o in opaque for n in o.kwargs['function'](_Context(defaults))]
    assert nodes and all(type(n).__name__ == 'Node' for n in nodes), filename
    return nodes


@pytest.mark.parametrize('filename', LAUNCH_FILES)
def test_a_node_that_fails_stops_the_launch_with_exit_status_1(monkeypatch, filename):
    for node in _nodes(monkeypatch, filename):
        on_exit = node.kwargs.get('on_exit')
        assert callable(on_exit), (filename, node.kwargs['executable'])
        name = f'{node.kwargs["executable"]}-1'
        with pytest.raises(Exception) as failed:
            on_exit(_Exited(name, 1), _Context({}))
        assert name in str(failed.value) and 'status 1' in str(failed.value)
        assert 'Traceback' not in str(failed.value)


@pytest.mark.parametrize('filename', LAUNCH_FILES)
def test_a_node_that_dies_while_the_launch_stops_is_reported_too(monkeypatch, filename):
    """Killed at the end (SIGKILL after launch's SIGINT and SIGTERM went unanswered), or
    dead of a Ctrl-C it did not handle: not a clean stop, so not exit status 0."""
    for node in _nodes(monkeypatch, filename):
        for status in (-2, -9):
            with pytest.raises(Exception) as failed:
                node.kwargs['on_exit'](_Exited('observer-1', status),
                                       _Context({}, is_shutdown=True))
            assert f'status {status}' in str(failed.value)


@pytest.mark.parametrize('filename', LAUNCH_FILES)
def test_a_node_that_ends_cleanly_changes_nothing(monkeypatch, filename):
    for node in _nodes(monkeypatch, filename):
        for shutting_down in (False, True):
            assert not node.kwargs['on_exit'](_Exited('observer-1', 0),
                                              _Context({}, shutting_down))


def _installed():
    if shutil.which('ros2') is None:
        return False
    try:
        from ament_index_python.packages import get_package_prefix
        import launch_ros  # noqa: F401
        get_package_prefix('dcmotor_observer')
    except Exception:
        return False
    return True


@pytest.mark.skipif(not _installed(), reason='needs ros2 launch and this package installed')
@pytest.mark.parametrize('filename', LAUNCH_FILES)
def test_ros2_launch_with_a_node_that_cannot_start_exits_1(tmp_path, filename):
    """The real thing: observer.tuning is refused, the observer exits 1, the launch too."""
    config = tmp_path / 'bad.yaml'
    text = open(os.path.join(ROOT, 'config', 'ctms_pm_motor.yaml'), encoding='utf-8').read()
    assert 'tuning: paper' in text
    config.write_text(text.replace('tuning: paper', 'tuning: bogus'))
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    # a group of its own: a launch that does not end (the simulator running on, as before
    # the fix) is stopped with its nodes, as Ctrl-C in a terminal would
    p = subprocess.Popen(['ros2', 'launch', os.path.join(LAUNCH_DIR, filename),
                          f'config:={config}'], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    try:
        out, _ = p.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGINT)
        try:
            out, _ = p.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            out, _ = p.communicate()
        pytest.fail('the launch did not end by itself:\n' + out)
    assert p.returncode == 1, out
    assert "observer.tuning: 'bogus' must be one of" in out, out
    assert 'observer-1 exited with status 1' in out, out
    assert 'Traceback' not in out, out


# a node with a publisher that stops itself; a second node of the same context counts the
# publishers of its topic at the moment the context is shut down
_ORDER = '''
import sys
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float64
from dcmotor_observer.nodes import runner

class Probe(Node):
    def __init__(self, stop):
        super().__init__('probe_node')
        self.create_publisher(Float64, 'probe_topic', 10)
        self.watcher = Node('probe_watcher')
        self.ticks = 0
        self.create_timer(0.01, lambda: self.tick(stop))

    def tick(self, stop):
        self.ticks += 1
        if self.ticks == 5:
            stop.set('done')

made = []
shutdown = rclpy.try_shutdown

def counted(*args, **kwargs):
    print('publishers at shutdown:', made[0].watcher.count_publishers('/probe_topic'))
    return shutdown(*args, **kwargs)

rclpy.try_shutdown = counted
sys.exit(runner.run(lambda stop: made.append(Probe(stop)) or made[0],
                    ['probe', '--executor', sys.argv[1]]))
'''

# a node whose destruction blocks in C code that holds the GIL, as Fast DDS did
_STUCK = '''
import ctypes
import sys
from rclpy.node import Node
from dcmotor_observer.nodes import runner

class Stuck(Node):
    def __init__(self, stop):
        super().__init__('stuck_node')
        stop.set('done')

    def destroy_node(self):
        ctypes.PyDLL(None).sleep(600)

sys.exit(runner.run(Stuck, ['stuck', '--executor', sys.argv[1]]))
'''


def _python(script, *args, timeout):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    p = subprocess.Popen([sys.executable, '-c', script, *args], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
        pytest.fail(f'the process did not end:\n{out}{err}')
    return p.returncode, out, err


@pytest.mark.ros
@pytest.mark.parametrize('executor', ['events', 'single'])
def test_the_node_is_destroyed_before_the_context_shuts_down(ros, executor):
    """The EventsExecutor held the node's entities until it was collected after run()."""
    rc, out, err = _python(_ORDER, executor, timeout=60)
    assert rc == 0 and 'Traceback' not in err, out + err
    assert 'publishers at shutdown: 0' in out, out + err


@pytest.mark.ros
@pytest.mark.parametrize('executor', ['events', 'single'])
def test_a_stop_that_hangs_ends_the_process_with_status_1(ros, executor):
    from dcmotor_observer.nodes.runner import TEARDOWN_TIMEOUT
    rc, out, err = _python(_STUCK, executor, timeout=TEARDOWN_TIMEOUT + 60)
    assert rc == 1, out + err
    assert 'in destroy_node' in err and 'in teardown' in err, err  # where it hung
