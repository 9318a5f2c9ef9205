"""Pure conversions between ROS messages and dlmioc_ros core types; no node, no ``rclpy.init``.

Readers take messages by field name (duck typing), so one function serves an rclpy subscription's
message and a rosbags-deserialized one.  Builders take a :class:`MessageTypes` namespace —
:func:`rclpy_types` for publishing, :func:`rosbags_types` for writing bags — and fill every field.
Joint arrays are always mapped by joint name, never by position.  Every problem with an input
raises :class:`AdapterError` (a ``ValueError``) naming the field, the shape and the joints.

Modules: ``types`` (namespaces), ``stamps`` (Time/Duration/Header), ``joints`` (JointState,
JointTrajectory), ``geometry`` (Path, PointStamped, PoseStamped goal, MarkerArray obstacles),
``params`` (θ as Float64MultiArray), ``diagnostics`` (DiagnosticArray), ``requests`` (the evaluation wire
protocol: tuner → planner requests and their results, both as labelled Float64MultiArray), ``demos``
(demo JointTrajectory / Path / PointStamped → learning demos with their context, demo keys), ``errors``
(``AdapterError`` and the demo-bag errors ``BagError``, ``CorruptBagError``, ``BagMessageError``).

``demos`` needs ``dlmioc_ros.learning`` (cma, matplotlib): its names are exported lazily, so
``import msg_adapters`` stays light until one of them is used.
"""

from typing import Any as _Any

from msg_adapters.diagnostics import LEVELS, DiagnosticReading, diagnostic_status, diagnostics
from msg_adapters.errors import (
    MAX_JOINTS,
    MAX_MARKERS,
    MAX_PARAMETERS,
    MAX_POINTS,
    MAX_VALUES,
    AdapterError,
    BagError,
    BagMessageError,
    CorruptBagError,
)
from msg_adapters.geometry import (
    GRASP_OBJECT_NS,
    SPHERE_SCALE_TOLERANCE,
    SceneContents,
    grasp_object_marker,
    marker_array_obstacles,
    marker_array_scene,
    matrix_to_quaternion,
    obstacles_to_marker_array,
    path_points,
    point_stamped_array,
    point_to_point_stamped,
    points_to_path,
    pose_goal,
    position_goal_to_pose_stamped,
    quaternion_to_matrix,
    scene_to_marker_array,
)
from msg_adapters.joints import (
    check_joint_limits,
    joint_state_positions,
    joint_trajectory_arrays,
    positions_to_joint_state,
    trajectory_to_joint_trajectory,
)
from msg_adapters.params import multiarray_theta, multiarray_timing, theta_message, theta_to_multiarray
from msg_adapters.requests import (
    PlanRequest,
    RecordError,
    RemotePlanResult,
    check_request_key,
    decode_plan_request,
    decode_plan_requests,
    decode_plan_result,
    decode_plan_results,
    encode_plan_request,
    encode_plan_requests,
    encode_plan_result,
    encode_plan_results,
    peek_request_key,
    serialize_plan_requests,
    serialize_plan_results,
)
from msg_adapters.stamps import (
    duration_to_seconds,
    make_header,
    make_time,
    seconds_to_duration,
    seconds_to_time,
    time_to_seconds,
)
from msg_adapters.types import MessageTypes, rclpy_types, rosbags_types

__all__ = [
    "AdapterError",
    "BagError",
    "BagMessageError",
    "CorruptBagError",
    "DiagnosticReading",
    "GRASP_OBJECT_NS",
    "LEVELS",
    "MAX_JOINTS",
    "MAX_MARKERS",
    "MAX_PARAMETERS",
    "MAX_POINTS",
    "MAX_VALUES",
    "MessageTypes",
    "PlanRequest",
    "RecordError",
    "RemotePlanResult",
    "SPHERE_SCALE_TOLERANCE",
    "SceneContents",
    "check_joint_limits",
    "demo_key",
    "check_request_key",
    "decode_plan_request",
    "decode_plan_requests",
    "decode_plan_result",
    "decode_plan_results",
    "diagnostic_status",
    "diagnostics",
    "duration_to_seconds",
    "encode_plan_request",
    "encode_plan_requests",
    "encode_plan_result",
    "encode_plan_results",
    "grasp_demo",
    "grasp_object_marker",
    "joint_state_positions",
    "joint_trajectory_demo",
    "joint_trajectory_arrays",
    "make_header",
    "make_time",
    "marker_array_obstacles",
    "marker_array_scene",
    "matrix_to_quaternion",
    "multiarray_theta",
    "multiarray_timing",
    "obstacles_to_marker_array",
    "path_points",
    "peek_request_key",
    "point_stamped_array",
    "point_to_point_stamped",
    "points_to_path",
    "pose_goal",
    "position_goal_to_pose_stamped",
    "positions_to_joint_state",
    "quaternion_to_matrix",
    "rclpy_types",
    "rosbags_types",
    "scene_to_marker_array",
    "seconds_to_duration",
    "serialize_plan_requests",
    "serialize_plan_results",
    "seconds_to_time",
    "sketch_demo",
    "theta_message",
    "theta_to_multiarray",
    "time_to_seconds",
    "trajectory_to_joint_trajectory",
]

# Lazily imported (PEP 562): msg_adapters.demos pulls in dlmioc_ros.learning.
_LAZY = {
    "demo_key": "msg_adapters.demos",
    "grasp_demo": "msg_adapters.demos",
    "joint_trajectory_demo": "msg_adapters.demos",
    "sketch_demo": "msg_adapters.demos",
}


def __getattr__(name: str) -> _Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'msg_adapters' has no attribute {name!r}")
