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

"""The observer alone, on a robot: one node that estimates every joint of a parameter file.

    ros2 launch dcmotor_observer observer.launch.py config:=<file> \
        [joint_states:=/joint_states] [namespace:=] [executor:=events|single]

For a robot whose ros2_control joint_state_broadcaster publishes /joint_states with the
current in effort: config:=diff_drive.yaml (a two-wheel base) or six_joint_arm.yaml (a
six-joint arm) as examples (a shipped config by name), or the path of the file
``identify`` wrote from a recording of the robot.
The estimate goes to <namespace>/estimate (a JointState with every joint), the status of
each joint to /diagnostics.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from dcmotor_observer.paths import config_file


def _stop_if_failed(event, context):
    # a node that ends with a non-zero status makes ros2 launch exit 1 (also with this
    # file included in a larger launch: the whole launch stops). Without this, launch
    # logs "process has died" and exits 0. Launch exits non-zero only for an exception,
    # whose message it logs without the traceback; the node's [FATAL] line says why.
    if event.returncode != 0:
        when = ' while the launch was stopping' if context.is_shutdown else ''
        raise RuntimeError(f'{event.process_name} exited with status {event.returncode}'
                           f'{when}: the launch stops')


def _observer(context):
    # a shipped config by name (diff_drive.yaml) or a path; anything else stops the launch
    # with the reason, instead of launch_ros's warning and a node on default parameters
    config = config_file(LaunchConfiguration('config').perform(context))
    return [Node(package='dcmotor_observer', executable='observer', name='observer',
                 namespace=LaunchConfiguration('namespace'), parameters=[config],
                 remappings=[('joint_states', LaunchConfiguration('joint_states'))],
                 arguments=['--executor', LaunchConfiguration('executor')], output='screen',
                 on_exit=_stop_if_failed)]


def generate_launch_description():
    """Start the observer with a parameter file, its input remapped."""
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value='diff_drive.yaml',
                              description='parameter file (io.joint_names: the joints): a '
                                          'path, or the name of a shipped config'),
        DeclareLaunchArgument('joint_states', default_value='/joint_states',
                              description='the JointState topic of the robot'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='namespace of the node and its outputs'),
        DeclareLaunchArgument('executor', default_value='events', choices=['events', 'single'],
                              description='rclpy executor: events (about 5x cheaper per '
                                          'message) or single'),
        OpaqueFunction(function=_observer),
    ])
