"""tuner node: the ask/tell CMA-ES loop on demonstrations from topics and bags; publishes θ.

Thin: parameters -> ``TunerNodeConfig``; demo messages -> ``msg_adapters.demos`` -> the learning
core's ``Tuner`` (via ``dlmioc_ros.training``); generations are planned by planner nodes through
``RemotePlannerEvaluator`` (in-process fallback) or in this process.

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

import math
import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from nav_msgs.msg import Path as PathMsg
from rcl_interfaces.msg import SetParametersResult
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.nodes.errors import NodeConfigError
from dlmioc_ros.learning import Demonstration, LearningError, ProcessPoolEvaluator, SerialEvaluator
from dlmioc_ros.nodes.common import (
    LATCHED_QOS,
    RELIABLE_QOS,
    SENSOR_QOS,
    ModelConfig,
    declare_model_parameters,
    declare_option,
    read_model_config,
    reject_non_finite,
    run_node,
)
from dlmioc_ros.learning.dispatch import DispatchOptions, EvaluationCancelled
from dlmioc_ros.nodes.remote_evaluator import RemotePlannerEvaluator
from dlmioc_ros.options import OptionError, OptionSpec, check_all
from dlmioc_ros.planning import GraspObject
from dlmioc_ros.training import (
    TRAINING_OPTIONS,
    TrainingConfig,
    format_table,
    open_tuner,
    split_for_session,
    write_report,
)
from msg_adapters.bag_demos import load_bag_demos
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
from msg_adapters.demos import demo_key, grasp_demo, joint_trajectory_demo, sketch_demo

__all__ = ["TunerNode", "TunerNodeConfig", "main"]

_EVALUATORS = ("remote", "inprocess")

TUNER_NODE_OPTIONS: tuple[OptionSpec, ...] = (
    OptionSpec("bags", [], "bag directories or folders of bags replayed as demos at start", items=str),
    OptionSpec("output_dir", "", "results folder (result.yaml, history.csv, PNGs); empty = no report"),
    OptionSpec(
        "checkpoint",
        "",
        "checkpoint file, resumed from if present; empty = <output_dir>/checkpoint.pkl or none",
    ),
    OptionSpec(
        "max_generations", 0, "stop after this many generations in total; 0 = run for ever", 0, 1_000_000
    ),
    OptionSpec("min_demos", 1, "start the generations once this many demos are in", 1, 100_000),
    OptionSpec(
        "evaluator",
        "remote",
        "remote (planner nodes, in-process fallback) or inprocess",
        choices=_EVALUATORS,
        constraints="remote or inprocess",
    ),
    OptionSpec("workers", 1, "processes of the in-process evaluator", 1, 256),
    OptionSpec(
        "job_timeout", DispatchOptions.job_timeout, "s before a remote plan is re-dispatched", 0.1, 3600.0
    ),
    OptionSpec(
        "heartbeat_timeout",
        DispatchOptions.heartbeat_timeout,
        "s without heartbeat or result after which a planner is "
        "gone (the floor: a planner whose messages arrive late gets 4x its longest recent gap)",
        0.1,
        600.0,
    ),
    OptionSpec("planner_wait", 2.0, "s a generation waits for a first planner", 0.0, 600.0),
    OptionSpec("exit_when_done", False, "shut down after max_generations and the report"),
    OptionSpec(
        "world_frame",
        "world",
        "frame of sketches, grasp points, scene markers and best paths ('' is read as this frame)",
    ),
    OptionSpec("status_period", 1.0, "seconds between tuner/status messages", 0.05, 60.0),
)
"""The tuner node's own parameters (the session ones are ``training.TRAINING_OPTIONS``)."""


@dataclass(frozen=True)
class TunerNodeConfig:
    """The tuner node's parameters, validated.

    Attributes:
        model: arm, planner options and θ layout (shared with the planner nodes).
        training: loss weights, CMA setup, seed, held-out share, advice decay.
        bags: bag directories (or folders of bags) replayed as permanent demos at start.
        output_dir: results folder (result.yaml, history.csv, PNGs); None = no report.
        checkpoint: checkpoint file; resumed from when it exists; None = no checkpoints.
        max_generations: stop after this many generations in total (0 = run for ever).
        min_demos: generations start once this many demos are in.
        evaluator: ``remote`` (planner nodes, in-process fallback) or ``inprocess``.
        workers: processes of the in-process evaluator (1 = this process).
        job_timeout: s before a remote plan is re-dispatched.
        heartbeat_timeout: s without heartbeat after which a planner counts as dead.
        planner_wait: s a generation waits for a first planner before using the fallback.
        exit_when_done: shut down after ``max_generations`` (and the report).
        world_frame: frame of sketches, grasp points, scene markers and best paths.
        status_period: s between ``tuner/status`` messages.
    """

    model: ModelConfig
    training: TrainingConfig
    bags: tuple[str, ...]
    output_dir: Path | None
    checkpoint: Path | None
    max_generations: int
    min_demos: int
    evaluator: str
    workers: int
    job_timeout: float
    heartbeat_timeout: float
    planner_wait: float
    exit_when_done: bool
    world_frame: str = "world"
    status_period: float = 1.0

    def __post_init__(self) -> None:
        try:
            check_all(
                TUNER_NODE_OPTIONS,
                {
                    spec.name: getattr(self, spec.name)
                    for spec in TUNER_NODE_OPTIONS
                    if spec.name not in ("output_dir", "checkpoint")
                },
            )
        except OptionError as err:
            raise NodeConfigError(f"parameter {err}") from err
        if not self.world_frame.strip():
            raise NodeConfigError("parameter world_frame must not be empty")


def _declare_parameters(node: Node) -> None:
    declare_model_parameters(node)
    for spec in TUNER_NODE_OPTIONS:
        declare_option(node, spec)
    for spec in TRAINING_OPTIONS:
        declare_option(node, spec)


def read_config(node: Node) -> TunerNodeConfig:
    get = lambda name: node.get_parameter(name).value  # noqa: E731
    values = {spec.name: get(spec.name) for spec in TRAINING_OPTIONS}
    values["domain"] = tuple(float(v) for v in values["domain"])
    training = TrainingConfig(**values)
    output = Path(get("output_dir")).expanduser() if get("output_dir") else None
    checkpoint = (
        Path(get("checkpoint")).expanduser()
        if get("checkpoint")
        else (output / "checkpoint.pkl" if output else None)
    )
    return TunerNodeConfig(
        model=read_model_config(node),
        training=training,
        bags=tuple(get("bags") or ()),
        output_dir=output,
        checkpoint=checkpoint,
        max_generations=int(get("max_generations")),
        min_demos=int(get("min_demos")),
        evaluator=str(get("evaluator")),
        workers=int(get("workers")),
        job_timeout=float(get("job_timeout")),
        heartbeat_timeout=float(get("heartbeat_timeout")),
        planner_wait=float(get("planner_wait")),
        exit_when_done=bool(get("exit_when_done")),
        world_frame=str(get("world_frame")),
        status_period=float(get("status_period")),
    )


class TunerNode(Node):
    """Runs the tuner; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("tuner", **kwargs)
        _declare_parameters(self)
        self.config = read_config(self)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        cfg = self.config
        spec = cfg.model.spec
        self.model = spec.build_model()
        self.space = cfg.model.parameter_space(self.model.joint_names)
        self.types = rclpy_types()
        self._stop = threading.Event()
        self._inbox: queue.Queue[tuple[str, str, Demonstration]] = queue.Queue()
        self._lock = threading.Lock()
        self._scene: tuple = ()
        self._grasp_object: GraspObject | None = None  # from the latest scene
        self._q_current: np.ndarray | None = None
        self.dropped: dict[str, int] = {}
        self._published_theta: np.ndarray | None = None
        self.done = threading.Event()
        self._failed = ""  # why the tuning loop died, if it did

        fallback = SerialEvaluator(spec.build_optimizer())
        if cfg.evaluator == "remote":
            self.evaluator = RemotePlannerEvaluator(
                self,
                spec=spec,
                joint_names=self.model.joint_names,
                fallback=fallback,
                options=DispatchOptions(
                    job_timeout=cfg.job_timeout,
                    heartbeat_timeout=cfg.heartbeat_timeout,
                    planner_wait=cfg.planner_wait,
                ),
            )
        else:
            self.evaluator = ProcessPoolEvaluator(spec, workers=cfg.workers) if cfg.workers > 1 else fallback

        demos, errors = (
            load_bag_demos(cfg.bags, self.model, world_frame=cfg.world_frame) if cfg.bags else ({}, [])
        )
        for error in errors:
            self._drop("bag", error)
        self.train, self.test = split_for_session(cfg.training, demos)
        self.tuner = open_tuner(
            cfg.training,
            model=self.model,
            space=self.space,
            evaluator=self.evaluator,
            demos=self.train,
            checkpoint=cfg.checkpoint,
            log=self.get_logger().info,
        )
        if self.tuner.best is not None:
            self._published_theta = None  # republish the resumed best below

        self.theta_pub = self.create_publisher(Float64MultiArray, "theta", LATCHED_QOS)
        self.progress_pub = self.create_publisher(DiagnosticArray, "tuner/progress", RELIABLE_QOS)
        self.best_plan_pub = self.create_publisher(JointTrajectory, "tuner/best_plans", RELIABLE_QOS)
        self.best_path_pub = self.create_publisher(PathMsg, "tuner/best_paths", RELIABLE_QOS)
        # Between generations (and before the first) progress says nothing: status shows what the
        # node is waiting for and what it dropped, every status_period.
        self.status_pub = self.create_publisher(
            DiagnosticArray, "tuner/status", LATCHED_QOS
        )  # the latest state counts
        self.create_timer(cfg.status_period, self._publish_status)
        self.create_subscription(MarkerArray, "scene", self._on_scene, LATCHED_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, SENSOR_QOS)
        self.create_subscription(
            JointTrajectory, "demos/trajectory", lambda m: self._on_trajectory(m, False), RELIABLE_QOS
        )
        self.create_subscription(PathMsg, "demos/sketch", lambda m: self._on_sketch(m, False), RELIABLE_QOS)
        self.create_subscription(
            JointTrajectory,
            "demos/temporary/trajectory",
            lambda m: self._on_trajectory(m, True),
            RELIABLE_QOS,
        )
        self.create_subscription(
            PathMsg, "demos/temporary/sketch", lambda m: self._on_sketch(m, True), RELIABLE_QOS
        )
        self.create_subscription(
            PointStamped, "demos/grasp", lambda m: self._on_grasp(m, False), RELIABLE_QOS
        )
        self.create_subscription(
            PointStamped, "demos/temporary/grasp", lambda m: self._on_grasp(m, True), RELIABLE_QOS
        )
        self._publish_theta()
        self.get_logger().info(
            f"tuner ready: d = {self.space.dim} ({', '.join(self.space.names)}), "
            f"{len(self.tuner.demos)} train demos, "
            f"{len(self.test)} held out, evaluator {cfg.evaluator}, generation {self.tuner.generation}"
        )
        self._thread = threading.Thread(target=self._loop, name="tuner-loop", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ parameters
    def _on_set_parameters(self, params: Sequence[rclpy.parameter.Parameter]) -> SetParametersResult:
        # Only the advice settings are writable; their FloatingPointRanges bound them, this adds NaN.
        return reject_non_finite(params)

    def _advice(self) -> tuple[float, float]:
        return float(self.get_parameter("temporary_weight").value), float(
            self.get_parameter("temporary_half_life").value
        )

    # ------------------------------------------------------------------ inputs (enqueue only)
    def _drop(self, reason: str, error: str) -> None:
        with self._lock:
            self.dropped[reason] = self.dropped.get(reason, 0) + 1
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

    def _on_trajectory(self, msg: JointTrajectory, temporary: bool) -> None:
        try:
            key = ("advice/" if temporary else "topic/") + demo_key(msg)
            demo = joint_trajectory_demo(msg, self.model, obstacles=self._scene, label=key)
        except DlmiocError as err:
            self._drop("temporary_trajectory" if temporary else "trajectory", str(err))
            return
        self._inbox.put(("temporary" if temporary else "permanent", key, demo))

    def _on_sketch(self, msg: PathMsg, temporary: bool) -> None:
        if self._q_current is None:
            self._drop("sketch", "no joint_states received yet: a sketch starts at the current configuration")
            return
        try:
            key = ("advice/" if temporary else "topic/") + demo_key(msg)
            demo = sketch_demo(
                msg,
                self._q_current,
                self.model,
                obstacles=self._scene,
                label=key,
                expected_frame=self._expected_frame(msg.header.frame_id),
            )
        except DlmiocError as err:
            self._drop("temporary_sketch" if temporary else "sketch", str(err))
            return
        self._inbox.put(("temporary" if temporary else "permanent", key, demo))

    def _on_grasp(self, msg: PointStamped, temporary: bool) -> None:
        reason = "temporary_grasp" if temporary else "grasp"
        if self._q_current is None:
            self._drop(
                reason, "no joint_states received yet: a grasp demo starts at the current configuration"
            )
            return
        if self._grasp_object is None:
            self._drop(
                reason,
                f"the scene has no grasp object (a '{GRASP_OBJECT_NS}' marker): "
                "a grasp point needs the object it is on",
            )
            return
        try:
            key = ("advice/" if temporary else "topic/") + demo_key(msg)
            demo = grasp_demo(
                msg,
                self._q_current,
                self.model,
                grasp_object=self._grasp_object,
                obstacles=self._scene,
                label=key,
                expected_frame=self._expected_frame(msg.header.frame_id),
            )
        except DlmiocError as err:
            self._drop(reason, str(err))
            return
        self._inbox.put(("temporary" if temporary else "permanent", key, demo))

    # ------------------------------------------------------------------ the loop (worker thread)
    def _take_inbox(self) -> None:
        while True:
            try:
                kind, key, demo = self._inbox.get_nowait()
            except queue.Empty:
                return
            try:
                if key in self.tuner.demos:
                    raise LearningError(f"demo {key} is already in use")
                if kind == "temporary":
                    weight, half_life = self._advice()
                    self.tuner.add_temporary_demo(demo, key=key, weight=weight, half_life=half_life)
                else:
                    self.tuner.add_demo(demo, key=key)
                self.get_logger().info(f"added {kind} demo {key}; {len(self.tuner.demos)} demos in use")
            except DlmiocError as err:
                self._drop(kind, f"{key}: {err}")

    def _loop(self) -> None:
        cfg = self.config
        try:
            while not self._stop.is_set():
                self._take_inbox()
                if cfg.max_generations and self.tuner.generation >= cfg.max_generations:
                    break
                if len(self.tuner.demos) < cfg.min_demos:
                    self._stop.wait(0.2)
                    continue
                record = self.tuner.run_generation()
                self._publish_progress(record)
                self._publish_theta()
                if self.tuner.best is not None and self.tuner.best.generation == record.generation:
                    self._publish_best_plans()  # the best changed in this generation
            if not self._stop.is_set():
                self._finish()
        except EvaluationCancelled as err:
            # Shutdown during a generation: the half-scored generation is dropped, everything
            # told to CMA-ES before it (and the published θ) stands.
            self.get_logger().info(f"tuning stopped during generation {self.tuner.generation}: {err}")
        except Exception as err:  # the loop must never die silently
            self._failed = f"{type(err).__name__}: {err}"
            self.get_logger().fatal(f"tuning loop stopped: {self._failed}")
            raise
        finally:
            self.done.set()
            if not self._stop.is_set():
                # The final state goes out now, not at the next status tick, and is acknowledged by
                # its subscribers before an exit_when_done shutdown can take it with the process.
                self._publish_status()
                self.status_pub.wait_for_all_acked(Duration(seconds=5.0))
            if cfg.exit_when_done and not self._stop.is_set():
                self.context.try_shutdown()

    def _finish(self) -> None:
        result = self.tuner.result()
        self.get_logger().info(
            f"done: {result.generations} generations, {result.evaluations} plans, {result.failed_plans} "
            f"failed, best loss {result.loss:.5g}"
        )
        if result.theta is not None:
            for name, value in zip(result.names, result.theta):
                self.get_logger().info(f"  θ {name:<32} {value:8.3f}  raw {result.raw_weights[name]:.4g}")
        if self.config.output_dir is not None:
            paths, table = write_report(
                self.tuner,
                config=self.config.training,
                test_demos=self.test,
                evaluator=self.evaluator,
                output_dir=self.config.output_dir,
            )
            if table is not None:
                for line in format_table(table).splitlines():
                    self.get_logger().info(line)
            for label, path in paths.items():
                self.get_logger().info(f"{label}: {path}")
        # θ stays latched while the node lives; tuner/status says "finished" right after this line.
        self.get_logger().info("tuning finished")

    # ------------------------------------------------------------------ outputs
    def _publish_theta(self) -> None:
        best = self.tuner.best
        if best is None:
            return
        if self._published_theta is not None and np.array_equal(self._published_theta, best.theta):
            return
        self.theta_pub.publish(theta_to_multiarray(best.theta, self.space.names, self.types))
        self._published_theta = best.theta.copy()
        self.get_logger().info(f"published θ (loss {best.loss:.5g}, generation {best.generation})")

    def status_values(self) -> dict[str, object]:
        """The key/values of ``tuner/status`` (read from the executor thread: plain reads only)."""
        demos = len(self.tuner.demos)
        if self.done.is_set():
            state = "failed" if self._failed else "finished"
        elif demos + self._inbox.qsize() < self.config.min_demos:
            state = "waiting_for_demos"
        else:
            state = "tuning"
        best = self.tuner.best
        with self._lock:
            dropped = dict(self.dropped)
        return {
            "state": state,
            "generation": self.tuner.generation,
            "demos": demos,
            "min_demos": self.config.min_demos,
            "queued_demos": self._inbox.qsize(),
            "temporary_demos": len(self.tuner.temporary_demos),
            "best_loss": math.inf if best is None else best.loss,
            **{f"dropped_{k}": v for k, v in sorted(dropped.items())},
        }

    def _publish_status(self) -> None:
        values = self.status_values()
        self.status_pub.publish(
            diagnostics(
                "tuner",
                values,
                self.types,
                message=str(values["state"]),
                stamp=self.get_clock().now().nanoseconds * 1e-9,
            )
        )

    def _publish_progress(self, record: Any) -> None:
        stats = getattr(self.evaluator, "last_batch", {}) or {}
        with self._lock:
            dropped = dict(self.dropped)
        values = {
            "generation": record.generation,
            "best_loss": record.best_loss,
            "median_loss": record.median_loss,
            "best_so_far": record.best_so_far,
            "evaluations": record.evaluations,
            "demos": record.demos,
            "temporary_demos": len(self.tuner.temporary_demos),
            "failed_plans": record.failed_plans,
            "sigma": record.sigma,
            "wall_time": record.wall_time,
            **{f"dropped_{k}": v for k, v in dropped.items()},
            **{f"remote_{k}": v for k, v in stats.items() if isinstance(v, (int, float, str))},
        }
        self.progress_pub.publish(
            diagnostics("tuner", values, self.types, message=f"generation {record.generation}")
        )
        self.get_logger().info(
            f"generation {record.generation}: best {record.best_loss:.5g}, median {record.median_loss:.5g}, "
            f"best so far {record.best_so_far:.5g}, {record.evaluations} plans, {record.demos} demos "
            f"({len(self.tuner.temporary_demos)} temporary), {record.failed_plans} failed, "
            f"{record.wall_time:.2f} s"
        )

    def _publish_best_plans(self) -> None:
        """Each best plan (frame_id = demo key) and its end-effector path, paired by a unique stamp."""
        now = self.get_clock().now().nanoseconds
        for k, (key, (trajectory, dt)) in enumerate(self.tuner.best_plans.items()):
            ns = now + k
            stamp = self.types.Time(sec=ns // 10**9, nanosec=ns % 10**9)
            plan = trajectory_to_joint_trajectory(
                trajectory, dt, self.model.joint_names, self.types, stamp=stamp, frame_id=key
            )
            path = points_to_path(
                self.model.end_effector_positions(trajectory),
                self.config.world_frame,
                self.types,
                stamp=stamp,
            )
            self.best_plan_pub.publish(plan)
            self.best_path_pub.publish(path)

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
