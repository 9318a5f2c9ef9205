"""tuner node: the ask/tell CMA-ES loop on demonstrations from topics and bags; publishes θ.

Thin: parameters -> ``SessionConfig``; demo messages -> ``msg_adapters.demos`` ->
``dlmioc_ros.tuning_session.TuningSession`` (the ROS-free rules: admission, when to run, status,
report); generations are planned by planner nodes through ``RemotePlannerEvaluator`` (in-process
fallback) or in this process.

Threads: the executor spins this node in the main thread (subscriptions only enqueue); the tuning
loop runs in a worker thread, because a generation blocks until the planners have answered.

Frames: sketches (``nav_msgs/Path``), grasp points (``PointStamped``) and ``scene`` markers must be
in ``world_frame`` (read-only parameter, default ``world``; '' is read as it, as the planner does);
a message in another frame is logged naming both frames, counted (``dropped_sketch``,
``dropped_grasp``, ``dropped_scene``, …) and dropped.  Demo trajectories are joint-space: no frame.

Best plans: after every generation in which ``Tuner.best`` changed, the tuner publishes, per demo
(in demo order), the plan of the best θ from that generation (``Tuner.best_plans``, from any
evaluator) on ``tuner/best_plans`` — a JointTrajectory whose ``header.frame_id`` is the demo key —
and right after it the plan's end-effector trace on ``tuner/best_paths`` — a ``nav_msgs/Path`` in
``world_frame`` (so RViz can draw it).  A plan and its path share ``header.stamp``, unique per demo
(the publication time plus the demo's index in ns): that stamp pairs a path with its demo key.
Demos whose best plan failed get neither.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path as PathMsg
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning import Demonstration, ProcessPoolEvaluator, SerialEvaluator
from dlmioc_ros.learning.dispatch import DispatchOptions, EvaluationCancelled
from dlmioc_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    declare_model_parameters,
    declare_option,
    read_model_config,
    reject_non_finite,
    run_node,
)
from dlmioc_ros.nodes.remote_evaluator import RemotePlannerEvaluator
from dlmioc_ros.planning import GraspObject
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


def read_config(node: Node) -> SessionConfig:
    """Declare the parameters (model, ``TUNER_NODE_OPTIONS``, ``TRAINING_OPTIONS``) and read them."""
    declare_model_parameters(node)
    for spec in (*TUNER_NODE_OPTIONS, *TRAINING_OPTIONS):
        declare_option(node, spec)
    values = {spec.name: node.get_parameter(spec.name).value for spec in TRAINING_OPTIONS}
    training = TrainingConfig(**{**values, "domain": tuple(float(v) for v in values["domain"])})
    return SessionConfig.from_values(
        {s.name: node.get_parameter(s.name).value for s in TUNER_NODE_OPTIONS}, training
    )


class TunerNode(Node):
    """Runs a ``TuningSession``; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("tuner", **kwargs)
        self.config = read_config(self)
        self.model_config = read_model_config(self)
        self.add_on_set_parameters_callback(lambda params: reject_non_finite(params))  # ranges: descriptors
        spec = self.model_config.spec
        self.model = spec.build_model()
        self.space = self.model_config.parameter_space(self.model.joint_names)
        self.types = rclpy_types()
        self._stop = threading.Event()
        self._scene: tuple = ()
        self._grasp_object: GraspObject | None = None  # from the latest scene
        self._q_current: np.ndarray | None = None
        self._published_theta: np.ndarray | None = None
        self.evaluator = self._make_evaluator()
        cfg = self.config
        demos, errors = (
            load_bag_demos(cfg.bags, self.model, world_frame=cfg.world_frame) if cfg.bags else ({}, [])
        )
        self.session = TuningSession(
            cfg,
            model=self.model,
            space=self.space,
            evaluator=self.evaluator,
            demos=demos,
            log=self.get_logger().info,
        )
        for error in errors:
            self._drop("bag", error)
        self.theta_pub = self.create_publisher(Float64MultiArray, "theta", LATCHED_QOS)
        self.progress_pub = self.create_publisher(DiagnosticArray, "tuner/progress", RELIABLE_QOS)
        self.best_plan_pub = self.create_publisher(JointTrajectory, "tuner/best_plans", RELIABLE_QOS)
        self.best_path_pub = self.create_publisher(PathMsg, "tuner/best_paths", RELIABLE_QOS)
        self.status_pub = self.create_publisher(
            DiagnosticArray, "tuner/status", LATCHED_QOS
        )  # the latest state counts
        self.create_timer(cfg.status_period, self._publish_status)
        self.create_subscription(MarkerArray, "scene", self._on_scene, LATCHED_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, SENSOR_QOS)
        for kind, msg_type, convert in (
            ("trajectory", JointTrajectory, self._trajectory_demo),
            ("sketch", PathMsg, self._sketch_demo),
            ("grasp", PointStamped, self._grasp_demo),
        ):
            for temporary in (False, True):
                topic = f"demos/{'temporary/' if temporary else ''}{kind}"
                self.create_subscription(
                    msg_type, topic, self._demo_callback(kind, temporary, convert), RELIABLE_QOS
                )
        self._publish_theta()
        self.get_logger().info(
            f"tuner ready: d = {self.space.dim} ({', '.join(self.space.names)}), "
            f"{len(self.tuner.demos)} train demos, {len(self.session.test)} held out, "
            f"evaluator {cfg.evaluator}, generation {self.tuner.generation}"
        )
        self._thread = threading.Thread(target=self._loop, name="tuner-loop", daemon=True)
        self._thread.start()

    def _make_evaluator(self) -> Any:
        cfg, spec = self.config, self.model_config.spec
        fallback = SerialEvaluator(spec.build_optimizer())
        if cfg.evaluator == "inprocess":
            return ProcessPoolEvaluator(spec, workers=cfg.workers) if cfg.workers > 1 else fallback
        options = DispatchOptions(
            job_timeout=cfg.job_timeout,
            heartbeat_timeout=cfg.heartbeat_timeout,
            planner_wait=cfg.planner_wait,
        )
        return RemotePlannerEvaluator(
            self, spec=spec, joint_names=self.model.joint_names, fallback=fallback, options=options
        )

    @property
    def tuner(self) -> Any:
        return self.session.tuner

    @property
    def done(self) -> Any:
        """Set when the tuning loop has ended (``threading.Event``)."""
        return self.session.done

    @property
    def dropped(self) -> dict[str, int]:
        """Dropped inputs by reason (a copy)."""
        return self.session.dropped

    # ------------------------------------------------------------------ inputs (convert and queue)
    def _drop(self, reason: str, error: str) -> None:
        self.session.drop(reason)
        self.get_logger().error(f"dropped {reason}: {error}")

    def _expected_frame(self, frame: str) -> str:
        # '' is read as the world frame (the planner's rule); any other frame must be the world frame.
        return "" if frame == "" else self.config.world_frame

    def _on_scene(self, msg: MarkerArray) -> None:
        try:
            first = next((m.header.frame_id for m in msg.markers if m.action == 0), "")  # 0 = ADD
            scene = marker_array_scene(msg, expected_frame=self._expected_frame(first))
            self._scene, self._grasp_object = scene.obstacles, scene.grasp_object
        except DlmiocError as err:
            self._drop("scene", str(err))

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            self._q_current = joint_state_positions(msg, self.model.joint_names)
        except DlmiocError as err:
            self._drop("joint_state", str(err))

    def _demo_callback(
        self, kind: str, temporary: bool, convert: Callable[[Any, str, str], Demonstration]
    ) -> Callable:
        def callback(msg: Any) -> None:
            reason = f"temporary_{kind}" if temporary else kind
            try:
                key = ("advice/" if temporary else "topic/") + demo_key(msg)
                demo = convert(msg, key, reason)
            except DlmiocError as err:
                self._drop(reason, str(err))
                return
            if demo is not None:
                self.session.submit(key, demo, temporary=temporary)

        return callback

    def _trajectory_demo(self, msg: JointTrajectory, key: str, reason: str) -> Demonstration:
        return joint_trajectory_demo(msg, self.model, obstacles=self._scene, label=key)

    def _sketch_demo(self, msg: PathMsg, key: str, reason: str) -> Demonstration | None:
        if self._q_current is None:
            self._drop("sketch", "no joint_states received yet: a sketch starts at the current configuration")
            return None
        return sketch_demo(
            msg,
            self._q_current,
            self.model,
            obstacles=self._scene,
            label=key,
            expected_frame=self._expected_frame(msg.header.frame_id),
        )

    def _grasp_demo(self, msg: PointStamped, key: str, reason: str) -> Demonstration | None:
        if self._q_current is None:
            self._drop(
                reason, "no joint_states received yet: a grasp demo starts at the current configuration"
            )
            return None
        if self._grasp_object is None:
            self._drop(
                reason,
                f"the scene has no grasp object (a '{GRASP_OBJECT_NS}' marker): "
                "a grasp point needs the object it is on",
            )
            return None
        return grasp_demo(
            msg,
            self._q_current,
            self.model,
            grasp_object=self._grasp_object,
            obstacles=self._scene,
            label=key,
            expected_frame=self._expected_frame(msg.header.frame_id),
        )

    # ------------------------------------------------------------------ the loop (worker thread)
    def _loop(self) -> None:
        session = self.session
        try:
            while not self._stop.is_set():
                weight = float(self.get_parameter("temporary_weight").value)
                half_life = float(self.get_parameter("temporary_half_life").value)
                for kind, problem in session.admit_queued(advice_weight=weight, advice_half_life=half_life):
                    if problem:
                        self.get_logger().error(f"dropped {kind}: {problem}")
                if session.generations_done:
                    break
                if not session.enough_demos:
                    self._stop.wait(0.2)
                    continue
                record = session.run_generation()
                self.progress_pub.publish(
                    diagnostics(
                        "tuner",
                        session.progress_values(record),
                        self.types,
                        message=f"generation {record.generation}",
                    )
                )
                self.get_logger().info(session.progress_line(record))
                self._publish_theta()
                if session.best_changed_in(record):
                    self._publish_best_plans()
            if not self._stop.is_set():
                session.finish()  # θ stays latched while the node lives
        except EvaluationCancelled as err:
            # Shutdown during a generation: the half-scored generation is dropped, everything
            # told to CMA-ES before it (and the published θ) stands.
            self.get_logger().info(f"tuning stopped during generation {self.tuner.generation}: {err}")
        except Exception as err:  # the loop must never die silently
            session.failure = f"{type(err).__name__}: {err}"
            self.get_logger().fatal(f"tuning loop stopped: {session.failure}")
            raise
        finally:
            session.done.set()
            if not self._stop.is_set():
                # The final state goes out now, not at the next status tick, and is acknowledged by
                # its subscribers before an exit_when_done shutdown can take it with the process.
                self._publish_status()
                self.status_pub.wait_for_all_acked(Duration(seconds=5.0))
                if self.config.exit_when_done:
                    self.context.try_shutdown()

    # ------------------------------------------------------------------ outputs
    def _publish_theta(self) -> None:
        best = self.tuner.best
        if best is None or (
            self._published_theta is not None and np.array_equal(self._published_theta, best.theta)
        ):
            return
        self.theta_pub.publish(theta_to_multiarray(best.theta, self.space.names, self.types))
        self._published_theta = best.theta.copy()
        self.get_logger().info(f"published θ (loss {best.loss:.5g}, generation {best.generation})")

    def status_values(self) -> dict[str, object]:
        """The key/values of ``tuner/status`` (``TuningSession.status_values``)."""
        return self.session.status_values()

    def _publish_status(self) -> None:
        values = self.session.status_values()
        stamp = self.get_clock().now().nanoseconds * 1e-9
        self.status_pub.publish(
            diagnostics("tuner", values, self.types, message=str(values["state"]), stamp=stamp)
        )

    def _publish_best_plans(self) -> None:
        """Each best plan (frame_id = demo key) and its end-effector path, paired by a unique stamp."""
        now = self.get_clock().now().nanoseconds
        for k, (key, (trajectory, dt)) in enumerate(self.tuner.best_plans.items()):
            stamp = self.types.Time(sec=(now + k) // 10**9, nanosec=(now + k) % 10**9)
            names = self.model.joint_names
            plan = trajectory_to_joint_trajectory(
                trajectory, dt, names, self.types, stamp=stamp, frame_id=key
            )
            ee = self.model.end_effector_positions(trajectory)
            self.best_plan_pub.publish(plan)
            self.best_path_pub.publish(points_to_path(ee, self.config.world_frame, self.types, stamp=stamp))

    def destroy_node(self) -> None:
        self._stop.set()
        if hasattr(self, "evaluator") and hasattr(self.evaluator, "cancel"):
            self.evaluator.cancel()  # the executor no longer spins: no planner answer can arrive
        if hasattr(self, "_thread") and self._thread.is_alive():
            self._thread.join(timeout=30.0)
        if hasattr(self, "evaluator"):
            self.evaluator.close()
        super().destroy_node()


def main(args: Sequence[str] | None = None) -> int:
    return run_node(TunerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
