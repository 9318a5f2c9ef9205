"""planner: the motion optimizer as a ROS 2 node, for live goals and for a tuner's evaluation requests.

    planner --ros-args -p horizon:=20 -p planner_id:=planner_a [-p urdf_path:=... ...]

Topics (``docs/ROS_INTERFACES.md``; all names relative):

* in: ``joint_states`` (SENSOR), ``scene`` and ``theta`` (LATCHED), ``goal_pose`` /
  ``goal_joints`` (RELIABLE), ``plan_requests/<planner_id>`` (RELIABLE, ``msg_adapters.requests``).
* out: ``planned_trajectory`` + ``planned_path`` (a live goal's plan), ``plan_results`` (one
  result per request), ``planner_heartbeat`` (DiagnosticArray every ``heartbeat_period`` s,
  status name = ``planner_id``; values: served, failed, dropped (+ one ``dropped_<input>`` per
  input), pending, live_plans, horizon, theta_names, theta_hash, joint_names, planner_hash (the
  fingerprint of model + planner options: a tuner uses only planners whose plans equal its own),
  theta_source and session (random per start, so a tuner notices a restart under the same id)).

Parameters: the shared model ones (read-only) and

* ``planner_id`` (string, read-only; default ``<node name>_<pid>``): a topic-name token.
* ``world_frame`` (string, read-only, ``world``): frame of goals, scene markers and the path;
  messages in another frame are rejected ('' is taken as the world frame).
* ``use_goal_orientation`` (bool, runtime): live ``goal_pose`` also constrains the orientation.
* ``live_requests`` (bool, read-only, true): subscribe to ``goal_pose`` / ``goal_joints``; with
  several planners on one graph, leave it true on one of them only.
* ``heartbeat_period`` (double, runtime, [0.05, 60] s, 0.5).
* ``max_pending`` (int, read-only, 1000): queued plans at most; more are answered ``busy``.

Policy:

* θ: the latest valid ``theta`` message (labels must name exactly ``exposed_parameters``);
  ``ParameterSpace.default_theta()`` until one arrives.
* Evaluation requests carry everything their plan depends on — raw weights, context and the
  initialization (cold or an explicit warm start) — and the planner keeps no state between them:
  the same request gives the same bits on any planner with the same ``planner_hash``.
* Live goals are planned **cold**, from the latest joint state: the initialization the tuner
  scores θ with (its best θ is judged on cold plans), so the robot gets the plan that was scored.
* Live goals plan from the latest valid joint state with the obstacles of the latest valid
  ``scene`` (none until a scene arrives).  No joint state yet, a goal in an unknown frame or
  with NaN: logged error, counted, nothing published.  A plan that fails
  (``unreachable_goal``, ``infeasible``, …) is logged with its status and nothing is published:
  a robot must never receive a trajectory that violates constraints.  A malformed ``scene``
  disables live planning until a valid one arrives (planning around a stale world is unsafe).
* Joint states up to 1e-3 rad outside the limits are clipped into them (encoder noise at a
  stop); further out they are dropped.
* Every bad input (NaN/inf, wrong names, sizes, caps, unknown frames, bad θ) is logged, counted
  in the heartbeat and dropped; the node keeps running.  A request that cannot be decoded but
  has a key is answered with status ``rejected`` (or ``busy`` when the queue is full), so the
  tuner re-dispatches at once instead of waiting for its time-out.

Threads: executor callbacks only validate and submit to ``learning.plan_service.PlanService``, whose
one worker thread owns the optimizer (it is not thread-safe) and hands results back to the
publishing callbacks.  So heartbeats stay on time during long solves, ``pending`` is exact, and
live goals jump the queue ahead of evaluation requests.
"""

from __future__ import annotations

import math
import os
import re
import secrets
import sys
import threading
import zlib
from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from dlmioc_ros.nodes.errors import NodeConfigError
from dlmioc_ros.learning.evaluators import FailedPlan
from dlmioc_ros.learning.plan_service import PlanService, ServiceBusy
from dlmioc_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    ModelConfig,
    declare,
    declare_model_parameters,
    read_model_config,
    reject_non_finite,
    run_node,
)
from dlmioc_ros.planning import JointGoal, PlanningContext, PlanningError
from dlmioc_ros.robot import RobotModelError
from msg_adapters import (
    AdapterError,
    PlanRequest,
    RecordError,
    check_joint_limits,
    decode_plan_requests,
    diagnostics,
    encode_plan_result,
    encode_plan_results,
    joint_state_positions,
    marker_array_obstacles,
    multiarray_theta,
    peek_request_key,
    points_to_path,
    pose_goal,
    rclpy_types,
    trajectory_to_joint_trajectory,
)

__all__ = ["PlannerNode", "PlannerNodeConfig", "main"]

JOINT_LIMIT_TOLERANCE = 1e-3
"""rad: joint states this far outside a limit are clipped into it, further out they are dropped."""

_PLANNER_ID = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")
_INPUTS = ("joint_states", "goal", "theta", "scene", "request")
_INPUT_ERRORS = (AdapterError, PlanningError, RobotModelError)  # all ValueErrors with a clear text
_ADD = 0


def _check_planner_id(value: str) -> str:
    if not isinstance(value, str) or not _PLANNER_ID.match(value):
        raise NodeConfigError(
            "parameter planner_id must be a topic-name token (a letter, then ≤ 63 letters, "
            f"digits or '_'), got {value!r}"
        )
    return value


def _check_heartbeat_period(value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and 0.05 <= value <= 60.0):
        raise NodeConfigError(f"parameter heartbeat_period must be in [0.05, 60] s, got {value!r}")
    return value


@dataclass(frozen=True)
class PlannerNodeConfig:
    """The planner node's parameters, validated (see the module docstring for each)."""

    model: ModelConfig
    planner_id: str
    world_frame: str
    use_goal_orientation: bool
    live_requests: bool
    heartbeat_period: float
    max_pending: int

    @classmethod
    def from_node(cls, node: Node) -> "PlannerNodeConfig":
        """Read the declared parameters; ValueError naming the bad one."""
        get = lambda name: node.get_parameter(name).value  # noqa: E731 - tiny local accessor
        world = str(get("world_frame"))
        if not world.strip():
            raise NodeConfigError("parameter world_frame must not be empty")
        return cls(
            model=read_model_config(node),
            planner_id=_check_planner_id(get("planner_id") or f"{node.get_name()}_{os.getpid()}"),
            world_frame=world,
            use_goal_orientation=bool(get("use_goal_orientation")),
            live_requests=bool(get("live_requests")),
            heartbeat_period=_check_heartbeat_period(get("heartbeat_period")),
            max_pending=int(get("max_pending")),
        )


class PlannerNode(Node):
    """Plans live goals and tuner evaluation requests with one ``MotionOptimizer``."""

    def __init__(self, node_name: str = "planner", **kwargs: Any) -> None:
        self._lock = threading.Lock()  # the drop counters
        self._dropped = {name: 0 for name in _INPUTS}
        self.service: PlanService | None = None
        self._q_latest: np.ndarray | None = None
        self._obstacles: tuple = ()
        self._scene_ok = True
        self._theta_source = "default"
        super().__init__(node_name, **kwargs)

        try:
            self._declare_parameters()
        except ParameterException as err:  # an override of the wrong type or out of range
            raise NodeConfigError(f"bad parameter override: {err}") from err
        self.config = PlannerNodeConfig.from_node(self)

        self.optimizer = self.config.model.spec.build_optimizer()
        self.model = self.optimizer.model
        self.joint_names = self.model.joint_names
        self.space = self.config.model.parameter_space(self.joint_names)
        self._theta = self.space.default_theta()
        self._types = rclpy_types()
        label = ",".join(self.space.names)
        self._static_values = {
            "horizon": self.optimizer.options.horizon,
            "theta_names": label,
            "theta_hash": f"{zlib.crc32(label.encode()):08x}",
            "joint_names": ",".join(self.joint_names),
            "planner_hash": self.config.model.spec.fingerprint(),
            "session": secrets.token_hex(4),  # new at every start: a restart under the same id is visible
        }

        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)

        self._pub_trajectory = self.create_publisher(JointTrajectory, "planned_trajectory", RELIABLE_QOS)
        self._pub_path = self.create_publisher(Path, "planned_path", RELIABLE_QOS)
        self._pub_results = self.create_publisher(Float64MultiArray, "plan_results", RELIABLE_QOS)
        self._pub_heartbeat = self.create_publisher(DiagnosticArray, "planner_heartbeat", RELIABLE_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, SENSOR_QOS)
        self.create_subscription(MarkerArray, "scene", self._on_scene, LATCHED_QOS)
        self.create_subscription(Float64MultiArray, "theta", self._on_theta, LATCHED_QOS)
        if self.config.live_requests:
            # With several planners on one graph only one should answer live goals (else the robot
            # gets one trajectory per planner): the others run with live_requests:=false.
            self.create_subscription(PoseStamped, "goal_pose", self._on_goal_pose, RELIABLE_QOS)
            self.create_subscription(JointState, "goal_joints", self._on_goal_joints, RELIABLE_QOS)
        self.create_subscription(
            Float64MultiArray, f"plan_requests/{self.config.planner_id}", self._on_request, RELIABLE_QOS
        )
        self._heartbeat_timer = self.create_timer(self.config.heartbeat_period, self._publish_heartbeat)

        self.service = PlanService(
            self.optimizer,
            max_pending=self.config.max_pending,
            on_live=self._publish_live,
            on_chunk=self._answer_chunk,
            log_error=self.get_logger().error,
            name=f"{self.config.planner_id}-solver",
        )
        self.get_logger().info(
            f"planner {self.config.planner_id}: {len(self.joint_names)} joints, "
            f"T = {self.optimizer.options.horizon}, θ = {list(self.space.names)}; "
            f"requests on {self.resolve_topic_name('plan_requests/' + self.config.planner_id)}"
        )

    # ------------------------------------------------------------------ parameters
    def _declare_parameters(self) -> None:
        declare_model_parameters(self)
        declare(
            self,
            "planner_id",
            "",
            "id of this planner: topic plan_requests/<id>, heartbeat status name; empty = <node name>_<pid>",
            read_only=True,
        )
        declare(
            self,
            "world_frame",
            "world",
            "frame of goals, scene markers and paths ('' is read as this frame)",
            read_only=True,
        )
        declare(
            self, "use_goal_orientation", False, "live goal_pose also constrains the end-effector orientation"
        )
        declare(
            self,
            "live_requests",
            True,
            "answer goal_pose / goal_joints (false: serve only tuner requests)",
            read_only=True,
        )
        declare(
            self,
            "heartbeat_period",
            0.5,
            "seconds between planner_heartbeat messages",
            float_range=(0.05, 60.0),
        )
        declare(
            self,
            "max_pending",
            1000,
            "queued plans at most; further requests are answered 'busy'",
            read_only=True,
            int_range=(1, 100_000),
        )

    def _on_set_parameters(self, params: Sequence[Parameter]) -> SetParametersResult:
        result = reject_non_finite(params)
        if not result.successful:
            return result
        for param in params:
            if param.name == "heartbeat_period":
                try:
                    _check_heartbeat_period(param.value)
                except (TypeError, ValueError) as err:
                    return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, params: Sequence[Parameter]) -> None:
        changes = {p.name: p.value for p in params if p.name in ("use_goal_orientation", "heartbeat_period")}
        if not changes:
            return
        self.config = replace(self.config, **changes)
        if "heartbeat_period" in changes:
            self.destroy_timer(self._heartbeat_timer)
            self._heartbeat_timer = self.create_timer(self.config.heartbeat_period, self._publish_heartbeat)

    # ------------------------------------------------------------------ bad input
    def _drop(self, what: str, err: Exception, *, throttle: bool = False) -> None:
        with self._lock:
            self._dropped[what] += 1
        text = f"dropped {what}: {err}"
        if throttle:  # high-rate inputs: count every one, log at most every 2 s
            self.get_logger().error(text, throttle_duration_sec=2.0)
        else:
            self.get_logger().error(text)

    def _check_frame(self, frame: str, where: str) -> None:
        if frame not in ("", self.config.world_frame):
            raise AdapterError(
                f"{where}.header.frame_id {frame!r} is not the world frame {self.config.world_frame!r}"
            )

    # ------------------------------------------------------------------ inputs
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            q = joint_state_positions(msg, self.joint_names)
            check_joint_limits(
                q,
                self.joint_names,
                self.model.lower,
                self.model.upper,
                tolerance=JOINT_LIMIT_TOLERANCE,
                where="JointState.position",
            )
        except _INPUT_ERRORS as err:
            self._drop("joint_states", err, throttle=True)
            return
        self._q_latest = np.clip(q, self.model.lower, self.model.upper)

    def _on_scene(self, msg: MarkerArray) -> None:
        try:
            for k, marker in enumerate(msg.markers):
                if marker.action == _ADD:
                    self._check_frame(marker.header.frame_id, f"MarkerArray.markers[{k}]")
            obstacles = marker_array_obstacles(msg)
        except _INPUT_ERRORS as err:
            self._scene_ok = False
            self._drop("scene", AdapterError(f"{err}; live planning is off until a valid scene arrives"))
            return
        self._obstacles, self._scene_ok = obstacles, True
        self.get_logger().info(f"scene: {len(obstacles)} obstacles")

    def _on_theta(self, msg: Float64MultiArray) -> None:
        try:
            theta = multiarray_theta(msg, self.space.names)
            self.space.decode(theta)
        except _INPUT_ERRORS as err:
            self._drop("theta", err)
            return
        self._theta, self._theta_source = theta, "topic"
        self.get_logger().info(f"θ updated: {np.array2string(theta, precision=3)}")

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        try:
            self._check_frame(msg.header.frame_id, "PoseStamped")
            goal = pose_goal(msg, use_orientation=self.config.use_goal_orientation)
            self._enqueue_live(goal)
        except _INPUT_ERRORS as err:
            self._drop("goal", err)

    def _on_goal_joints(self, msg: JointState) -> None:
        try:
            goal = JointGoal(positions=joint_state_positions(msg, self.joint_names, allow_extra=False))
            check_joint_limits(
                goal.positions,
                self.joint_names,
                self.model.lower,
                self.model.upper,
                where="goal_joints position",
            )
            self._enqueue_live(goal)
        except _INPUT_ERRORS as err:
            self._drop("goal", err)

    def _enqueue_live(self, goal: Any) -> None:
        q = self._q_latest
        if q is None:
            raise AdapterError(
                "no valid joint state has been received on joint_states yet; "
                "cannot plan from an unknown start"
            )
        if not self._scene_ok:
            raise AdapterError(
                "the last scene message was invalid; live planning is off until a valid scene arrives"
            )
        if getattr(goal, "frame", None) is not None:
            self.model.frame_id(goal.frame)
        context = PlanningContext(q_start=q, goal=goal, obstacles=self._obstacles)
        assert self.service is not None
        try:
            self.service.submit_live(context, self.space.decode(self._theta))
        except ServiceBusy as err:
            raise AdapterError(f"{err}; goal dropped") from err

    def _on_request(self, msg: Float64MultiArray) -> None:
        try:
            decoded = decode_plan_requests(msg, self.joint_names)
        except _INPUT_ERRORS as err:
            self._drop("request", err, throttle=True)
            self._reply_failure(peek_request_key(msg), "rejected", str(err))
            return
        accepted: list[PlanRequest] = []
        for item in decoded:
            try:
                if isinstance(item, RecordError):
                    raise item.error
                goal = item.context.goal
                if getattr(goal, "frame", None) is not None:
                    self.model.frame_id(goal.frame)
                accepted.append(item)
            except _INPUT_ERRORS as err:
                self._drop("request", err, throttle=True)
                self._reply_failure(getattr(item, "key", None), "rejected", str(err))
        if not accepted:
            return
        assert self.service is not None
        try:
            self.service.submit_chunk(accepted)
            return
        except ServiceBusy:
            with self._lock:
                self._dropped["request"] += len(accepted)
        self.get_logger().warn(
            f"{len(accepted)} requests: {self.config.max_pending} plans pending, answered busy",
            throttle_duration_sec=2.0,
        )
        for request in accepted:
            self._reply_failure(
                request.key,
                "busy",
                f"planner {self.config.planner_id} has {self.config.max_pending} plans pending",
            )

    def _reply_failure(self, key: str | None, status: str, message: str) -> None:
        if key is None:
            return
        failed = FailedPlan(status=status, message=message)
        self._pub_results.publish(
            encode_plan_result(failed, key, self.config.planner_id, self.joint_names, self._types)
        )

    # ------------------------------------------------------------------ answers (service worker thread)
    def _answer_chunk(self, answers: list[tuple[str, Any]]) -> None:
        """One result message for an evaluation chunk; a result that cannot be encoded (e.g. a
        non-finite trajectory) goes out as a failure without its trajectory."""
        checked = []
        for key, result in answers:
            try:
                encode_plan_result(result, key, self.config.planner_id, self.joint_names, self._types)
            except AdapterError as err:
                result = FailedPlan(status="numerical_failure", message=str(err))
            checked.append((key, result))
        self._pub_results.publish(
            encode_plan_results(checked, self.config.planner_id, self.joint_names, self._types)
        )

    def _publish_live(self, result: Any) -> bool:
        """Publish a live plan and its path; a failed plan is logged and not published."""
        if not result.success or result.trajectory is None:
            self.get_logger().error(
                f"live plan failed ({result.status}): {result.message}; "
                f"violation {result.max_violation:.3g}; nothing published"
            )
            return False
        stamp = self.get_clock().now().to_msg()
        frame, names, types = self.config.world_frame, self.joint_names, self._types
        trajectory = trajectory_to_joint_trajectory(
            result.trajectory, result.dt, names, types, frame_id=frame
        )
        ee = self.model.end_effector_positions(result.trajectory)
        self._pub_trajectory.publish(trajectory)
        self._pub_path.publish(points_to_path(ee, frame, types, stamp=stamp))
        self.get_logger().info(
            f"live plan: {result.status} in {1e3 * result.solve_time:.1f} ms, "
            f"{result.trajectory.shape[0]} points"
        )
        return True

    # ------------------------------------------------------------------ state, read-only
    @property
    def start_state(self) -> np.ndarray | None:
        """(n,) latest valid joint state (rad, model order), or ``None`` before the first one."""
        q = self._q_latest
        return None if q is None else q.copy()

    @property
    def obstacles(self) -> tuple:
        """Obstacles of the latest valid ``scene``."""
        return self._obstacles

    @property
    def scene_ok(self) -> bool:
        """False after an invalid ``scene`` message, until a valid one (live planning is off)."""
        return self._scene_ok

    @property
    def theta(self) -> np.ndarray:
        """(d,) θ used for live goals."""
        return self._theta.copy()

    @property
    def theta_source(self) -> str:
        """``"default"`` until a valid ``theta`` message arrived, then ``"topic"``."""
        return self._theta_source

    # ------------------------------------------------------------------ heartbeat
    def counts(self) -> dict[str, int]:
        """Counters of the heartbeat (served, failed, dropped, dropped_<input>, pending, live_plans)."""
        idle = {"served": 0, "failed": 0, "live_plans": 0, "pending": 0}
        out = self.service.counts() if self.service is not None else idle
        with self._lock:
            out.update({f"dropped_{name}": count for name, count in self._dropped.items()})
        out["dropped"] = sum(self._dropped.values())
        return out

    def _publish_heartbeat(self) -> None:
        values: dict[str, object] = {
            **self.counts(),
            **self._static_values,
            "theta_source": self._theta_source,
        }
        level = 0 if self._scene_ok else 1
        msg = diagnostics(
            self.config.planner_id,
            values,
            self._types,
            level=level,
            message="ok" if self._scene_ok else "invalid scene: live planning off",
            hardware_id=self.config.planner_id,
            stamp=self.get_clock().now().to_msg(),
        )
        self._pub_heartbeat.publish(msg)

    # ------------------------------------------------------------------ teardown
    def destroy_node(self) -> None:
        if self.service is not None:
            self.service.close()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the ``planner`` executable."""
    return run_node(lambda: PlannerNode(), args)


if __name__ == "__main__":
    sys.exit(main())
