<?xml version="1.0"?>
<!--
  KUKA LWR 4+ class 7-DoF arm with a 4-DoF Barrett BH8-style hand (11 DoF, as in the paper), for dlmioc_ros.
  Arm as in kuka_lwr4.urdf; extra key-point frames bh_f1_tip, bh_f2_tip, bh_f3_tip.

  Kinematics follow the published LWR 4+ geometry (shoulder height 0.3105 m from the base plate,
  0.40 m shoulder-elbow, 0.39 m elbow-wrist, 0.078 m wrist-flange; alternating z / y axes), joint
  limits from the LWR 4+ data sheet (A1, A3, A5, A7: +-170 deg; A2, A4, A6: +-120 deg), velocity
  limits 112.5 deg/s (A5: 180 deg/s) and rough link masses.  Collision geometry is primitive
  (cylinders and spheres); no meshes are needed.

  Key-point frames (links without geometry, attached by fixed joints) for costs, losses and
  obstacle constraints:
    lwr_shoulder, lwr_upper_arm_mid, lwr_elbow, lwr_forearm_mid, lwr_wrist,
    lwr_palm (end effector; its z axis points out of the palm), lwr_fingertip.
-->
<robot name="kuka_lwr4_barrett">
  <link name="world"/>
  <joint name="world_to_base" type="fixed">
    <parent link="world"/>
    <child link="lwr_base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="lwr_base_link">
    <inertial><origin xyz="0 0 0.055"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <collision><origin xyz="0 0 0.055"/><geometry><cylinder radius="0.07" length="0.11"/></geometry></collision>
  </link>

  <joint name="lwr_a1_joint" type="revolute">
    <parent link="lwr_base_link"/><child link="lwr_link_1"/>
    <origin xyz="0 0 0.11" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="176" velocity="1.9635"/>
  </joint>
  <link name="lwr_link_1">
    <inertial><origin xyz="0 -0.06 0.13"/><mass value="2.7"/>
      <inertia ixx="0.0135" ixy="0" ixz="0" iyy="0.0135" iyz="0" izz="0.009"/></inertial>
    <collision><origin xyz="0 0 0.10"/><geometry><cylinder radius="0.07" length="0.20"/></geometry></collision>
  </link>

  <joint name="lwr_a2_joint" type="revolute">
    <parent link="lwr_link_1"/><child link="lwr_link_2"/>
    <origin xyz="0 0 0.2005" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="176" velocity="1.9635"/>
  </joint>
  <link name="lwr_link_2">
    <inertial><origin xyz="0 0.06 0.07"/><mass value="2.7"/>
      <inertia ixx="0.0135" ixy="0" ixz="0" iyy="0.0135" iyz="0" izz="0.009"/></inertial>
    <collision><origin xyz="0 0 0.10"/><geometry><cylinder radius="0.07" length="0.20"/></geometry></collision>
  </link>

  <joint name="lwr_a3_joint" type="revolute">
    <parent link="lwr_link_2"/><child link="lwr_link_3"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="100" velocity="1.9635"/>
  </joint>
  <link name="lwr_link_3">
    <inertial><origin xyz="0 0.06 0.13"/><mass value="2.7"/>
      <inertia ixx="0.0135" ixy="0" ixz="0" iyy="0.0135" iyz="0" izz="0.009"/></inertial>
    <collision><origin xyz="0 0 0.10"/><geometry><cylinder radius="0.065" length="0.20"/></geometry></collision>
  </link>

  <joint name="lwr_a4_joint" type="revolute">
    <parent link="lwr_link_3"/><child link="lwr_link_4"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="100" velocity="1.9635"/>
  </joint>
  <link name="lwr_link_4">
    <inertial><origin xyz="0 -0.06 0.07"/><mass value="2.7"/>
      <inertia ixx="0.0135" ixy="0" ixz="0" iyy="0.0135" iyz="0" izz="0.009"/></inertial>
    <collision><origin xyz="0 0 0.095"/><geometry><cylinder radius="0.065" length="0.19"/></geometry></collision>
  </link>

  <joint name="lwr_a5_joint" type="revolute">
    <parent link="lwr_link_4"/><child link="lwr_link_5"/>
    <origin xyz="0 0 0.20" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="100" velocity="3.1416"/>
  </joint>
  <link name="lwr_link_5">
    <inertial><origin xyz="0 0 0.12"/><mass value="1.7"/>
      <inertia ixx="0.008" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.005"/></inertial>
    <collision><origin xyz="0 0 0.095"/><geometry><cylinder radius="0.06" length="0.19"/></geometry></collision>
  </link>

  <joint name="lwr_a6_joint" type="revolute">
    <parent link="lwr_link_5"/><child link="lwr_link_6"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="38" velocity="1.9635"/>
  </joint>
  <link name="lwr_link_6">
    <inertial><origin xyz="0 0 0.0"/><mass value="1.6"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.004"/></inertial>
    <collision><geometry><sphere radius="0.065"/></geometry></collision>
  </link>

  <joint name="lwr_a7_joint" type="revolute">
    <parent link="lwr_link_6"/><child link="lwr_link_7"/>
    <origin xyz="0 0 0.078" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="38" velocity="1.9635"/>
  </joint>
  <link name="lwr_link_7">
    <inertial><origin xyz="0 0 0.0"/><mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0005"/></inertial>
    <collision><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.04" length="0.02"/></geometry></collision>
  </link>

  <!-- Barrett BH8-style hand with 4 DoF: spread of finger 1 and the flexion of fingers 1-3
       (each finger: proximal link 0.07 m, distal link 0.058 m bent by a fixed 0.8 rad). -->
  <joint name="lwr_hand_mount" type="fixed">
    <parent link="lwr_link_7"/><child link="lwr_hand"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="lwr_hand">
    <inertial><origin xyz="0 0 0.045"/><mass value="1.0"/>
      <inertia ixx="0.0015" ixy="0" ixz="0" iyy="0.0015" iyz="0" izz="0.0015"/></inertial>
    <collision><origin xyz="0 0 0.045"/><geometry><cylinder radius="0.045" length="0.09"/></geometry></collision>
  </link>
  <joint name="bh_spread_joint" type="revolute">
    <parent link="lwr_hand"/><child link="bh_f1_knuckle"/>
    <origin xyz="0.025 0 0.09" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="3.1416" effort="5" velocity="2.0"/>
  </joint>
  <link name="bh_f1_knuckle">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
  </link>
  <joint name="bh_f1_flex_joint" type="revolute">
    <parent link="bh_f1_knuckle"/><child link="bh_f1_proximal"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="2.44" effort="5" velocity="2.0"/>
  </joint>
  <link name="bh_f1_proximal">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.1"/>
      <inertia ixx="4e-5" ixy="0" ixz="0" iyy="4e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><origin xyz="0 0 0.035"/><geometry><cylinder radius="0.01" length="0.07"/></geometry></collision>
  </link>
  <joint name="bh_f1_distal_fixed" type="fixed">
    <parent link="bh_f1_proximal"/><child link="bh_f1_distal"/>
    <origin xyz="0 0 0.07" rpy="0 0.8 0"/>
  </joint>
  <link name="bh_f1_distal">
    <inertial><origin xyz="0 0 0.029"/><mass value="0.05"/>
      <inertia ixx="1.5e-5" ixy="0" ixz="0" iyy="1.5e-5" iyz="0" izz="5e-6"/></inertial>
    <collision><origin xyz="0 0 0.029"/><geometry><cylinder radius="0.009" length="0.058"/></geometry></collision>
  </link>
  <joint name="bh_f1_tip_kp" type="fixed">
    <parent link="bh_f1_distal"/><child link="bh_f1_tip"/><origin xyz="0 0 0.058"/>
  </joint>
  <link name="bh_f1_tip"/>
  <joint name="bh_f2_flex_joint" type="revolute">
    <parent link="lwr_hand"/><child link="bh_f2_proximal"/>
    <origin xyz="-0.0125 0.0217 0.09" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="2.44" effort="5" velocity="2.0"/>
  </joint>
  <link name="bh_f2_proximal">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.1"/>
      <inertia ixx="4e-5" ixy="0" ixz="0" iyy="4e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><origin xyz="0 0 0.035"/><geometry><cylinder radius="0.01" length="0.07"/></geometry></collision>
  </link>
  <joint name="bh_f2_distal_fixed" type="fixed">
    <parent link="bh_f2_proximal"/><child link="bh_f2_distal"/>
    <origin xyz="0 0 0.07" rpy="0 0.8 0"/>
  </joint>
  <link name="bh_f2_distal">
    <inertial><origin xyz="0 0 0.029"/><mass value="0.05"/>
      <inertia ixx="1.5e-5" ixy="0" ixz="0" iyy="1.5e-5" iyz="0" izz="5e-6"/></inertial>
    <collision><origin xyz="0 0 0.029"/><geometry><cylinder radius="0.009" length="0.058"/></geometry></collision>
  </link>
  <joint name="bh_f2_tip_kp" type="fixed">
    <parent link="bh_f2_distal"/><child link="bh_f2_tip"/><origin xyz="0 0 0.058"/>
  </joint>
  <link name="bh_f2_tip"/>
  <joint name="bh_f3_flex_joint" type="revolute">
    <parent link="lwr_hand"/><child link="bh_f3_proximal"/>
    <origin xyz="-0.0125 -0.0217 0.09" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="2.44" effort="5" velocity="2.0"/>
  </joint>
  <link name="bh_f3_proximal">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.1"/>
      <inertia ixx="4e-5" ixy="0" ixz="0" iyy="4e-5" iyz="0" izz="1e-5"/></inertial>
    <collision><origin xyz="0 0 0.035"/><geometry><cylinder radius="0.01" length="0.07"/></geometry></collision>
  </link>
  <joint name="bh_f3_distal_fixed" type="fixed">
    <parent link="bh_f3_proximal"/><child link="bh_f3_distal"/>
    <origin xyz="0 0 0.07" rpy="0 0.8 0"/>
  </joint>
  <link name="bh_f3_distal">
    <inertial><origin xyz="0 0 0.029"/><mass value="0.05"/>
      <inertia ixx="1.5e-5" ixy="0" ixz="0" iyy="1.5e-5" iyz="0" izz="5e-6"/></inertial>
    <collision><origin xyz="0 0 0.029"/><geometry><cylinder radius="0.009" length="0.058"/></geometry></collision>
  </link>
  <joint name="bh_f3_tip_kp" type="fixed">
    <parent link="bh_f3_distal"/><child link="bh_f3_tip"/><origin xyz="0 0 0.058"/>
  </joint>
  <link name="bh_f3_tip"/>
  <!-- Key-point frames. -->
  <joint name="lwr_shoulder_kp" type="fixed">
    <parent link="lwr_link_1"/><child link="lwr_shoulder"/><origin xyz="0 0 0.2005"/>
  </joint>
  <link name="lwr_shoulder"/>
  <joint name="lwr_upper_arm_mid_kp" type="fixed">
    <parent link="lwr_link_2"/><child link="lwr_upper_arm_mid"/><origin xyz="0 0 0.20"/>
  </joint>
  <link name="lwr_upper_arm_mid"/>
  <joint name="lwr_elbow_kp" type="fixed">
    <parent link="lwr_link_3"/><child link="lwr_elbow"/><origin xyz="0 0 0.20"/>
  </joint>
  <link name="lwr_elbow"/>
  <joint name="lwr_forearm_mid_kp" type="fixed">
    <parent link="lwr_link_4"/><child link="lwr_forearm_mid"/><origin xyz="0 0 0.20"/>
  </joint>
  <link name="lwr_forearm_mid"/>
  <joint name="lwr_wrist_kp" type="fixed">
    <parent link="lwr_link_5"/><child link="lwr_wrist"/><origin xyz="0 0 0.19"/>
  </joint>
  <link name="lwr_wrist"/>
  <joint name="lwr_palm_kp" type="fixed">
    <parent link="lwr_hand"/><child link="lwr_palm"/><origin xyz="0 0 0.09"/>
  </joint>
  <link name="lwr_palm"/>
  <joint name="lwr_fingertip_kp" type="fixed">
    <parent link="lwr_hand"/><child link="lwr_fingertip"/><origin xyz="0 0 0.19"/>
  </joint>
  <link name="lwr_fingertip"/>
</robot>
