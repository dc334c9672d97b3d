<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fc_impedance</name>
  <version>0.2.0</version>
  <description>
    Force-sensorless impedance control for robot arms by target impedance
    modification, after Huang, Lee and Du: the impedance controller (Hogan's
    law, the force-cancel law and the adaptive law) for any serial arm from
    its URDF, a simulated arm and wall (fc_sim: closed form, Pinocchio or
    MuJoCo), trajectory, recorder and fault-injection nodes, and offline
    reproduction and reporting tools.
  </description>
  <maintainer email="maintainers@fc-impedance.invalid">fc_impedance maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosidl_parser</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- The models and engines: Pinocchio is a ROS package in Jazzy; MuJoCo comes from pip (rosdistro's key). -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>
  <!-- Numerics, parameter files, figures. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- Bags: rosbags has a rosdistro key; the keys for mcap, lz4, zstandard and example-robot-data (the Panda's URDF)
       are in rosdep/fc_impedance.yaml, which README.md says how to add to rosdep's sources. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-lz4-pip</exec_depend>
  <exec_depend>python3-zstandard-pip</exec_depend>
  <exec_depend>python3-example-robot-data-pip</exec_depend>
  <!-- fc-sweep: cases as Ray tasks, the table in Parquet (keys in rosdep/fc_impedance.yaml), its progress bar. -->
  <exec_depend>python3-ray-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>urdfdom_py</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
