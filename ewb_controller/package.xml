<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ewb_controller</name>
  <version>0.2.0</version>
  <description>Encoder-only adaptive sliding-mode control of the electronic wedge brake with pad friction estimation, the paper's reference laws, reference shaping and demand profiles; the controller and demand nodes.</description>
  <maintainer email="ewb-corner-module@example.com">EWB corner module team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ewb_plant</exec_depend>
  <exec_depend>ewb_msgs_py</exec_depend>
  <exec_depend>ewb_runtime</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
