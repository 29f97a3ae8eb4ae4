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

"""Where the package's data (config/, launch/) is, installed or in a source checkout."""

import os
import sys

PACKAGE = 'dcmotor_observer'


def share_dir() -> str:
    """Return share/dcmotor_observer: the ament index, the Python prefix, or the checkout."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return get_package_share_directory(PACKAGE)
    except Exception:  # not in an ament index (plain venv), or ament_index not installed
        pass
    for base in (sys.prefix, os.path.dirname(os.path.dirname(os.path.abspath(__file__)))):
        for candidate in (os.path.join(base, 'share', PACKAGE), base):
            if os.path.isdir(os.path.join(candidate, 'config')):
                return candidate
    raise FileNotFoundError(f'{PACKAGE}: no share/{PACKAGE}/config found')


def config_file(name: str) -> str:
    """Return the path of a shipped config file (a path that exists is returned as is)."""
    if os.path.exists(name):
        return name
    path = os.path.join(share_dir(), 'config', name if name.endswith('.yaml') else
                        name + '.yaml')
    if not os.path.exists(path):
        raise ValueError(f'config: {name!r} is neither a file nor one of the shipped configs '
                         f'in {os.path.dirname(path)}')
    return path
