"""ament_python package dcmotor_observer (also installable with pip into a venv)."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'dcmotor_observer'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'config'), glob('config/*.yaml')),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
    ],
    # rclpy and the message packages come from ROS 2 (apt, or the PyPI wheels), not pip.
    install_requires=['setuptools', 'numpy', 'scipy', 'pyyaml', 'matplotlib', 'mcap',
                      'mcap-ros2-support', 'zstandard', 'lz4'],
    zip_safe=True,
    maintainer='dcmotor_observer developers',
    maintainer_email='dev@dcmotor-observer.local',
    description='Contraction-tuned output-injection velocity observers for DC motors',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'hypothesis', 'rosbags', 'flake8', 'flake8-quotes',
                             'pydocstyle', 'control', 'filterpy']},
    entry_points={
        'console_scripts': [
            'observer = dcmotor_observer.nodes.observer_node:main',
            'simulator = dcmotor_observer.nodes.simulator_node:main',
            'player = dcmotor_observer.nodes.player_node:main',
            'demo = dcmotor_observer.nodes.demo:main',
            'tune = dcmotor_observer.cli:tune_main',
            'analyze = dcmotor_observer.cli:analyze_main',
            'simulate = dcmotor_observer.cli:simulate_main',
            'replay = dcmotor_observer.cli:replay_main',
            'record = dcmotor_observer.cli:record_main',
            'identify = dcmotor_observer.cli:identify_main',
        ],
    },
)
