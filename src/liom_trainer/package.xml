<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>liom_trainer</name>
  <version>0.1.0</version>
  <description>Training side of LIOM on ROS 2: decoder, losses, learners, trainer node, recorder and the command line.</description>
  <maintainer email="maintainers@liom.invalid">LIOM on ROS 2 maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>liom_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>liom_env_node</exec_depend>
  <exec_depend>liom_agent_node</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
