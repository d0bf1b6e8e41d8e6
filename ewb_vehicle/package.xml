<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ewb_vehicle</name>
  <version>0.2.0</version>
  <description>A mid-size car braked by four EWB corner modules: longitudinal chassis with pitch load transfer, wheel and tyre dynamics (Burckhardt, Pacejka), wheel-speed sensors, brake-force distribution, rule-based and slip-control ABS, and the straight-line stop metrics (stopping distance, MFDD, adhesion utilisation, wheel lock); the vehicle node (the car and its four corner plants in one process) and the ABS node on ROS 2.</description>
  <maintainer email="ewb-corner-module@example.com">EWB corner module team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ewb_msgs_py</exec_depend>
  <exec_depend>ewb_runtime</exec_depend>
  <exec_depend>ewb_plant</exec_depend>
  <exec_depend>ewb_controller</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
