<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>osf_bringup</name>
  <version>0.1.0</version>
  <description>How the osf-push graph starts: the graph runner and graph files, push_demo, closed-loop trials in the simulator.</description>
  <maintainer email="dev@osf-push.org">osf-push developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>osf_common</exec_depend>
  <exec_depend>osf_interfaces</exec_depend>
  <exec_depend>osf_planner</exec_depend>
  <exec_depend>osf_sim_bridge</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>osf_perception</exec_depend>
  <exec_depend>osf_viperx</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
