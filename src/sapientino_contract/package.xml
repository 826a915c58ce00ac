<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sapientino_contract</name>
  <version>0.1.0</version>
  <description>What every Sapientino program shares: the grid map format, the robot dynamics (scalar and vectorised) and its ROS frames, the dfa/step and agent/q_values wire formats, and the start-up of a node.</description>
  <maintainer email="sapientino@example.com">Sapientino team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
