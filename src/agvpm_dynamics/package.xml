<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>agvpm_dynamics</name>
  <version>0.1.0</version>
  <description>Inverse dynamics of the three-legged AGV-actuated platform: leg forces and required friction (pure numpy).</description>
  <maintainer email="maintainers@agvpm.dev">agvpm maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>agvpm_kinematics</exec_depend>
  <exec_depend>agvpm_agv</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <!-- MuJoCo (PyPI: mujoco) is the independent simulator of test_mujoco.py only. -->
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
