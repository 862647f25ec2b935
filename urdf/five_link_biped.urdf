<?xml version="1.0"?>
<!-- Planar five-link biped with point feet (Gu, Yao, Lee: "Optimization of Output Functions
     with Nonholonomic Virtual Constraints in Underactuated Bipedal Walking Control", Fig. 1, Table I).
     Chain: stance foot (root, pinned to the ground) - stance shin - stance thigh - torso - swing thigh - swing shin - swing foot.
     All five joints are revolute about the world y axis, so the robot moves in the x-z plane.
     Masses are point masses lumped at the link centres (zero rotational inertia):
     shins m1 = 3 kg, thighs m2 = 6 kg, torso mT = 10 kg; lengths l1 = l2 = lr = 0.4 m.
     Zero configuration: both legs straight and vertical, torso upright. Positive angles tilt a link forward (+x).
     Colours: stance leg red, swing leg blue (meshcat recolours by physical leg). -->
<robot name="five_link_biped">
  <material name="stance"><color rgba="0.85 0.25 0.15 1"/></material>
  <material name="swing"><color rgba="0.15 0.35 0.85 1"/></material>
  <material name="torso"><color rgba="0.3 0.3 0.3 1"/></material>
  <link name="stance_foot">
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.02"/></geometry><material name="stance"/></visual>
  </link>
  <link name="stance_shin">
    <inertial><origin xyz="0 0 0.2"/><mass value="3.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="stance"/></visual>
    <visual><origin xyz="0 0 0.2"/><geometry><sphere radius="0.037"/></geometry><material name="stance"/></visual>
  </link>
  <link name="stance_thigh">
    <inertial><origin xyz="0 0 0.2"/><mass value="6.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="stance"/></visual>
    <visual><origin xyz="0 0 0.2"/><geometry><sphere radius="0.049"/></geometry><material name="stance"/></visual>
  </link>
  <link name="torso">
    <inertial><origin xyz="0 0 0.2"/><mass value="10.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="torso"/></visual>
    <visual><origin xyz="0 0 0.2"/><geometry><sphere radius="0.065"/></geometry><material name="torso"/></visual>
  </link>
  <link name="swing_thigh">
    <inertial><origin xyz="0 0 -0.2"/><mass value="6.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="swing"/></visual>
    <visual><origin xyz="0 0 -0.2"/><geometry><sphere radius="0.049"/></geometry><material name="swing"/></visual>
  </link>
  <link name="swing_shin">
    <inertial><origin xyz="0 0 -0.2"/><mass value="3.0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="swing"/></visual>
    <visual><origin xyz="0 0 -0.2"/><geometry><sphere radius="0.037"/></geometry><material name="swing"/></visual>
  </link>
  <joint name="q0_stance_ankle" type="revolute">
    <parent link="stance_foot"/><child link="stance_shin"/>
    <origin xyz="0 0 0.0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="100"/>
  </joint>
  <joint name="q1_stance_knee" type="revolute">
    <parent link="stance_shin"/><child link="stance_thigh"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="100"/>
  </joint>
  <joint name="q2_stance_hip" type="revolute">
    <parent link="stance_thigh"/><child link="torso"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="100"/>
  </joint>
  <joint name="q3_swing_hip" type="revolute">
    <parent link="torso"/><child link="swing_thigh"/>
    <origin xyz="0 0 0.0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="100"/>
  </joint>
  <joint name="q4_swing_knee" type="revolute">
    <parent link="swing_thigh"/><child link="swing_shin"/>
    <origin xyz="0 0 -0.4" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.14159" upper="3.14159" effort="1000" velocity="100"/>
  </joint>
  <link name="torso_top"/>
  <joint name="torso_top_fixed" type="fixed"><parent link="torso"/><child link="torso_top"/><origin xyz="0 0 0.4"/></joint>
  <link name="swing_foot">
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.02"/></geometry><material name="swing"/></visual>
  </link>
  <joint name="swing_foot_fixed" type="fixed"><parent link="swing_shin"/><child link="swing_foot"/><origin xyz="0 0 -0.4"/></joint>
</robot>
