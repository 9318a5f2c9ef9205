# The bundled KUKA LWR 4+ as a robot file: what every node reads with
#   --ros-args --params-file kuka_lwr4.yaml
# and train_from_bags / plan_demo / dlmioc_session / benchmarks/plan_speed.py with --robot.
# These are the defaults of the model parameters; copy this file for your own arm
# (README "Your robot").
/**:
  ros__parameters:
    urdf_path: package://dlmioc_ros/robots/kuka_lwr4.urdf
    end_effector: lwr_palm
    # empty: the movable joints from the root to end_effector (here lwr_a1_joint .. lwr_a7_joint)
    planned_joints: []
    key_points: [lwr_upper_arm_mid, lwr_elbow, lwr_forearm_mid, lwr_wrist, lwr_palm, lwr_fingertip]
    key_point_radii: [0.07, 0.07, 0.065, 0.065, 0.05, 0.04]
    default_posture: [0.0, -0.5, 0.0, 1.2, 0.0, -0.6, 0.0]
