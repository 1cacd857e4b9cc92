<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ivhm_offline</name>
  <version>0.1.0</version>
  <description>The offline pipeline: a flight through the ROS-free cores of every node in one process, the residual-noise calibration and the estimator-mode comparison; no ROS</description>
  <maintainer email="ivhm@example.org">IVHM maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ascent_model</exec_depend>
  <exec_depend>ascent_prognosis</exec_depend>
  <exec_depend>ascent_sim</exec_depend>
  <exec_depend>central_ivhm</exec_depend>
  <exec_depend>gimbal_hm</exec_depend>
  <exec_depend>gnc_hm</exec_depend>
  <exec_depend>ivhm_common</exec_depend>
  <exec_depend>propulsion_hm</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
