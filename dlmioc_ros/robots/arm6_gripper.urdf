<?xml version="1.0"?>
<!--
  A 6-DoF test arm with a two-finger parallel gripper, for dlmioc_ros's "any arm" tests and
  examples (robots/arm6_gripper.yaml).  It shares nothing with the bundled LWR: other link
  lengths, joint axes (z, y, y, z, y, z: an in-line shoulder-elbow-wrist), joint names and a base
  mounted off the world origin (0.25, -0.15, 0.05), turned 0.4 rad about z.  The fingers are
  prismatic; finger_right_joint mimics finger_left_joint.  The planner moves arm6_j1 .. arm6_j6
  (the chain to gripper_palm) and holds the fingers.

  Key-point frames (links without geometry, on fixed joints): arm6_shoulder, arm6_upper_arm_mid,
  arm6_elbow, arm6_forearm_mid, arm6_wrist, gripper_palm (end effector, z out of the palm),
  finger_left_tip, finger_right_tip.
-->
<robot name="arm6_gripper">
  <link name="world"/>
  <joint name="world_to_arm6" type="fixed">
    <parent link="world"/><child link="arm6_base_link"/>
    <origin xyz="0.25 -0.15 0.05" rpy="0 0 0.4"/>
  </joint>
  <link name="arm6_base_link">
    <collision><origin xyz="0 0 0.06"/><geometry><cylinder radius="0.08" length="0.12"/></geometry></collision>
  </link>

  <joint name="arm6_j1" type="revolute">
    <parent link="arm6_base_link"/><child link="arm6_link_1"/>
    <origin xyz="0 0 0.12"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="150" velocity="2.0"/>
  </joint>
  <link name="arm6_link_1"/>
  <joint name="arm6_j2" type="revolute">
    <parent link="arm6_link_1"/><child link="arm6_link_2"/>
    <origin xyz="0 0 0.14"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="150" velocity="2.0"/>
  </joint>
  <link name="arm6_link_2">
    <collision><origin xyz="0 0 0.21"/><geometry><cylinder radius="0.06" length="0.42"/></geometry></collision>
  </link>
  <joint name="arm6_j3" type="revolute">
    <parent link="arm6_link_2"/><child link="arm6_link_3"/>
    <origin xyz="0.03 0 0.42"/><axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="100" velocity="2.2"/>
  </joint>
  <link name="arm6_link_3"/>
  <joint name="arm6_j4" type="revolute">
    <parent link="arm6_link_3"/><child link="arm6_link_4"/>
    <origin xyz="0 0 0.18"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="60" velocity="2.6"/>
  </joint>
  <link name="arm6_link_4">
    <collision><origin xyz="0 0 0.1"/><geometry><cylinder radius="0.05" length="0.2"/></geometry></collision>
  </link>
  <joint name="arm6_j5" type="revolute">
    <parent link="arm6_link_4"/><child link="arm6_link_5"/>
    <origin xyz="0 0 0.20"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="30" velocity="3.0"/>
  </joint>
  <link name="arm6_link_5"/>
  <joint name="arm6_j6" type="revolute">
    <parent link="arm6_link_5"/><child link="arm6_link_6"/>
    <origin xyz="0 0 0.08"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="30" velocity="3.0"/>
  </joint>
  <link name="arm6_link_6"/>

  <!-- Two-finger parallel gripper. -->
  <joint name="gripper_mount" type="fixed">
    <parent link="arm6_link_6"/><child link="gripper_base"/><origin xyz="0 0 0.02"/>
  </joint>
  <link name="gripper_base">
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.05 0.12 0.06"/></geometry></collision>
  </link>
  <joint name="finger_left_joint" type="prismatic">
    <parent link="gripper_base"/><child link="finger_left"/>
    <origin xyz="0 0.01 0.06"/><axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.1"/>
  </joint>
  <link name="finger_left">
    <collision><origin xyz="0 0 0.025"/><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>
  <joint name="finger_right_joint" type="prismatic">
    <parent link="gripper_base"/><child link="finger_right"/>
    <origin xyz="0 -0.01 0.06"/><axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="20" velocity="0.1"/>
    <mimic joint="finger_left_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="finger_right">
    <collision><origin xyz="0 0 0.025"/><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>

  <!-- Key-point frames. -->
  <joint name="arm6_shoulder_kp" type="fixed">
    <parent link="arm6_link_2"/><child link="arm6_shoulder"/><origin xyz="0 0 0"/>
  </joint>
  <link name="arm6_shoulder"/>
  <joint name="arm6_upper_arm_mid_kp" type="fixed">
    <parent link="arm6_link_2"/><child link="arm6_upper_arm_mid"/><origin xyz="0 0 0.21"/>
  </joint>
  <link name="arm6_upper_arm_mid"/>
  <joint name="arm6_elbow_kp" type="fixed">
    <parent link="arm6_link_3"/><child link="arm6_elbow"/><origin xyz="0 0 0"/>
  </joint>
  <link name="arm6_elbow"/>
  <joint name="arm6_forearm_mid_kp" type="fixed">
    <parent link="arm6_link_4"/><child link="arm6_forearm_mid"/><origin xyz="0 0 0.1"/>
  </joint>
  <link name="arm6_forearm_mid"/>
  <joint name="arm6_wrist_kp" type="fixed">
    <parent link="arm6_link_5"/><child link="arm6_wrist"/><origin xyz="0 0 0"/>
  </joint>
  <link name="arm6_wrist"/>
  <joint name="gripper_palm_kp" type="fixed">
    <parent link="gripper_base"/><child link="gripper_palm"/><origin xyz="0 0 0.08"/>
  </joint>
  <link name="gripper_palm"/>
  <joint name="finger_left_tip_kp" type="fixed">
    <parent link="finger_left"/><child link="finger_left_tip"/><origin xyz="0 0 0.05"/>
  </joint>
  <link name="finger_left_tip"/>
  <joint name="finger_right_tip_kp" type="fixed">
    <parent link="finger_right"/><child link="finger_right_tip"/><origin xyz="0 0 0.05"/>
  </joint>
  <link name="finger_right_tip"/>
</robot>
