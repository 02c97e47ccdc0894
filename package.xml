<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>dmsmd_ros</name>
  <version>0.1.0</version>
  <description>
    Distributed Bayesian estimation in sensor networks by consensus on marginal densities
    (DMSMD), with centralized, full-state, Gaussian BP and circular BP baselines: a ROS-free
    numerical core, one rclpy node per agent, a world node, a single-process driver, an MCAP
    recorder and reports.
  </description>
  <maintainer email="maintainers@users.noreply.dmsmdros.example">dmsmd_ros maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- recording and reports also need the Python packages mcap and zstandard (pip; README, "Recording and reports") -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
