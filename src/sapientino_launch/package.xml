<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>sapientino_launch</name>
  <version>0.1.0</version>
  <description>Process launcher for the Sapientino graph (what ros2 launch would do) and the train entry point used by run.sh.</description>
  <maintainer email="sapientino@example.com">Sapientino team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>sapientino_train</exec_depend>
  <exec_depend>sapientino_contract</exec_depend>
  <exec_depend>sapientino_sim</exec_depend>
  <exec_depend>automaton_monitor</exec_depend>
  <exec_depend>crm_agent</exec_depend>
  <exec_depend>sapientino_bag</exec_depend>
  <exec_depend>sapientino_viewer</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
