# A 6-DoF arm with a two-finger gripper (robots/arm6_gripper.urdf), as a robot file:
#   planner --ros-args --params-file arm6_gripper.yaml
#   train_from_bags BAGS --robot arm6_gripper.yaml
# The planner moves arm6_j1 .. arm6_j6 (the chain to gripper_palm); the fingers are held: at
# their latest joint-state value where there is one, else at held_positions, else mid-range;
# finger_right_joint mimics finger_left_joint.
/**:
  ros__parameters:
    urdf_path: package://dlmioc_ros/robots/arm6_gripper.urdf
    end_effector: gripper_palm
    planned_joints: []
    held_joints: [finger_left_joint]
    held_positions: [0.02]
    key_points: [arm6_upper_arm_mid, arm6_elbow, arm6_forearm_mid, arm6_wrist, gripper_palm, finger_left_tip]
    key_point_radii: [0.065, 0.065, 0.055, 0.055, 0.05, 0.02]
    default_posture: [0.0, 0.4, 1.2, 0.0, 0.9, 0.0]
