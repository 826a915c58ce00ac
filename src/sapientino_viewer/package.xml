<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sapientino_viewer</name>
  <version>0.1.0</version>
  <description>Live Foxglove WebSocket viewer of the ROS graph (topics and derived channels).</description>
  <maintainer email="sapientino@example.com">Sapientino team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sapientino_contract</exec_depend>
  <exec_depend>automaton_monitor</exec_depend>
  <exec_depend>sapientino_bag</exec_depend>
  <!-- foxglove-sdk from pip (requirements.txt); there is no rosdep key for it -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
