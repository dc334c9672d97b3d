<?xml version="1.0"?>
<!--
  The two-link planar arm of Huang, Lee & Du, section 5, and its wall.

  Paper values: m1 = m2 = 0.5 kg, l1 = l2 = 0.75 m, lc1 = lc2 = 0.375 m, I1 = I2 = 0.0234 kg m^2 (about the centre
  of mass, about the joint axis); wall x = 0.95 m. fc_impedance.core.urdf_model.arm_parameters_from_urdf reads this
  file back into ArmParameters, and test/test_urdf.py checks it against the paper's model with urdf_parser_py.

  Plane of motion. The paper's arm moves in the vertical x-y plane with gravity along -y; in ROS, gravity is along
  -z of `world`. The fixed joint world -> base_link is a rotation of +90 deg about world x (rpy = pi/2 0 0), so that
                 paper x  = base_link x = world x      (horizontal, towards the wall)
                 paper y  = base_link y = world z      (up, against gravity)
                 paper z  = base_link z = world -y     (the joint axes: out of the paper's plane)
  A point (x, y) of the paper is the world point (x, 0, y). Both joints turn about their local +z (world -y), so a
  positive q1 turns link 1 from paper x towards paper y (world x towards world z), as in the paper. The links
  lie along their local +x axis; q = 0 is the arm stretched along paper x.

  Inertia: the paper's I = 0.0234 kg m^2 is that of a thin rod, m l^2 / 12. izz (about the joint axis direction,
  through the centre of mass) is the paper's I; iyy = izz is the rod's other transverse axis and ixx (about the rod's
  own axis) is small. The planar model uses izz only; ixx and iyy are there so that the tensor is physically valid
  (positive, triangle inequality) for simulators that check it.

  Limits: effort 1000 N m, the controller's default effort_limits (the paper's start-up transient peaks at
  about 510 N m), velocity 10 rad/s (the simulator's default max_joint_speed), q in [-pi, pi].
-->
<robot name="two_link_arm">
  <material name="arm_grey">
    <color rgba="0.6 0.6 0.65 1.0"/>
  </material>
  <material name="arm_orange">
    <color rgba="0.95 0.5 0.1 1.0"/>
  </material>
  <material name="wall_blue">
    <color rgba="0.3 0.45 0.8 0.6"/>
  </material>

  <link name="world"/>

  <!-- The paper's frame: origin at joint 1, x towards the wall, y up. -->
  <link name="base_link">
    <visual>
      <geometry>
        <cylinder radius="0.04" length="0.08"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <geometry>
        <cylinder radius="0.04" length="0.08"/>
      </geometry>
    </collision>
  </link>

  <joint name="world_to_base_link" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <!-- +90 deg about world x: paper x = world x, paper y = world z, joint axes (paper z) = world -y -->
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.375 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="0.0234" iyz="0" izz="0.0234"/>
    </inertial>
    <visual>
      <!-- cylinder axis (local z) turned onto the link's x axis -->
      <origin xyz="0.375 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.02" length="0.75"/>
      </geometry>
      <material name="arm_orange"/>
    </visual>
    <collision>
      <origin xyz="0.375 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.02" length="0.75"/>
      </geometry>
    </collision>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1000.0" velocity="10.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.375 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="0.0234" iyz="0" izz="0.0234"/>
    </inertial>
    <visual>
      <origin xyz="0.375 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.02" length="0.75"/>
      </geometry>
      <material name="arm_grey"/>
    </visual>
    <collision>
      <origin xyz="0.375 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.02" length="0.75"/>
      </geometry>
    </collision>
  </link>

  <!-- at the tip of link 1: l1 = 0.75 m along link 1's x -->
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.75 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1000.0" velocity="10.0"/>
  </joint>

  <!-- The end effector: the tip of link 2, l2 = 0.75 m along link 2's x. Massless. -->
  <link name="tool0"/>

  <joint name="link2_to_tool0" type="fixed">
    <parent link="link2"/>
    <child link="tool0"/>
    <origin xyz="0.75 0 0" rpy="0 0 0"/>
  </joint>

  <!-- The wall: the plane paper x = 0.95 m (stiffness 5e4 N/m in the simulator, not in URDF). The wall frame has the
       world's axes and its origin on the contact surface at paper (0.95, 1.0), world (0.95, 0, 1.0); the box is
       2 cm thick behind the surface and spans paper y 0.7 .. 1.3 m (the reference circle spans 0.8 .. 1.2 m). -->
  <link name="wall">
    <visual>
      <origin xyz="0.01 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 0.3 0.6"/>
      </geometry>
      <material name="wall_blue"/>
    </visual>
    <collision>
      <origin xyz="0.01 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.02 0.3 0.6"/>
      </geometry>
    </collision>
  </link>

  <joint name="world_to_wall" type="fixed">
    <parent link="world"/>
    <child link="wall"/>
    <origin xyz="0.95 0 1.0" rpy="0 0 0"/>
  </joint>
</robot>
