"""Demonstration messages → ``dlmioc_ros.learning`` demos, with their planning context γ.

The contract (docs/ROS_INTERFACES.md, "Demo identity"): a demo ``JointTrajectory``'s
``header.stamp`` is the time its first sample was recorded and its key is
``"<sec>.<nanosec:09d>"`` of that stamp (``"<bag name>/<sec>.<nanosec:09d>"`` for bag replays).
Its context: q_start = its first point, goal = a ``PositionGoal`` at the end-effector position of
its last point, obstacles = the scene it was recorded in (``marker_array_obstacles(scene)``).

Sketches (``nav_msgs/Path``) and grasp points (``geometry_msgs/PointStamped``) carry no start
configuration; the caller supplies ``q_start`` (e.g. the latest joint state).

Bad messages raise :class:`AdapterError`; demos the learning core rejects (outside the joint
limits, too few points) raise its ``LearningError``.  Both are ``ValueError``\\ s.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from dlmioc_ros.learning.demos import DEFAULT_LIMIT_TOLERANCE, GraspPointDemo, JointTrajectoryDemo, SketchDemo
from dlmioc_ros.learning.plausibility import DEFAULT_VELOCITY_MARGIN, check_plausible
from dlmioc_ros.planning.scene import GraspObject, Obstacle, PlanningContext, PositionGoal
from dlmioc_ros.robot import ArmModel
from msg_adapters.errors import AdapterError, _check_finite, _float_vector, _get
from msg_adapters.geometry import path_points, point_stamped_array
from msg_adapters.joints import joint_trajectory_arrays
from msg_adapters.stamps import _sec_nanosec

__all__ = ["demo_key", "grasp_demo", "joint_trajectory_demo", "sketch_demo"]


def demo_key(msg: Any, *, bag: str | None = None) -> str:
    """``"<sec>.<nanosec:09d>"`` of ``msg.header.stamp``, prefixed ``"<bag>/"`` if ``bag`` is given."""
    stamp = _get(_get(msg, "header", type(msg).__name__), "stamp", "header")
    sec, nanosec = _sec_nanosec(stamp, "header.stamp")
    if sec < 0:
        raise AdapterError(f"header.stamp.sec must be >= 0 for a demo key, got {sec}")
    key = f"{sec}.{nanosec:09d}"
    return f"{bag}/{key}" if bag else key


def _obstacles(obstacles: Sequence[Obstacle]) -> tuple[Obstacle, ...]:
    try:
        return tuple(obstacles)
    except TypeError as err:
        raise AdapterError(
            f"obstacles must be a sequence of Sphere/Cylinder, got {type(obstacles).__name__}"
        ) from err


def _q_start(q_start: Any, model: ArmModel, tolerance: float) -> np.ndarray:
    q = _float_vector(q_start, "q_start")
    if q.shape != (model.n_joints,):
        raise AdapterError(
            f"q_start has shape {q.shape}, the model has {model.n_joints} joints {list(model.joint_names)}"
        )
    _check_finite(q, "q_start", labels=list(model.joint_names))
    outside = (q < model.lower - tolerance) | (q > model.upper + tolerance)
    if np.any(outside):
        names = [model.joint_names[i] for i in np.flatnonzero(outside)]
        raise AdapterError(f"q_start leaves the joint limits (tolerance {tolerance} rad) for joints {names}")
    return q


def joint_trajectory_demo(
    msg: Any,
    model: ArmModel,
    *,
    obstacles: Sequence[Obstacle] = (),
    label: str = "",
    limit_tolerance: float = DEFAULT_LIMIT_TOLERANCE,
    velocity_margin: float | None = DEFAULT_VELOCITY_MARGIN,
) -> JointTrajectoryDemo:
    """A ``JointTrajectoryDemo`` from a demo ``trajectory_msgs/JointTrajectory``.

    Args:
        msg: JointTrajectory (rclpy or rosbags) with ≥ 2 points naming every model joint;
            extra joints (a gripper) are ignored; ``time_from_start`` becomes the demo's
            ``times`` (the losses resample along the path; the duration model learns from it).
        model: the arm; gives the joint order and the end-effector position of the goal.
        obstacles: the scene of the demo (``marker_array_obstacles(scene)``).
        label: report label; default the demo key.
        limit_tolerance: how far (rad) samples may lie outside the joint limits.
        velocity_margin: a step between points (by ``time_from_start``) faster than this × the
            joint's URDF velocity limit is a discontinuity and the demo is rejected
            (``learning.plausibility``); None: no check.

    Returns:
        The demo, positions in model joint order, context (q_start = first point, goal =
        ``PositionGoal`` at the end effector of the last point, ``obstacles``).

    Raises:
        AdapterError: malformed message (names, NaN, timing).
        LearningError: fewer than 2 points, or samples outside the joint limits;
            ``DiscontinuityError`` for a step above the velocity limit.
    """
    times, positions = joint_trajectory_arrays(msg, model.joint_names, allow_extra=True)
    goal = PositionGoal(model.end_effector_positions(positions[-1])[0])
    context = PlanningContext(q_start=positions[0], goal=goal, obstacles=_obstacles(obstacles))
    demo = JointTrajectoryDemo(
        context=context,
        positions=positions,
        joint_names=model.joint_names,
        label=label or demo_key(msg),
        times=times,
    )
    demo = demo.conform(model, limit_tolerance=limit_tolerance)
    if velocity_margin is not None:
        check_plausible(times, positions, model.velocity_limit, model.joint_names, margin=velocity_margin)
    return demo


def sketch_demo(
    path_msg: Any,
    q_start: Any,
    model: ArmModel,
    *,
    obstacles: Sequence[Obstacle] = (),
    label: str = "",
    expected_frame: str | None = None,
    limit_tolerance: float = DEFAULT_LIMIT_TOLERANCE,
) -> SketchDemo:
    """A ``SketchDemo`` from a ``nav_msgs/Path`` end-effector sketch; goal = its last point.

    Args:
        path_msg: Path with ≥ 2 poses (positions in the model's world frame; orientations ignored).
        q_start: (n,) start configuration in rad, model joint order.
        model: the arm (checks ``q_start``).
        obstacles: the scene of the sketch.
        label: report label; default the demo key of the path.
        expected_frame: if given, the path's frame must equal it.

    Raises:
        AdapterError: malformed path or q_start.
        LearningError: fewer than 2 points, or a path of zero length.
    """
    points = path_points(path_msg, expected_frame=expected_frame)
    q0 = _q_start(q_start, model, limit_tolerance)
    context = PlanningContext(q_start=q0, goal=PositionGoal(points[-1]), obstacles=_obstacles(obstacles))
    return SketchDemo(context=context, points=points, label=label or demo_key(path_msg))


def grasp_demo(
    point_msg: Any,
    q_start: Any,
    model: ArmModel,
    *,
    grasp_object: GraspObject,
    obstacles: Sequence[Obstacle] = (),
    label: str = "",
    expected_frame: str | None = None,
    limit_tolerance: float = DEFAULT_LIMIT_TOLERANCE,
) -> GraspPointDemo:
    """A ``GraspPointDemo`` from a ``geometry_msgs/PointStamped`` grasp point on ``grasp_object``.

    The context has no goal: the object's grasp potential decides where the hand ends.

    Raises:
        AdapterError: malformed point or q_start, or ``grasp_object`` not a GraspObject.
    """
    if not isinstance(grasp_object, GraspObject):
        raise AdapterError(f"grasp_object must be a GraspObject, got {type(grasp_object).__name__}")
    point = point_stamped_array(point_msg, expected_frame=expected_frame)
    q0 = _q_start(q_start, model, limit_tolerance)
    context = PlanningContext(
        q_start=q0, goal=None, obstacles=_obstacles(obstacles), grasp_object=grasp_object
    )
    return GraspPointDemo(context=context, point=point, label=label or demo_key(point_msg))
