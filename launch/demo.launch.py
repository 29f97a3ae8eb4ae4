"""ros2 launch dcmotor_observer demo.launch.py [config:=<file>]: simulator + observer."""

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
    return LaunchDescription([
        DeclareLaunchArgument('config', default_value=default,
                              description='parameter file for both nodes'),
        Node(package='dcmotor_observer', executable='observer', name='observer',
             parameters=[config], output='screen'),
        Node(package='dcmotor_observer', executable='simulator', name='simulator',
             parameters=[config], output='screen'),
    ])
