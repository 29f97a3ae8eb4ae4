<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dcmotor_observer</name>
  <version>0.2.0</version>
  <description>
    Contraction-certified output-injection velocity observers for DC motors (armature
    controlled, series, field controlled sensorless; with or without a voltage signal):
    an observer node, a motor simulator node, identification of a motor and its noise
    from a recorded bag, noise-aware certified tuning, a residual monitor that reports a
    wrong model, and MCAP bag replay.
  </description>
  <maintainer email="dev@dcmotor-observer.local">dcmotor_observer developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- Python (rosdep keys of ros/rosdistro; mcap-ros2-support is a pip key, and brings
       mcap, zstandard and lz4 with it) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-flake8</test_depend>
  <test_depend>python3-flake8-quotes</test_depend>
  <test_depend>python3-flake8-import-order</test_depend>
  <test_depend>pydocstyle</test_depend>
  <test_depend>python3-filterpy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
