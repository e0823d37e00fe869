<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>liom_env_node</name>
  <version>0.1.0</version>
  <description>Environments and opponent policies of LIOM on ROS 2, and the node that hosts them.</description>
  <maintainer email="maintainers@liom.invalid">LIOM on ROS 2 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>liom_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pettingzoo, gymnasium, mpe2 and lbforaging have no rosdep keys: they come pinned from PyPI
       through scripts/install.sh (requirements.lock). -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
