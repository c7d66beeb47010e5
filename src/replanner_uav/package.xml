<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>replanner_uav</name>
  <version>0.1.0</version>
  <description>REPlanner UAV: goal-conditioned Q-learning, contract wallet, market and the replanner CLI.</description>
  <maintainer email="replanner@example.org">REPlanner developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>replanner_world</exec_depend>
  <exec_depend>replanner_msgs_py</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
