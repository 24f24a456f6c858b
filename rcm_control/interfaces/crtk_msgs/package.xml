<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>crtk_msgs</name>
  <version>1.0.0</version>
  <description>The CRTK messages the dVRK console uses (OperatingState, StringStamped), defined as in the CRTK specification (collaborative-robotics/crtk_msgs): same package, message and field names, so the type hashes match.</description>
  <maintainer email="rcm-control@example.org">rcm_control maintainers</maintainer>
  <license>MIT</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
