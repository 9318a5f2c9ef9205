"""Motion optimizer (ROS-free): context types, cost weights / θ encoding, AL + banded Gauss-Newton solver."""

from dlmioc_ros.planning.optimizer import MotionOptimizer, PlanResult, WarmStart
from dlmioc_ros.planning.options import PlannerOptions
from dlmioc_ros.planning.parameters import (
    DEFAULT_EXPOSED,
    TERM_NAMES,
    CostWeights,
    ParameterSpace,
    ParameterSpec,
    default_exposed,
    parameter_registry,
    theta_id,
)
from dlmioc_ros.planning.scene import (
    Cylinder,
    GraspObject,
    JointGoal,
    Obstacle,
    PlanningContext,
    PlanningError,
    PositionGoal,
    Sphere,
)

__all__ = [
    "theta_id",
    "DEFAULT_EXPOSED",
    "TERM_NAMES",
    "CostWeights",
    "Cylinder",
    "GraspObject",
    "JointGoal",
    "MotionOptimizer",
    "Obstacle",
    "ParameterSpace",
    "ParameterSpec",
    "PlanResult",
    "PlannerOptions",
    "PlanningContext",
    "PlanningError",
    "PositionGoal",
    "Sphere",
    "WarmStart",
    "default_exposed",
    "parameter_registry",
]
