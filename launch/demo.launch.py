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

"""ros2 launch dcmotor_observer demo.launch.py [config:=<file>] [executor:=events|single]."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Start the simulator and the observer with one parameter file."""
    default = os.path.join(get_package_share_directory('dcmotor_observer'), 'config',
                           'ctms_pm_motor.yaml')
    config = LaunchConfiguration('config')
    executor = ['--executor', LaunchConfiguration('executor')]
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=default,
                              description='parameter file for both nodes'),
        DeclareLaunchArgument('executor', default_value='events',
                              description='rclpy executor of both nodes: events (about 5x '
                                          'cheaper per message) or single'),
        Node(package='dcmotor_observer', executable='observer', name='observer',
             parameters=[config], arguments=executor, output='screen'),
        Node(package='dcmotor_observer', executable='simulator', name='simulator',
             parameters=[config], arguments=executor, output='screen'),
    ])
