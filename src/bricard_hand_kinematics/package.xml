<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>bricard_hand_kinematics</name>
  <version>0.1.0</version>
  <description>Kinematics of the Bricard hand's palm (triple-symmetric Bricard linkage): forward and inverse solution, Jacobian, stiffness, transmission indices, palm cable transmission, the kinematics node and analysis figures.</description>
  <maintainer email="maintainers@bricard-hand.org">Bricard hand maintainers</maintainer>
  <license>Apache-2.0</license>
  <url type="repository">https://github.com/bricard-hand/bricard_hand</url>

  <exec_depend>bricard_hand_msgs_py</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <test_depend>python3-scipy</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
