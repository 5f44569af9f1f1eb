<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>maryland_sim</name>
  <version>0.1.0</version>
  <description>Simulated rig of the 3-DOF Maryland parallel manipulator with PMDC motors: simulator, per-limb controllers (PID, FOPID, FOFP-FOPID, LLFC) swappable live, trajectory streamer, rosbag2 recorder, offline analysis and NSGA-II tuning.</description>
  <maintainer email="maintainers@maryland-rig.org">maryland maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>maryland_msgs</exec_depend>
  <!-- standard rosdep keys (rosdistro's python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- on PyPI only: the keys of this repository's rosdep.yaml (a custom rosdep source, README) -->
  <exec_depend>python3-numba-pip</exec_depend>
  <exec_depend>python3-pymoo-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-dask-distributed-pip</exec_depend>
  <exec_depend>python3-rerun-sdk-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pil</test_depend>
  <test_depend>python3-ruamel.yaml</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>
  <test_depend>python3-scikit-fuzzy-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
