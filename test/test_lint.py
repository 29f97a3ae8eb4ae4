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

"""ament's code style: flake8 (max line 99, single quotes) and pep257 docstrings."""

import os
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

PATHS = ['dcmotor_observer', 'test', 'setup.py', 'launch', 'benchmarks']


def _tool(name):
    exe = shutil.which(name) or os.path.join(os.path.dirname(sys.executable), name)
    if not os.path.exists(exe):
        pytest.skip(f'{name} not installed')
    return exe


def test_flake8():
    paths = [p for p in PATHS if os.path.exists(os.path.join(ROOT, p))]
    r = subprocess.run([_tool('flake8'), *paths], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_pep257():
    r = subprocess.run([_tool('pydocstyle'), '--match=(?!test_|conftest|ros_helpers).*\\.py',
                        'dcmotor_observer', 'setup.py'], cwd=ROOT, capture_output=True,
                       text=True)
    assert r.returncode == 0, r.stdout + r.stderr
