<?xml version="1.0"?>
<!--
  KUKA LWR 4+ (7 DOF), simplified, written for reldist_ros.

  Sources of the numbers
  * Kinematics: KUKA LWR 4+ specification; R. Bischoff et al., "The KUKA-DLR Lightweight
    Robot arm - a new reference platform for robotics research and manufacturing",
    ISR/ROBOTIK 2010. Base to shoulder (A2 axis) 0.3105 m, shoulder to elbow (A2 to A4)
    0.4 m, elbow to wrist (A4 to A6) 0.39 m, wrist to flange (A6 to flange) 0.078 m.
    Axes alternate z / y: A1 z, A2 y, A3 z, A4 -y, A5 z, A6 y, A7 z. The zero configuration
    is the arm straight up along the world z axis.
  * Position limits (specification): A1, A3, A5, A7 +-170 deg; A2, A4, A6 +-120 deg.
  * Velocity limits (LWR 4+ data sheet): 110, 110, 128, 128, 204, 184, 184 deg/s.
  * Torque limits (data sheet): 176, 176, 100, 100, 100, 38, 38 Nm.
  * Masses: plausible values summing to about 16 kg (the arm's specified weight); the
    inertias are those of solid cylinders of the link size. They are NOT identified values.

  The geometry is simplified: cylinders of radius 0.06 m along the arm (0.05 m at the wrist,
  0.04 m flange disc), spheres of radius 0.06 m at the A2, A4 and A6 joints, a 0.11 m base
  cylinder. The same primitives are used for visual and collision. Joint frame origins:
  A1 at z = 0.11, A2 at 0.3105, A3 at 0.5105, A4 at 0.7105, A5 at 0.9055, A6 at 1.1005,
  A7 (lwr_link_7 frame = flange frame) at 1.1785 in the zero configuration.

  Tool: a laser pen (link lwr_pen, cylinder radius 0.015 m, length 0.15 m along the flange
  z axis) fixed on the flange, and the frame lwr_pen_tip at its tip (0.15 m from the flange).
  The base is mounted at the world origin (fixed link "world").
-->
<robot name="lwr">
  <material name="lwr_orange"><color rgba="1.0 0.45 0.0 1.0"/></material>
  <material name="lwr_grey"><color rgba="0.6 0.6 0.6 1.0"/></material>
  <material name="lwr_red"><color rgba="0.8 0.05 0.05 1.0"/></material>

  <!-- Fixed world root; the base is mounted at the world origin. -->
  <link name="world"/>
  <joint name="lwr_base_joint" type="fixed">
    <parent link="world"/>
    <child link="lwr_link_0"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="lwr_link_0">
    <inertial>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <mass value="2.4"/>
      <inertia ixx="0.004580" ixy="0" ixz="0" iyy="0.004580" iyz="0" izz="0.004320"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
      <material name="lwr_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
    </collision>
  </link>

  <joint name="lwr_joint_1" type="revolute">
    <parent link="lwr_link_0"/>
    <child link="lwr_link_1"/>
    <origin xyz="0 0 0.11" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" velocity="1.919862" effort="176"/>
    <!-- +-170 deg, 110 deg/s, 176 Nm -->
  </joint>
  <link name="lwr_link_1">
    <inertial>
      <origin xyz="0 0 0.10025" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.011475" ixy="0" ixz="0" iyy="0.011475" iyz="0" izz="0.004860"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.10025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2005"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.2005" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.10025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2005"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.2005" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>

  <joint name="lwr_joint_2" type="revolute">
    <parent link="lwr_link_1"/>
    <child link="lwr_link_2"/>
    <origin xyz="0 0 0.2005" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="1.919862" effort="176"/>
    <!-- +-120 deg, 110 deg/s, 176 Nm -->
  </joint>
  <link name="lwr_link_2">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.011430" ixy="0" ixz="0" iyy="0.011430" iyz="0" izz="0.004860"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
  </link>

  <joint name="lwr_joint_3" type="revolute">
    <parent link="lwr_link_2"/>
    <child link="lwr_link_3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" velocity="2.234021" effort="100"/>
    <!-- +-170 deg, 128 deg/s, 100 Nm -->
  </joint>
  <link name="lwr_link_3">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.3"/>
      <inertia ixx="0.009737" ixy="0" ixz="0" iyy="0.009737" iyz="0" izz="0.004140"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>

  <joint name="lwr_joint_4" type="revolute">
    <parent link="lwr_link_3"/>
    <child link="lwr_link_4"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="2.234021" effort="100"/>
    <!-- +-120 deg, 128 deg/s, 100 Nm -->
  </joint>
  <link name="lwr_link_4">
    <inertial>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <mass value="2.3"/>
      <inertia ixx="0.009358" ixy="0" ixz="0" iyy="0.009358" iyz="0" izz="0.004140"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.195"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.195"/></geometry>
    </collision>
  </link>

  <joint name="lwr_joint_5" type="revolute">
    <parent link="lwr_link_4"/>
    <child link="lwr_link_5"/>
    <origin xyz="0 0 0.195" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" velocity="3.560472" effort="100"/>
    <!-- +-170 deg, 204 deg/s, 100 Nm -->
  </joint>
  <link name="lwr_link_5">
    <inertial>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <mass value="1.9"/>
      <inertia ixx="0.007731" ixy="0" ixz="0" iyy="0.007731" iyz="0" izz="0.003420"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.195"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.195" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0975" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.195"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.195" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>

  <joint name="lwr_joint_6" type="revolute">
    <parent link="lwr_link_5"/>
    <child link="lwr_link_6"/>
    <origin xyz="0 0 0.195" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.094395" upper="2.094395" velocity="3.211406" effort="38"/>
    <!-- +-120 deg, 184 deg/s, 38 Nm -->
  </joint>
  <link name="lwr_link_6">
    <inertial>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.001110" ixy="0" ixz="0" iyy="0.001110" iyz="0" izz="0.001500"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
      <material name="lwr_orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
    </collision>
  </link>

  <joint name="lwr_joint_7" type="revolute">
    <parent link="lwr_link_6"/>
    <child link="lwr_link_7"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967060" upper="2.967060" velocity="3.211406" effort="38"/>
    <!-- +-170 deg, 184 deg/s, 38 Nm -->
  </joint>
  <link name="lwr_link_7">
    <inertial>
      <origin xyz="0 0 -0.009" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.000128" ixy="0" ixz="0" iyy="0.000128" iyz="0" izz="0.000240"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.009" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.018"/></geometry>
      <material name="lwr_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.009" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.018"/></geometry>
    </collision>
  </link>

  <!-- Laser pen on the flange (lwr_link_7 frame = flange frame), along the flange z axis. -->
  <joint name="lwr_pen_joint" type="fixed">
    <parent link="lwr_link_7"/>
    <child link="lwr_pen"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="lwr_pen">
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.000193" ixy="0" ixz="0" iyy="0.000193" iyz="0" izz="0.000011"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.15"/></geometry>
      <material name="lwr_red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.15"/></geometry>
    </collision>
  </link>
  <!-- Pen tip frame, 0.15 m from the flange; no geometry. -->
  <joint name="lwr_pen_tip_joint" type="fixed">
    <parent link="lwr_pen"/>
    <child link="lwr_pen_tip"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
  </joint>
  <link name="lwr_pen_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-7" ixy="0" ixz="0" iyy="1e-7" iyz="0" izz="1e-7"/>
    </inertial>
  </link>
</robot>
