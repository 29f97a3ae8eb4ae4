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

"""Packaging: package.xml is the source of truth, and it declares what the code imports."""

import ast
import os
import re
import sys
import xml.etree.ElementTree as ET

from conftest import ROOT

# a top-level module the package imports -> the package.xml key that brings it
ROSDEP = {
    'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib', 'mcap': 'mcap-ros2-support',
    'mcap_ros2': 'mcap-ros2-support', 'zstandard': 'mcap-ros2-support',
    'lz4': 'mcap-ros2-support', 'rclpy': 'rclpy', 'std_msgs': 'std_msgs',
    'sensor_msgs': 'sensor_msgs', 'diagnostic_msgs': 'diagnostic_msgs',
    'std_srvs': 'std_srvs', 'rcl_interfaces': 'rcl_interfaces',
    'rosgraph_msgs': 'rosgraph_msgs', 'builtin_interfaces': 'builtin_interfaces',
    'ament_index_python': 'ament_index_python', 'launch': 'launch',
    'launch_ros': 'launch_ros', 'rosbags': 'python3-rosbags-pip',
}
PIP = {'numpy': 'numpy', 'scipy': 'scipy', 'yaml': 'pyyaml', 'matplotlib': 'matplotlib',
       'mcap': 'mcap', 'mcap_ros2': 'mcap-ros2-support', 'zstandard': 'zstandard',
       'lz4': 'lz4', 'rosbags': 'rosbags'}


def _imports(paths):
    found = set()
    for base in paths:
        for dirpath, _, files in os.walk(os.path.join(ROOT, base)):
            for f in files:
                if f.endswith('.py'):
                    tree = ast.parse(open(os.path.join(dirpath, f), encoding='utf-8').read())
                    for node in ast.walk(tree):
                        if isinstance(node, ast.Import):
                            found |= {a.name.split('.')[0] for a in node.names}
                        elif isinstance(node, ast.ImportFrom) and node.level == 0:
                            found.add(node.module.split('.')[0])
    return found - set(sys.stdlib_module_names) - {'dcmotor_observer'}


def _package_xml():
    root = ET.parse(os.path.join(ROOT, 'package.xml')).getroot()
    return root, {e.text for e in root if e.tag.endswith('depend')}


def test_every_module_imported_at_runtime_is_declared_in_package_xml_and_setup_py():
    imported = _imports(['dcmotor_observer', 'launch'])
    _, deps = _package_xml()
    missing = sorted(m for m in imported if ROSDEP.get(m) not in deps)
    assert not missing, f'imported but not in package.xml: {missing}'
    setup = open(os.path.join(ROOT, 'setup.py'), encoding='utf-8').read()
    requires = re.search(r'install_requires=\[(.*?)\]', setup, re.S).group(1)
    for m in imported:
        if m in PIP:
            assert f"'{PIP[m]}'" in requires, m


def test_every_declared_dependency_is_used():
    imported = _imports(['dcmotor_observer', 'launch'])
    root, _ = _package_xml()
    exec_deps = {e.text for e in root if e.tag == 'exec_depend'}
    used = {ROSDEP[m] for m in imported if m in ROSDEP}
    assert exec_deps <= used, f'declared but not imported: {sorted(exec_deps - used)}'


def test_the_version_is_written_once_in_package_xml():
    root, _ = _package_xml()
    assert re.fullmatch(r'\d+\.\d+\.\d+', root.findtext('version'))
    for path in ('setup.py', 'dcmotor_observer/__init__.py'):
        text = open(os.path.join(ROOT, path), encoding='utf-8').read()
        assert root.findtext('version') not in text, path


def test_every_python_file_has_the_licence_header():
    for base in ('dcmotor_observer', 'test', 'benchmarks', 'launch', 'scripts'):
        for dirpath, _, files in os.walk(os.path.join(ROOT, base)):
            for f in files:
                if f.endswith('.py'):
                    head = open(os.path.join(dirpath, f), encoding='utf-8').read(400)
                    assert 'Licensed under the Apache License, Version 2.0' in head, f


def test_the_launch_files_start_installed_executables_with_shipped_configs():
    """launch is not on PyPI (the file was checked by hand with ros2 launch): here, what
    it names must exist: an entry point per executable, a config per default."""
    setup = open(os.path.join(ROOT, 'setup.py'), encoding='utf-8').read()
    scripts = set(re.findall(r"'(\w+) = dcmotor_observer", setup))
    for f in os.listdir(os.path.join(ROOT, 'launch')):
        tree = ast.parse(open(os.path.join(ROOT, 'launch', f), encoding='utf-8').read())
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)]
        executables = {k.value.value for c in calls for k in c.keywords
                       if k.arg == 'executable'}
        assert executables and executables <= scripts, (f, executables)
        configs = {s.value for s in ast.walk(tree) if isinstance(s, ast.Constant) and
                   isinstance(s.value, str) and s.value.endswith('.yaml')}
        for c in configs:
            assert os.path.exists(os.path.join(ROOT, 'config', c)), (f, c)
