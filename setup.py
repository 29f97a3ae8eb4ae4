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

"""ament_python package dcmotor_observer (also installable with pip into a venv).

package.xml is the source of truth for the name, version, description, maintainer and
licence (rosdep and colcon read it); this file reads them from there. rclpy and the
message packages come from ROS 2 (apt, or the PyPI wheels), not from install_requires.
"""

from glob import glob
import os
import xml.etree.ElementTree as ET

from setuptools import find_packages, setup

HERE = os.path.dirname(os.path.abspath(__file__))
_xml = ET.parse(os.path.join(HERE, 'package.xml')).getroot()
package_name = _xml.findtext('name')

setup(
    name=package_name,
    version=_xml.findtext('version'),
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'matplotlib', 'mcap',
                      'mcap-ros2-support', 'zstandard', 'lz4', 'rosbags'],
    zip_safe=True,
    maintainer=_xml.find('maintainer').text,
    maintainer_email=_xml.find('maintainer').get('email'),
    description=' '.join(_xml.findtext('description').split()),
    license=_xml.findtext('license'),
    extras_require={'test': ['pytest', 'hypothesis', 'flake8', 'flake8-quotes',
                             'flake8-import-order', 'pydocstyle', 'filterpy']},
    entry_points={
        'console_scripts': [
            'observer = dcmotor_observer.entry:observer',
            'simulator = dcmotor_observer.entry:simulator',
            'player = dcmotor_observer.entry:player',
            'demo = dcmotor_observer.entry:demo',
            'tune = dcmotor_observer.entry:tune',
            'analyze = dcmotor_observer.entry:analyze',
            'simulate = dcmotor_observer.entry:simulate',
            'replay = dcmotor_observer.entry:replay',
            'record = dcmotor_observer.entry:record',
            'identify = dcmotor_observer.entry:identify',
        ],
    },
)
