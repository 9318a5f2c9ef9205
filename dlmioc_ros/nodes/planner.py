"""planner: the motion optimizer as a ROS 2 node, for live goals and for a tuner's evaluation requests.

    planner --ros-args -p horizon:=20 -p planner_id:=planner_a [-p urdf_path:=... ...]

Topics, parameters and the heartbeat's values: README "Running the nodes" / "Node interfaces" and
``docs/ROS_INTERFACES.md``.  The rules (θ, what a live goal is planned from, which inputs are
dropped) are ROS-free in ``dlmioc_ros.planner_session``; the queue and the solver in
``learning.plan_service.PlanService``.  Evaluation requests carry everything their plan depends on
(weights, context, cold or explicit warm start), so the same request gives the same bits on any
planner with the same ``planner_hash``.  A request that cannot be decoded but has a key is answered
``rejected`` (``busy`` when the queue is full), so the tuner re-dispatches at once.

Threads (``nodes.common``): input callbacks share the default callback group and only decode and
submit; the heartbeat timer has a group of its own; ``PlanService``'s worker solves and publishes.
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from typing import Any, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning.evaluators import FailedPlan
from dlmioc_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    declare_model_parameters,
    declare_options,
    encodable_result,
    make_short_callback_executor,
    option_checker,
    read_model_config,
    run_node,
)
from dlmioc_ros.nodes.errors import NodeConfigError
from dlmioc_ros.planner_session import PLANNER_NODE_OPTIONS, PlannerConfig, PlannerSession, live_plan_refusal
from msg_adapters import (
    decode_plan_requests,
    diagnostics,
    encode_plan_result,
    joint_state_positions,
    marker_array_obstacles,
    peek_request_key,
    points_to_path,
    pose_goal,
    rclpy_types,
    serialize_plan_results,
    theta_message,
    trajectory_to_joint_trajectory,
)
from msg_adapters.geometry import ADD

__all__ = ["PlannerNode", "main"]


class PlannerNode(Node):
    """Plans live goals and tuner evaluation requests with one ``MotionOptimizer``."""

    def __init__(self, node_name: str = "planner", **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        try:
            declare_model_parameters(self)
            values = declare_options(self, PLANNER_NODE_OPTIONS)
        except ParameterException as err:  # an override of the wrong type or out of range
            raise NodeConfigError(f"bad parameter override: {err}") from err
        self.config = PlannerConfig.from_values(values, default_id=f"{self.get_name()}_{os.getpid()}")
        self.model_config = read_model_config(self)
        self.optimizer = self.model_config.spec.build_optimizer()
        self.model = self.optimizer.model
        self.joint_names = self.model.joint_names
        self.space = self.model_config.parameter_space(self.joint_names)
        self._types = rclpy_types()
        self._result_args = (self.config.planner_id, self.joint_names, self._types)  # of every result
        self.add_on_set_parameters_callback(option_checker(PLANNER_NODE_OPTIONS))
        self.add_post_set_parameters_callback(self._after_set_parameters)

        pub = self.create_publisher
        self._pub_trajectory = pub(JointTrajectory, "planned_trajectory", RELIABLE_QOS)
        self._pub_path = pub(Path, "planned_path", RELIABLE_QOS)
        self._pub_results = pub(Float64MultiArray, "plan_results", RELIABLE_QOS)
        self._pub_heartbeat = pub(DiagnosticArray, "planner_heartbeat", RELIABLE_QOS)
        self.session = PlannerSession(
            self.optimizer,
            self.space,
            self.config,
            fingerprint=self.model_config.spec.fingerprint(),
            on_live=self._publish_live,
            on_chunk=self._answer_chunk,
            log_error=self.get_logger().error,
        )
        sub = self.create_subscription
        sub(JointState, "joint_states", self._on_joint_state, SENSOR_QOS)
        sub(MarkerArray, "scene", self._on_scene, LATCHED_QOS)
        sub(Float64MultiArray, "theta", self._on_theta, LATCHED_QOS)
        if self.config.live_requests:  # with several planners on one graph, only one answers live goals
            sub(PoseStamped, "goal_pose", self._on_goal_pose, RELIABLE_QOS)
            sub(JointState, "goal_joints", self._on_goal_joints, RELIABLE_QOS)
        requests = f"plan_requests/{self.config.planner_id}"  # taken as bytes: no message objects
        sub(Float64MultiArray, requests, self._on_request, RELIABLE_QOS, raw=True)
        beat = self.config.heartbeat_period
        self._heartbeat_timer = self.create_timer(
            beat, self._publish_heartbeat, callback_group=MutuallyExclusiveCallbackGroup()
        )
        self.get_logger().info(
            f"planner {self.config.planner_id}: {len(self.joint_names)} joints, "
            f"T = {self.optimizer.options.horizon}, θ = {list(self.space.names)}; "
            f"requests on {self.resolve_topic_name('plan_requests/' + self.config.planner_id)}"
        )

    def _after_set_parameters(self, params: Sequence[Parameter]) -> None:
        changes = {p.name: p.value for p in params if p.name in ("use_goal_orientation", "heartbeat_period")}
        self.config = replace(self.config, **changes)
        if "heartbeat_period" in changes:
            self._heartbeat_timer.timer_period_ns = int(self.config.heartbeat_period * 1e9)

    def _drop(self, what: str, err: object, *, throttle: bool = False, counted: bool = False) -> None:
        if not counted:
            self.session.drop(what)
        if throttle:  # high-rate inputs: count every one, log at most every 2 s (one call site each)
            self.get_logger().error(f"dropped {what}: {err}", throttle_duration_sec=2.0)
        else:
            self.get_logger().error(f"dropped {what}: {err}")

    # ------------------------------------------------------------------ inputs (default group)
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            self.session.set_joint_state(joint_state_positions(msg, self.joint_names))
        except DlmiocError as err:
            self._drop("joint_states", err, throttle=True)

    def _on_scene(self, msg: MarkerArray) -> None:
        try:
            self.session.check_marker_frames(
                [m.header.frame_id if m.action == ADD else None for m in msg.markers]
            )
            obstacles = marker_array_obstacles(msg)
        except DlmiocError as err:
            self._drop("scene", self.session.scene_failed(err))
            return
        self.session.set_scene(obstacles)
        self.get_logger().info(f"scene: {len(obstacles)} obstacles")

    def _on_theta(self, msg: Float64MultiArray) -> None:
        try:
            self.session.set_theta(*theta_message(msg, self.space.names))
        except DlmiocError as err:
            self._drop("theta", err)
            return
        self.get_logger().info(f"θ updated: {self.session.theta.round(3).tolist()}")

    def _on_goal_pose(self, msg: PoseStamped) -> None:
        try:
            self.session.check_frame(msg.header.frame_id, "PoseStamped")
            self.session.submit_live(pose_goal(msg, use_orientation=self.config.use_goal_orientation))
        except DlmiocError as err:
            self._drop("goal", err)

    def _on_goal_joints(self, msg: JointState) -> None:
        try:
            positions = joint_state_positions(msg, self.joint_names)  # extra joints ignored
            self.session.submit_live(self.session.joint_goal(positions))
        except DlmiocError as err:
            self._drop("goal", err)

    def _on_request(self, msg: bytes) -> None:  # serialized (raw subscription): decoded by name
        try:
            refusals = self.session.submit_requests(decode_plan_requests(msg, self.joint_names))
        except DlmiocError as err:
            refusals = [self.session.refuse(peek_request_key(msg), err)]
        busy = [r for r in refusals if r.status == "busy"]
        if busy:
            self.get_logger().warn(
                f"{len(busy)} requests: {busy[0].message}, answered busy", throttle_duration_sec=2.0
            )
        for refusal in refusals:
            if refusal.status != "busy":
                self._drop("request", refusal.message, throttle=True, counted=True)
            self._reply_failure(refusal.key, refusal.status, refusal.message)

    def _reply_failure(self, key: str | None, status: str, message: str) -> None:
        if key is not None:
            failed = FailedPlan(status=status, message=message)
            self._pub_results.publish(encode_plan_result(failed, key, *self._result_args))

    # ------------------------------------------------------------------ answers (PlanService worker)
    def _answer_chunk(self, answers: list[tuple[str, Any]]) -> None:
        """One result message per chunk, encoded once (on the solver's thread); when that fails, a
        result that cannot be encoded (e.g. a non-finite trajectory) goes out as a failure."""
        args = self._result_args
        try:
            msg = serialize_plan_results(answers, *args[:2])  # the wire bytes: no message objects
        except DlmiocError:  # rare: find the culprits
            msg = serialize_plan_results([(k, encodable_result(r, k, args)) for k, r in answers], *args[:2])
        self._pub_results.publish(msg)

    def _publish_live(self, result: Any, theta_id: str) -> bool:
        refusal = live_plan_refusal(result)
        if refusal is not None:
            self.get_logger().error(refusal)
            return False
        frame, names, types = self.config.world_frame, self.joint_names, self._types
        # a joint trajectory has no spatial frame: its frame id names the θ that made it
        trajectory = trajectory_to_joint_trajectory(
            result.trajectory, result.dt, names, types, frame_id=f"theta/{theta_id}"
        )
        self._pub_trajectory.publish(trajectory)
        ee = self.model.end_effector_positions(result.trajectory)
        self._pub_path.publish(points_to_path(ee, frame, types, stamp=self.get_clock().now().to_msg()))
        self.get_logger().info(
            f"live plan (θ {theta_id}): {result.status}, {1e3 * result.solve_time:.1f} ms, {len(ee)} points"
        )
        return True

    # ------------------------------------------------------------------ heartbeat (its own group)
    def _publish_heartbeat(self) -> None:
        (level, message), pid = self.session.heartbeat_level(), self.config.planner_id
        values, stamp = self.session.heartbeat_values(), self.get_clock().now().to_msg()
        msg = diagnostics(
            pid, values, self._types, level=level, message=message, hardware_id=pid, stamp=stamp
        )
        self._pub_heartbeat.publish(msg)

    def destroy_node(self) -> None:
        if hasattr(self, "session"):  # absent when a bad parameter stopped the constructor
            self.session.close()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of the ``planner`` executable."""
    return run_node(PlannerNode, args, make_runner=make_short_callback_executor)


if __name__ == "__main__":
    sys.exit(main())
