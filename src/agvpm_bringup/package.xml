<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>agvpm_bringup</name>
  <version>0.1.0</version>
  <description>Motion-base controller, closed-loop monitor, maneuver publisher, launcher, recorder, player and tools for agvpm.</description>
  <maintainer email="maintainers@agvpm.dev">agvpm maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>agvpm_msgs</exec_depend>
  <exec_depend>agvpm_kinematics</exec_depend>
  <exec_depend>agvpm_dynamics</exec_depend>
  <exec_depend>agvpm_agv</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
