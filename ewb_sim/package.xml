<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ewb_sim</name>
  <version>0.2.0</version>
  <description>Offline simulator of the EWB corner module (no ROS): scenario runner, metrics, trace assembly from recorded topics, reproduction of the paper's tables and figures, tuning.</description>
  <maintainer email="ewb-corner-module@example.com">EWB corner module team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ewb_plant</exec_depend>
  <exec_depend>ewb_controller</exec_depend>
  <exec_depend>ewb_vehicle</exec_depend>
  <exec_depend>ewb_msgs_py</exec_depend>
  <exec_depend>ewb_runtime</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- ewb-sim sweep also needs dask, distributed and pyarrow: there is no rosdep key for
       them, so none is declared here; requirements.txt installs them (pinned) into the venv. -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
