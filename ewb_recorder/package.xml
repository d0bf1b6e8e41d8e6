<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ewb_recorder</name>
  <version>0.2.0</version>
  <description>Recorder node writing rosbag2-layout MCAP bags of the EWB topics of every corner (continuous, or event-triggered snapshots), ewb-live (a Foxglove WebSocket live view), and ewb-bag (info, metrics, plot, export, repair).</description>
  <maintainer email="ewb-corner-module@example.com">EWB corner module team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ewb_msgs_py</exec_depend>
  <exec_depend>ewb_runtime</exec_depend>
  <exec_depend>ewb_sim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- ewb-live: the foxglove-sdk PyPI package. rosdep has no key for it; requirements.txt
       installs it (pinned, with constraints.txt). -->
  <test_depend>python3-websockets</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
