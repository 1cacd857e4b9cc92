<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gnc_hm</name>
  <version>0.2.0</version>
  <description>GN&amp;C (flight dynamics) health monitor: predicted accelerations, residuals and fault signatures</description>
  <maintainer email="ivhm@example.org">IVHM maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ascent_model</exec_depend>
  <exec_depend>ivhm_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
