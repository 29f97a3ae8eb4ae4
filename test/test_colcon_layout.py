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

"""The ros2 run / ros2 launch layout: colcon build, then run what it installed."""

import json
import os
import shutil
import signal
import subprocess
import sys

import pytest

from conftest import ROOT

colcon = shutil.which('colcon') or os.path.join(os.path.dirname(sys.executable), 'colcon')
pytestmark = pytest.mark.skipif(not os.path.exists(colcon), reason='colcon not installed')

EXECUTABLES = ('observer', 'simulator', 'player', 'demo', 'tune', 'analyze', 'simulate',
               'record', 'replay', 'identify')


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    """colcon build the package (a copy, as a fresh clone would be) into a workspace."""
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'dcmotor_observer'
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        '.git', 'build', 'install', 'log', '.venv', '*.egg-info', '__pycache__', 'out'))
    r = subprocess.run([colcon, 'build'], cwd=ws, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return ws / 'install' / 'dcmotor_observer'


def _env(install):
    env = dict(os.environ)
    site = next((install / 'lib').glob('python3*/site-packages'))
    env['PYTHONPATH'] = f'{site}{os.pathsep}' + env.get('PYTHONPATH', '')
    env['AMENT_PREFIX_PATH'] = str(install)
    return env


def test_install_tree_has_what_ros2_run_and_launch_look_for(install):
    for exe in EXECUTABLES:
        path = install / 'lib' / 'dcmotor_observer' / exe
        assert path.exists() and os.access(path, os.X_OK), exe
    assert (install / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'dcmotor_observer').exists()
    share = install / 'share' / 'dcmotor_observer'
    assert (share / 'package.xml').exists()
    assert (share / 'launch' / 'demo.launch.py').exists()
    shipped = sorted(p.name for p in (share / 'config').glob('*.yaml'))
    assert shipped == sorted(os.listdir(os.path.join(ROOT, 'config')))


def test_installed_tune_runs_with_the_installed_config(install):
    exe = install / 'lib' / 'dcmotor_observer' / 'tune'
    cfg = install / 'share' / 'dcmotor_observer' / 'config' / 'field_modelica.yaml'
    r = subprocess.run([str(exe), str(cfg), '--json'], capture_output=True, text=True,
                       env=_env(install), cwd='/', timeout=120)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)['motor'] == 'field'


def test_installed_observer_starts_and_stops_quietly(install):
    exe = install / 'lib' / 'dcmotor_observer' / 'observer'
    cfg = install / 'share' / 'dcmotor_observer' / 'config' / 'ctms_pm_motor.yaml'
    env = _env(install)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['ROS_DOMAIN_ID'] = str(1 + os.getpid() % 100)
    p = subprocess.Popen([str(exe), '--ros-args', '--params-file', str(cfg)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                         cwd='/')
    first = p.stdout.readline()  # the node's start-up line: it is running
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=20)
    assert p.returncode == 0, first + out
    assert 'armature observer' in first and 'Traceback' not in out
