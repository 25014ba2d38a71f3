<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pcatmd_msgs_json</name>
  <version>0.1.0</version>
  <description>Versioned JSON payloads (experiment events, run metadata, evaluation results) carried in std_msgs/String for the PCA-ATMD experiments.</description>
  <maintainer email="pcatmd@example.org">pcatmd developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>std_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
