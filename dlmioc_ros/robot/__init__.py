"""Robot model: URDF or robot_description -> Pinocchio, key points, whole-trajectory kinematics."""

from dlmioc_ros.robot.model import (
    LWR_BARRETT_KEY_POINTS,
    LWR_DEFAULT_POSTURE,
    LWR_KEY_POINTS,
    ArmModel,
    KeyPoint,
    RobotModelError,
    TrajectoryKinematics,
    bundled_urdf_path,
    default_lwr_barrett_model,
    default_lwr_model,
)

__all__ = [
    "LWR_BARRETT_KEY_POINTS",
    "LWR_DEFAULT_POSTURE",
    "LWR_KEY_POINTS",
    "ArmModel",
    "KeyPoint",
    "RobotModelError",
    "TrajectoryKinematics",
    "bundled_urdf_path",
    "default_lwr_barrett_model",
    "default_lwr_model",
]
