<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fc_impedance</name>
  <version>0.1.0</version>
  <description>
    Force-sensorless impedance control for robot arms by target impedance
    modification, after Huang, Lee and Du. Includes a simulated arm
    (fc_sim), the impedance controller, trajectory and recorder nodes, and
    offline reproduction and reporting tools.
  </description>
  <maintainer email="maintainers@fc-impedance.invalid">fc_impedance maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- fc-sweep's progress bar -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- rosbags and mcap (recorder, bag reader) and urdf_parser_py (tests) have no rosdep keys on every platform:
       they come from pip, pinned in requirements.txt. So do ray and pyarrow (fc-sweep: tasks, the Parquet table):
       rosdistro's rosdep/python.yaml has no key for either, not even a pip one. -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>urdfdom_py</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
