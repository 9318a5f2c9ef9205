"""tuner node: the ask/tell CMA-ES loop on demonstrations from topics and bags; publishes θ.

Thin: parameters -> ``SessionConfig``; demo messages -> ``msg_adapters.demos`` ->
``tuning_session.TuningSession`` (the ROS-free rules: admission, when to run, status, report),
driven by ``live_tuning`` (the loop step, frames, live-demo preconditions); generations are
planned by planner nodes (``RemotePlannerEvaluator``, in-process fallback) or in this process.
Topics, parameters, frames, best plans and paths: README "Running the nodes", "Node interfaces".
Recorded demos (``demos/trajectory``) are transient local (``DEMO_QOS``): a restarted tuner gets the
recorder's history again and takes in only the demos it has not seen (``TuningSession.claim``).

Threads (``nodes.common``): demo, scene and joint-state callbacks share the default callback
group and only convert and queue; a timer in the tuning group runs one loop step at a time
(a generation blocks until the planners have answered, whose results the remote evaluator's
transport takes in meanwhile, on a node and thread of its own); the status timer has a group of its own.
"""

from __future__ import annotations

import sys
from typing import Any, Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path as PathMsg
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning import Demonstration, ProcessPoolEvaluator, SerialEvaluator
from dlmioc_ros.learning.dispatch import DispatchOptions
from dlmioc_ros.live_tuning import LiveInputs, Step, ThetaLatch, TuningLoop
from dlmioc_ros.live_tuning import best_plan_stamps, drop_reason, expected_frame, live_key
from dlmioc_ros.nodes.common import DEMO_QOS, LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS
from dlmioc_ros.nodes.common import declare_model_parameters, declare_options, message_digest
from dlmioc_ros.nodes.common import option_checker, read_model_config, run_node
from dlmioc_ros.nodes.remote_evaluator import RemotePlannerEvaluator
from dlmioc_ros.training import TRAINING_OPTIONS, TrainingConfig
from dlmioc_ros.tuning_session import TUNER_NODE_OPTIONS, SessionConfig, TuningSession
from msg_adapters import (
    GRASP_OBJECT_NS,
    diagnostics,
    joint_state_positions,
    marker_array_scene,
    points_to_path,
    rclpy_types,
    theta_to_multiarray,
    trajectory_to_joint_trajectory,
)
from msg_adapters.bag_demos import load_bag_demos
from msg_adapters.demos import demo_key, grasp_demo, joint_trajectory_demo, sketch_demo

__all__ = ["TunerNode", "main", "read_config"]

STEP_PERIOD = 0.2  # s between loop steps while the tuner waits for demos
STOP_GRACE = 30.0  # s an in-process generation may take to finish at shutdown


def read_config(node: Node) -> SessionConfig:
    """Declare the parameters (model, ``TUNER_NODE_OPTIONS``, ``TRAINING_OPTIONS``) and read them."""
    declare_model_parameters(node)
    values = declare_options(node, TUNER_NODE_OPTIONS)
    training = declare_options(node, TRAINING_OPTIONS)
    training = TrainingConfig(**{**training, "domain": tuple(float(v) for v in training["domain"])})
    return SessionConfig.from_values(values, training)


class TunerNode(Node):
    """Runs a ``TuningSession``; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("tuner", **kwargs)
        self.config = cfg = read_config(self)
        self.model_config = read_model_config(self)
        self.add_on_set_parameters_callback(option_checker((*TUNER_NODE_OPTIONS, *TRAINING_OPTIONS)))
        self.model = self.model_config.spec.build_model()
        self.space = self.model_config.parameter_space(self.model.joint_names)
        self.types = rclpy_types()
        self.inputs = LiveInputs()
        self.theta = ThetaLatch()
        self.abandoned_work = False  # an in-process generation outlived STOP_GRACE (see run_node)
        self.evaluator = self._make_evaluator()
        demos, errors = (
            load_bag_demos(cfg.bags, self.model, world_frame=cfg.world_frame) if cfg.bags else ({}, [])
        )
        log = self.get_logger()
        kw = {"model": self.model, "space": self.space, "evaluator": self.evaluator, "log": log.info}
        self.session = TuningSession(cfg, demos=demos, warn=log.warning, **kw)
        self.tuner, self.done = self.session.tuner, self.session.done  # done: set when the loop ended
        for error in errors:  # the digest: a bad bag is counted once across restarts
            self._drop("bag", error, digest=f"bag:{error}")
        self.loop = TuningLoop(self.session, log=log.info, fatal=log.fatal)
        pub = self.create_publisher
        self.theta_pub = pub(Float64MultiArray, "theta", LATCHED_QOS)
        self.progress_pub = pub(DiagnosticArray, "tuner/progress", RELIABLE_QOS)
        self.best_plan_pub = pub(JointTrajectory, "tuner/best_plans", RELIABLE_QOS)
        self.best_path_pub = pub(PathMsg, "tuner/best_paths", RELIABLE_QOS)
        self.status_pub = pub(DiagnosticArray, "tuner/status", LATCHED_QOS)  # the latest state counts
        status_group, loop_group = MutuallyExclusiveCallbackGroup(), MutuallyExclusiveCallbackGroup()
        self.create_timer(cfg.status_period, self._publish_status, callback_group=status_group)
        self.create_subscription(MarkerArray, "scene", self._on_scene, LATCHED_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, SENSOR_QOS)
        for kind, msg_type in (("trajectory", JointTrajectory), ("sketch", PathMsg), ("grasp", PointStamped)):
            for temporary in (False, True):
                topic = f"demos/{'temporary/' if temporary else ''}{kind}"
                # kept by the recorder (a restarted tuner gets them); sketches, grasps, advice: volatile
                qos = DEMO_QOS if kind == "trajectory" and not temporary else RELIABLE_QOS
                self.create_subscription(msg_type, topic, self._on_demo(kind, temporary), qos)
        self._publish_theta()
        self.get_logger().info(
            f"tuner ready: d = {self.space.dim} ({', '.join(self.space.names)}), "
            f"{len(self.tuner.demos)} train demos, {len(self.session.test)} held out, "
            f"evaluator {cfg.evaluator}, generation {self.tuner.generation}"
        )
        # The loop's group (a step blocks for a whole generation); the guard runs the first step at once.
        self._step_timer = self.create_timer(STEP_PERIOD, self._step, callback_group=loop_group)
        self.create_guard_condition(self._step, callback_group=loop_group).trigger()

    def _make_evaluator(self) -> Any:
        cfg, spec = self.config, self.model_config.spec
        fallback = SerialEvaluator(spec.build_optimizer())
        if cfg.evaluator == "inprocess":
            return ProcessPoolEvaluator(spec, workers=cfg.workers) if cfg.workers > 1 else fallback
        options = DispatchOptions(
            **{k: getattr(cfg, k) for k in ("job_timeout", "heartbeat_timeout", "planner_wait")}
        )
        return RemotePlannerEvaluator(
            self, spec=spec, joint_names=self.model.joint_names, fallback=fallback, options=options
        )

    # ------------------------------------------------------------------ inputs (default group)
    def _drop(self, reason: str, error: str, *, key: str = "", digest: str = "") -> None:
        self.session.drop(reason, error, key=key, digest=digest)
        self.get_logger().error(f"dropped {reason}: {error}")

    def _on_scene(self, msg: MarkerArray) -> None:
        try:
            first = next((m.header.frame_id for m in msg.markers if m.action == 0), "")  # 0 = ADD
            scene = marker_array_scene(msg, expected_frame=expected_frame(first, self.config.world_frame))
            self.inputs.obstacles, self.inputs.grasp_object = scene.obstacles, scene.grasp_object
        except DlmiocError as err:
            self._drop("scene", str(err))

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            self.inputs.q_current = joint_state_positions(msg, self.model.joint_names)
        except DlmiocError as err:
            self._drop("joint_state", str(err))

    def _on_demo(self, kind: str, temporary: bool) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            key, digest = "", "" if temporary else message_digest(msg)
            try:
                key = live_key(demo_key(msg), temporary=temporary)
                if self.session.claim(key, digest, temporary=temporary):  # else: seen (a replayed history)
                    self.session.submit(key, self._demo(kind, msg, key), temporary=temporary, digest=digest)
            except DlmiocError as err:
                self._drop(drop_reason(kind, temporary=temporary), str(err), key=key, digest=digest)

        return callback

    def _demo(self, kind: str, msg: Any, key: str) -> Demonstration:
        """A trajectory as it is; a sketch or grasp point from the latest joint state (and scene)."""
        kw: dict[str, Any] = {"obstacles": self.inputs.obstacles, "label": key}
        if kind == "trajectory":
            return joint_trajectory_demo(msg, self.model, **kw)
        kw["expected_frame"] = expected_frame(msg.header.frame_id, self.config.world_frame)
        if kind == "sketch":
            return sketch_demo(msg, self.inputs.start(), self.model, **kw)
        q, grasp_object = self.inputs.grasp(GRASP_OBJECT_NS)
        return grasp_demo(msg, q, self.model, grasp_object=grasp_object, **kw)

    # ------------------------------------------------------------------ the loop (tuning group)
    def _step(self) -> None:
        names = ("advice_weight", "temporary_weight"), ("advice_half_life", "temporary_half_life")
        advice = {arg: float(self.get_parameter(name).value) for arg, name in names}
        unit = str(self.get_parameter("temporary_half_life_unit").value)
        self.loop.step(**advice, advice_unit=unit, report=self._report)

    def _report(self, step: Step) -> None:
        for kind, problem in step.problems:
            self.get_logger().error(f"dropped {kind}: {problem}")
        if step.record is not None:
            values = self.session.progress_values(step.record)
            message = f"generation {step.record.generation}"
            self.progress_pub.publish(diagnostics("tuner", values, self.types, message=message))
            self.get_logger().info(self.session.progress_line(step.record))
            self._publish_theta()
            if step.best_changed:
                self._publish_best_plans()
        if step.ended:
            self._step_timer.cancel()
            # The final state goes out now, not at the next status tick, and is acknowledged by
            # its subscribers before an exit_when_done shutdown can take it with the process.
            self._publish_status()
            self.status_pub.wait_for_all_acked(Duration(seconds=5.0))
            if self.config.exit_when_done:
                self.context.try_shutdown()

    # ------------------------------------------------------------------ outputs
    def _publish_theta(self) -> None:
        theta = self.theta.take(self.tuner.best, timing := self.tuner.durations)
        if theta is not None:
            self.theta_pub.publish(theta_to_multiarray(theta, self.space.names, self.types, timing=timing))
            best = self.tuner.best
            self.get_logger().info(f"published θ (loss {best.loss:.5g}, generation {best.generation})")

    def _publish_status(self) -> None:
        """``tuner/status``: the session's values and whether a generation is running now."""
        values = {**self.session.status_values(), "generation_running": self.loop.generation_running}
        stamp = self.get_clock().now().nanoseconds * 1e-9
        message = str(values["state"])
        self.status_pub.publish(diagnostics("tuner", values, self.types, message=message, stamp=stamp))

    def _publish_best_plans(self) -> None:
        """Each best plan (frame_id = demo key) and its end-effector path, paired by a unique stamp."""
        names, world, types = self.model.joint_names, self.config.world_frame, self.types
        stamps = best_plan_stamps(self.get_clock().now().nanoseconds, len(self.tuner.best_plans))
        for (key, (trajectory, dt)), (sec, nanosec) in zip(self.tuner.best_plans.items(), stamps):
            stamp = types.Time(sec=sec, nanosec=nanosec)
            plan = trajectory_to_joint_trajectory(trajectory, dt, names, types, stamp=stamp, frame_id=key)
            self.best_plan_pub.publish(plan)
            ee = self.model.end_effector_positions(trajectory)
            self.best_path_pub.publish(points_to_path(ee, world, types, stamp=stamp))

    def destroy_node(self) -> None:
        if hasattr(self, "loop"):
            self.loop.stopping.set()  # before the cancel: a cancelled generation ends the loop quietly
        if hasattr(self, "evaluator") and hasattr(self.evaluator, "cancel"):
            self.evaluator.cancel()  # a generation waiting for planners ends now; answers are dropped
        if hasattr(self, "loop") and not self.loop.stop(timeout=STOP_GRACE):
            self.abandoned_work = True
            self.get_logger().error(f"the generation did not end within {STOP_GRACE} s; exiting without it")
        elif hasattr(self, "evaluator"):
            self.session.close()  # no step runs: the current results and the session memory
            self.evaluator.close()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(TunerNode, args)


if __name__ == "__main__":
    sys.exit(main())
