<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>osf_perception</name>
  <version>0.1.0</version>
  <description>KiloOSF models, compositional rendering, light and pose estimation by CMA-ES, camera capture, masks and calibration.</description>
  <maintainer email="dev@osf-push.org">osf-push developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>osf_interfaces</exec_depend>
  <exec_depend>osf_common</exec_depend>
  <!-- Training data only (train_kiloosf generates its views in the simulator); no node imports it. -->
  <exec_depend>osf_sim_bridge</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <!-- pycolmap (COLMAP) has no rosdep key: it comes from requirements.txt (PyPI) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
