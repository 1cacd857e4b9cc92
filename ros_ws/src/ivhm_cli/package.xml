<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ivhm_cli</name>
  <version>0.1.0</version>
  <description>The ivhm command line: one module per command, the distributed flight, its results (summary, figures, HTML report) and Monte Carlo campaigns</description>
  <maintainer email="ivhm@example.org">IVHM maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ascent_model</exec_depend>
  <exec_depend>ascent_prognosis</exec_depend>
  <exec_depend>ascent_sim</exec_depend>
  <exec_depend>central_ivhm</exec_depend>
  <exec_depend>ivhm_bag</exec_depend>
  <exec_depend>ivhm_common</exec_depend>
  <exec_depend>ivhm_offline</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
