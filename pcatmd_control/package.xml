<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pcatmd_control</name>
  <version>0.1.0</version>
  <description>Phase-control absolute-acceleration-feedback ATMD (PCA-ATMD): building/ATMD/filter model, output-feedback gain design and the controller-side ROS 2 nodes (IIR filter, phase controller, reference-velocity predictor).</description>
  <maintainer email="pcatmd@example.org">pcatmd developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>pcatmd_msgs_json</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- Used when installed, with pip (no rosdep key in Jazzy; pinned in the repo's requirements.txt):
       pip: threadpoolctl -->
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
