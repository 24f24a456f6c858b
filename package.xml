<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rcm_control</name>
  <version>0.1.0</version>
  <description>Stable tracking-in-the-loop control of the dVRK Patient Side Manipulator under erroneous joint readings: kinematics, controllers, lumped-error tracker, simulator, benchmark and ROS 2 nodes.</description>
  <maintainer email="rcm-control@example.org">rcm_control maintainers</maintainer>
  <license>MIT</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <!-- The CRTK arm state messages; outside a colcon workspace that has them,
       rcm_control/interfaces/crtk_msgs is built into the venv (make venv). -->
  <exec_depend>crtk_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- No rosdep keys are verified for these; they are installed from PyPI (setup.py). -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
