<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>agvpm_kinematics</name>
  <version>0.1.0</version>
  <description>Inverse and forward kinematics of the three-legged AGV-actuated platform (pure numpy).</description>
  <maintainer email="maintainers@agvpm.dev">agvpm maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- numba (PyPI) compiles the batched paths; optional: without it they run on numpy. -->
  <exec_depend>python3-numba</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
