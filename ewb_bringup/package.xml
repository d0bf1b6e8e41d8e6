<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ewb_bringup</name>
  <version>0.2.0</version>
  <description>Orchestrator of EWB scenarios: ewb-bringup runs one or four corner modules as separate node processes, lockstep or realtime, and the lockstep clock authority.</description>
  <maintainer email="ewb-corner-module@example.com">EWB corner module team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ewb_msgs_py</exec_depend>
  <exec_depend>ewb_runtime</exec_depend>
  <exec_depend>ewb_plant</exec_depend>
  <exec_depend>ewb_controller</exec_depend>
  <exec_depend>ewb_vehicle</exec_depend>
  <exec_depend>ewb_sim</exec_depend>
  <exec_depend>ewb_recorder</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
