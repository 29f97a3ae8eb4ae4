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

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from dcmotor_observer.paths import config_file


def _stop_if_failed(event, context):
    # a node that ends with a non-zero status stops the whole launch, and ros2 launch
    # exits 1. Without this, launch logs "process has died", keeps the other nodes
    # running and exits 0. Launch exits non-zero only for an exception, whose message it
    # logs without the traceback; the node's own [FATAL] line above says why it stopped.
    if event.returncode != 0:
        when = ' while the launch was stopping' if context.is_shutdown else ''
        raise RuntimeError(f'{event.process_name} exited with status {event.returncode}'
                           f'{when}: the launch stops')


def _nodes(context):
    # a shipped config by name or a path; anything else stops the launch with the reason
    config = config_file(LaunchConfiguration('config').perform(context))
    executor = ['--executor', LaunchConfiguration('executor')]
    return [Node(package='dcmotor_observer', executable='observer', name='observer',
                 parameters=[config], arguments=executor, output='screen',
                 on_exit=_stop_if_failed),
            Node(package='dcmotor_observer', executable='simulator', name='simulator',
                 parameters=[config], arguments=executor, output='screen',
                 on_exit=_stop_if_failed)]


def generate_launch_description():
    """Start the simulator and the observer with one parameter file."""
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value='ctms_pm_motor.yaml',
                              description='parameter file for both nodes: a path, or the '
                                          'name of a shipped config'),
        DeclareLaunchArgument('executor', default_value='events', choices=['events', 'single'],
                              description='rclpy executor of both nodes: events (about 5x '
                                          'cheaper per message) or single'),
        OpaqueFunction(function=_nodes),
    ])
