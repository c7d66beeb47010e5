<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>replanner_msgs_py</name>
  <version>0.1.0</version>
  <description>REPlanner market messages: typed dataclasses with a strict JSON codec.</description>
  <maintainer email="replanner@example.org">REPlanner developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>std_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
