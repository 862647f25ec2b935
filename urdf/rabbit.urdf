<?xml version="1.0"?>
<!-- RABBIT, the planar five-link biped with point feet of the French ROBEA project
     (Chevallereau, Abba, Aoustin, Plestan, Westervelt, Canudas-de-Wit, Grizzle: "RABBIT: a testbed for
     advanced control theory", IEEE Control Systems Magazine 23(5), 2003; Westervelt, Grizzle, Chevallereau,
     Choi, Morris: "Feedback Control of Dynamic Bipedal Robot Locomotion", CRC Press 2007).
     Same topology, joint, link and frame names as five_link_biped.urdf:
     stance foot (root, pinned to the ground) - stance tibia - stance femur - torso - swing femur - swing tibia - swing foot,
     all five joints revolute about the world y axis (motion in the x-z plane).
     Published parameters:
       torso  m = 12 kg,  l = 0.625 m, COM 0.24 m above the hip,  I = 1.33 kg m^2 about its COM;
       femur  m = 6.8 kg, l = 0.4 m,   COM 0.11 m below the hip,  I = 0.47 kg m^2;
       tibia  m = 3.2 kg, l = 0.4 m,   COM 0.24 m below the knee, I = 0.20 kg m^2.
     Link frames: the stance links start at their lower joint (foot -> knee -> hip), so the stance tibia's COM
     is 0.16 m and the stance femur's 0.29 m above the link origin; the swing links start at their upper joint
     (hip -> knee -> foot), so the swing femur's COM is at -0.11 m and the swing tibia's at -0.24 m.
     Only iyy acts in the plane; ixx is set equal to it and izz to 0 (a slender link along z), which keeps
     the tensor physically valid. The motors' reflected inertia (armature, 0.83 kg m^2 per actuated joint)
     is not in the URDF: biped_oc.robots ships it as an option of Biped ("rabbit" / "rabbit-no-armature").
     Zero configuration: both legs straight and vertical, torso upright. Positive angles tilt a link forward (+x).
     Colours: stance leg red, swing leg blue (meshcat recolours by physical leg). -->
<robot name="rabbit">
  <material name="stance"><color rgba="0.85 0.25 0.15 1"/></material>
  <material name="swing"><color rgba="0.15 0.35 0.85 1"/></material>
  <material name="torso"><color rgba="0.3 0.3 0.3 1"/></material>
  <link name="stance_foot">
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.02"/></geometry><material name="stance"/></visual>
  </link>
  <link name="stance_shin">
    <inertial><origin xyz="0 0 0.16"/><mass value="3.2"/><inertia ixx="0.20" ixy="0" ixz="0" iyy="0.20" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="stance"/></visual>
    <visual><origin xyz="0 0 0.16"/><geometry><sphere radius="0.04"/></geometry><material name="stance"/></visual>
  </link>
  <link name="stance_thigh">
    <inertial><origin xyz="0 0 0.29"/><mass value="6.8"/><inertia ixx="0.47" ixy="0" ixz="0" iyy="0.47" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="stance"/></visual>
    <visual><origin xyz="0 0 0.29"/><geometry><sphere radius="0.051"/></geometry><material name="stance"/></visual>
  </link>
  <link name="torso">
    <inertial><origin xyz="0 0 0.24"/><mass value="12.0"/><inertia ixx="1.33" ixy="0" ixz="0" iyy="1.33" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.3125"/><geometry><cylinder radius="0.02" length="0.625"/></geometry><material name="torso"/></visual>
    <visual><origin xyz="0 0 0.24"/><geometry><sphere radius="0.062"/></geometry><material name="torso"/></visual>
  </link>
  <link name="swing_thigh">
    <inertial><origin xyz="0 0 -0.11"/><mass value="6.8"/><inertia ixx="0.47" ixy="0" ixz="0" iyy="0.47" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="swing"/></visual>
    <visual><origin xyz="0 0 -0.11"/><geometry><sphere radius="0.051"/></geometry><material name="swing"/></visual>
  </link>
  <link name="swing_shin">
    <inertial><origin xyz="0 0 -0.24"/><mass value="3.2"/><inertia ixx="0.20" ixy="0" ixz="0" iyy="0.20" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 -0.2"/><geometry><cylinder radius="0.02" length="0.4"/></geometry><material name="swing"/></visual>
    <visual><origin xyz="0 0 -0.24"/><geometry><sphere radius="0.04"/></geometry><material name="swing"/></visual>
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
  <joint name="torso_top_fixed" type="fixed"><parent link="torso"/><child link="torso_top"/><origin xyz="0 0 0.625"/></joint>
  <link name="swing_foot">
    <visual><origin xyz="0 0 0"/><geometry><sphere radius="0.02"/></geometry><material name="swing"/></visual>
  </link>
  <joint name="swing_foot_fixed" type="fixed"><parent link="swing_shin"/><child link="swing_foot"/><origin xyz="0 0 -0.4"/></joint>
</robot>
