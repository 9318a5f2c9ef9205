"""demo_recorder: joint states → demonstrations, each saved to its own closed bag, then announced.

    ros2 run dlmioc_ros demo_recorder --ros-args -p output_dir:=/data/demos/session1

Subscribes ``joint_states`` (sensor_msgs/JointState, SENSOR QoS; joints matched by name, extra
joints ignored) and ``scene`` (visualization_msgs/MarkerArray, LATCHED; its markers must be in
``world_frame``, an empty frame id counts as it — the recorder does not transform).  Cuts demos
rest-to-rest (``auto_segment``) or between the ``~/start_recording`` and ``~/stop_recording``
Trigger services (``dlmioc_ros.recording.DemoSegmenter``).  Every finished demo is first written
to its own rosbag2 directory ``<output_dir>/demo_NNNN/`` (``/scene`` + ``/demos/trajectory``,
closed and fsynced: it survives a SIGKILL from then on), then published on ``demos/trajectory``
(RELIABLE; ``header.stamp`` = its first sample's stamp, the demo key), then logged.
``demo_recorder/status`` (DiagnosticArray) reports the state, demos saved and every dropped
sample by reason, each ``status_period`` seconds and after each demo.

Bad input is logged (throttled), counted in the status and dropped; the node keeps running.  A
JointState with NaN/inf, missing joints or mismatched lengths is dropped (``dropped/<reason>``),
and so is one whose positions leave the model's joint limits by more than
``learning.demos.DEFAULT_LIMIT_TOLERANCE`` (0.05 rad; ``dropped/out_of_limits``): the tuner would
reject a demo containing it.  Only the sample is dropped, a segment in progress goes on (the
segmenter bridges the hole by a straight line, which stays within the limits); if the arm stays
beyond its limits for longer than ``max_gap``, the first sample back inside them aborts the
segment like any other gap (``segmenter/gap``).  A scene in another frame than ``world_frame`` (or
otherwise invalid) is dropped and counted (``bad_scenes``); the previous scene stays in use.

Sample times are the JointState header stamps (the receive time when a stamp is zero).  Bags are
written by one worker thread, in order, so a slow disk never stalls segmentation; demos cut before
a SIGTERM / Ctrl-C are still saved on the way out, and so is a manual recording still running (an
automatic segment still in motion is not).

Parameters: the shared model ones (``declare_model_parameters``; the joint names come from the
model) plus those declared in :func:`declare_recorder_parameters`.  Segmentation thresholds and
``auto_segment`` may change at runtime; NaN, out-of-range and inconsistent values (e.g.
``rest_speed >= move_speed``) are rejected.
"""

from __future__ import annotations

import datetime
import math
import sys
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray
from diagnostic_msgs.msg import DiagnosticArray

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.nodes.errors import NodeConfigError
from dlmioc_ros.learning.demos import DEFAULT_LIMIT_TOLERANCE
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
from dlmioc_ros.planning.scene import Obstacle
from dlmioc_ros.recording import OPTION_RANGES, DemoSegmenter, RecordedDemo, RecordingError, SegmenterOptions
from msg_adapters.bags import STORAGES, DemoBagWriter, demo_to_joint_trajectory
from msg_adapters import (
    AdapterError,
    check_joint_limits,
    diagnostics,
    joint_state_positions,
    marker_array_obstacles,
    rclpy_types,
)
from msg_adapters.geometry import ADD

__all__ = [
    "DemoRecorderNode",
    "RecorderConfig",
    "declare_recorder_parameters",
    "main",
    "read_recorder_config",
]

NODE_NAME = "demo_recorder"
STATUS_NAME = "demo_recorder"
DEFAULT_ROOT = "~/.dlmioc_ros/demos"
DEFAULT_FRAME = "world"  # default world_frame, as in the planner

# Parameter name -> SegmenterOptions field (same names) that may change at runtime.
_OPTION_NAMES = tuple(f.name for f in fields(SegmenterOptions))
_DESCRIPTIONS = {
    "auto_segment": "cut demos rest-to-rest automatically (the Trigger services always work)",
    "move_speed": "filtered joint speed (rad/s, norm over joints) above which a motion starts",
    "rest_speed": "joint speed (rad/s) below which the arm rests; must be < move_speed",
    "rest_duration": "seconds below rest_speed that end a motion",
    "min_duration": "shortest accepted motion in s (leaving rest -> coming to rest)",
    "min_path": "shortest accepted joint-space path length in rad",
    "max_gap": "longest time in s between joint states; a longer gap aborts the demo",
    "pre_roll": "seconds of rest kept before a motion",
    "post_roll": "seconds of rest kept after a motion (<= rest_duration)",
    "filter_time_constant": "time constant in s of the joint-velocity low-pass (0: none)",
    "max_samples": "most joint states in one demo; longer demos are aborted",
    "max_points": "most points of a published/bagged demo (resampled along its joint-space path)",
}
# SENSOR_QOS (best effort, volatile: matches any joint-state publisher) with a deep queue: 1 s of a
# 1 kHz driver, 10 s at 100 Hz, so that a scheduling hiccup of the recorder on a loaded machine
# does not drop samples (a run of lost samples longer than max_gap aborts the demo).
JOINT_STATE_QOS = QoSProfile(
    history=SENSOR_QOS.history,
    depth=1000,
    reliability=SENSOR_QOS.reliability,
    durability=SENSOR_QOS.durability,
)
_WARN_PERIOD = 2.0  # s between warnings about the same kind of bad input
# Reasons a JointState is dropped before it reaches the segmenter.
_MESSAGE_DROPS = ("missing_joints", "wrong_length", "non_finite", "malformed", "out_of_limits")
# rad beyond a joint limit still recorded: the tuner's own tolerance, so that it never drops a demo
# the recorder announced (resampling interpolates between recorded points, staying inside the box).
LIMIT_TOLERANCE = DEFAULT_LIMIT_TOLERANCE


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's parameters, validated.

    Attributes:
        model: model/planner parameters (only the joint names matter to the recorder).
        output_dir: directory the demo bags go into (created if missing).
        storage: ``'mcap'`` or ``'sqlite3'``.
        segmenter: segmentation options.
        status_period: seconds between status messages.
        world_frame: frame the scene markers must be in ('' counts as it); the bagged scene's frame.
    """

    model: ModelConfig
    output_dir: Path
    storage: str
    segmenter: SegmenterOptions
    status_period: float
    world_frame: str = DEFAULT_FRAME


def declare_recorder_parameters(node: Node) -> None:
    """The recorder's own parameters (besides the shared model ones)."""
    defaults = SegmenterOptions()
    declare(
        node,
        "output_dir",
        "",
        f"directory of the demo bags (demo_NNNN/ inside); empty = {DEFAULT_ROOT}/<YYYYmmdd-HHMMSS>",
        read_only=True,
    )
    declare(
        node,
        "storage",
        "mcap",
        "rosbag2 storage of the demo bags",
        read_only=True,
        constraints=" or ".join(STORAGES),
    )
    declare(
        node,
        "status_period",
        1.0,
        "seconds between demo_recorder/status messages",
        read_only=True,
        float_range=(0.05, 3600.0),
    )
    declare(
        node,
        "world_frame",
        DEFAULT_FRAME,
        "frame of the scene markers ('' is read as this frame; other frames are dropped); "
        "bagged with each demo",
        read_only=True,
    )
    for name in _OPTION_NAMES:
        default = getattr(defaults, name)
        if isinstance(default, bool):
            declare(node, name, default, _DESCRIPTIONS[name])
        elif isinstance(default, int):
            low, high = OPTION_RANGES[name]
            declare(node, name, default, _DESCRIPTIONS[name], int_range=(int(low), int(high)))
        else:
            declare(node, name, float(default), _DESCRIPTIONS[name], float_range=OPTION_RANGES[name])


def _segmenter_options(values: dict[str, Any]) -> SegmenterOptions:
    try:
        return SegmenterOptions(**{name: values[name] for name in _OPTION_NAMES})
    except RecordingError as err:
        raise NodeConfigError(f"parameter {err}") from err


def read_recorder_config(node: Node) -> RecorderConfig:
    """Read the recorder's parameters; raises ValueError naming the bad one."""
    get = lambda name: node.get_parameter(name).value  # noqa: E731 - tiny local accessor
    storage = str(get("storage"))
    if storage not in STORAGES:
        raise NodeConfigError(f"parameter storage must be one of {list(STORAGES)}, got {storage!r}")
    output = str(get("output_dir") or "").strip()
    if not output:
        output = f"{DEFAULT_ROOT}/{datetime.datetime.now().strftime('%Y%m%d-%H%M%S')}"
    period = float(get("status_period"))
    if not (math.isfinite(period) and period > 0):
        raise NodeConfigError(f"parameter status_period must be finite and > 0, got {period!r}")
    world = str(get("world_frame"))
    if not world.strip():
        raise NodeConfigError("parameter world_frame must not be empty")
    return RecorderConfig(
        model=read_model_config(node),
        output_dir=Path(output).expanduser(),
        storage=storage,
        segmenter=_segmenter_options({name: get(name) for name in _OPTION_NAMES}),
        status_period=period,
        world_frame=world,
    )


def _drop_reason(msg: Any, joint_names: Sequence[str]) -> str:
    """Why ``joint_state_positions`` rejected ``msg`` (one of ``_MESSAGE_DROPS``)."""
    try:
        names = list(msg.name)
        position = np.asarray(msg.position, dtype=float)
        lengths = {len(msg.velocity), len(msg.effort)}
    except (AttributeError, TypeError, ValueError):
        return "malformed"
    if any(name not in names for name in joint_names):
        return "missing_joints"
    if position.shape != (len(names),) or not lengths <= {0, len(names)}:
        return "wrong_length"
    if not np.all(np.isfinite(position[[names.index(n) for n in joint_names]])):
        return "non_finite"
    return "malformed"


class DemoRecorderNode(Node):
    """Thin shell: parameters → :class:`RecorderConfig`; JointState → segmenter → bag → topic."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare_model_parameters(self)
        declare_recorder_parameters(self)
        self.config = read_recorder_config(self)
        model = self.config.model.spec.build_model()
        self.joint_names: tuple[str, ...] = model.joint_names
        self._lower, self._upper = model.lower, model.upper
        try:
            self.writer = DemoBagWriter(self.config.output_dir, storage=self.config.storage)
        except RecordingError as err:
            raise NodeConfigError(str(err)) from err
        self.segmenter = DemoSegmenter(self.joint_names, self.config.segmenter)
        self._types = rclpy_types()
        self._obstacles: tuple[Obstacle, ...] | None = None  # None: no scene received yet
        self._limit_run = 0  # out-of-limit JointStates dropped since the last accepted sample
        self.dropped: Counter[str] = Counter({reason: 0 for reason in _MESSAGE_DROPS})
        self.bad_scenes = 0
        self.write_failures = 0
        self.demos_saved = 0
        self.last_bag = ""
        self._last_warning: dict[str, float] = {}
        # Bags are written (and demos announced) by one worker thread, in order, so that a slow
        # disk never stalls the joint-state callback; the executor thread only segments.
        self._saver = ThreadPoolExecutor(max_workers=1, thread_name_prefix="demo_bags")
        self._pending = 0
        self._pending_lock = threading.Lock()

        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.demo_pub = self.create_publisher(JointTrajectory, "demos/trajectory", RELIABLE_QOS)
        self.status_pub = self.create_publisher(DiagnosticArray, "demo_recorder/status", RELIABLE_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joint_state, JOINT_STATE_QOS)
        self.create_subscription(MarkerArray, "scene", self._on_scene, LATCHED_QOS)
        self.create_service(Trigger, "~/start_recording", self._on_start)
        self.create_service(Trigger, "~/stop_recording", self._on_stop)
        self.create_timer(self.config.status_period, self.publish_status)
        self.get_logger().info(
            f"recording {len(self.joint_names)} joints {list(self.joint_names)} into "
            f"{self.config.output_dir} ({self.config.storage}, next bag demo_{self.writer.next_index():04d}, "
            f"auto_segment={self.config.segmenter.auto_segment}, scene frame {self.config.world_frame!r})"
        )

    # ------------------------------------------------------------------ parameters
    def _validate_parameters(self, params: Sequence[Parameter]) -> SetParametersResult:
        result = reject_non_finite(params)
        if not result.successful:
            return result
        values = {name: self.get_parameter(name).value for name in _OPTION_NAMES}
        values.update({p.name: p.value for p in params if p.name in values})
        try:
            _segmenter_options(values)
        except DlmiocError as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: Sequence[Parameter]) -> None:
        if not any(p.name in _OPTION_NAMES for p in params):
            return
        options = _segmenter_options({name: self.get_parameter(name).value for name in _OPTION_NAMES})
        self.segmenter.set_options(options)
        self._log_events()
        changed = ", ".join(f"{p.name}={p.value}" for p in params if p.name in _OPTION_NAMES)
        self.get_logger().info(f"segmentation options changed: {changed}")

    # ------------------------------------------------------------------ input
    def _on_joint_state(self, msg: JointState) -> None:
        try:
            q = joint_state_positions(msg, self.joint_names, allow_extra=True)
        except AdapterError as err:
            reason = _drop_reason(msg, self.joint_names)
            self.dropped[reason] += 1
            self._warn_throttled(
                reason, f"dropped a JointState ({reason}, {self.dropped[reason]} so far): {err}"
            )
            return
        try:
            check_joint_limits(
                q,
                self.joint_names,
                self._lower,
                self._upper,
                tolerance=LIMIT_TOLERANCE,
                where="JointState.position",
            )
        except AdapterError as err:
            # Only this sample goes: a segment in progress survives a brief excursion (see the docstring).
            self.dropped["out_of_limits"] += 1
            self._limit_run += 1
            excess = np.maximum(q - self._upper, self._lower - q)
            worst = int(np.argmax(excess))
            self._warn_throttled(
                "out_of_limits",
                f"dropped a JointState (out_of_limits, {self.dropped['out_of_limits']} so far): {err}; "
                f"{self.joint_names[worst]} = {q[worst]:.4f} rad is {excess[worst]:.4f} rad beyond "
                f"[{self._lower[worst]:.4f}, {self._upper[worst]:.4f}]",
            )
            return
        stamp = msg.header.stamp
        ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
        if ns <= 0:
            ns = self.get_clock().now().nanoseconds
        run, self._limit_run = self._limit_run, 0
        demo = self.segmenter.feed(ns * 1e-9, q, stamp_ns=ns)
        self._log_events(gap_note=f" ({run} out-of-limit joint states were dropped in it)" if run else "")
        if demo is not None:
            self._submit(demo)

    def _on_scene(self, msg: MarkerArray) -> None:
        world = self.config.world_frame
        try:
            # '' means world_frame (as in the planner), but only if no marker names a frame: a mix
            # of '' and world_frame is ambiguous and marker_array_obstacles rejects it.
            unnamed = all(m.header.frame_id == "" for m in msg.markers if m.action == ADD)
            obstacles = marker_array_obstacles(msg, expected_frame="" if unnamed else world)
        except AdapterError as err:
            self.bad_scenes += 1
            kept = (
                "no scene"
                if self._obstacles is None
                else f"the previous scene ({len(self._obstacles)} obstacles)"
            )
            self.get_logger().error(
                f"ignored an invalid scene ({self.bad_scenes} so far), keeping {kept}: {err} "
                f"(scene markers must be in world_frame {world!r}; the recorder does not transform them)"
            )
            return
        self._obstacles = obstacles
        self.get_logger().info(f"scene: {len(obstacles)} obstacles in frame {world!r}")

    def _on_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        result = self.segmenter.start()
        self._log_events()
        response.success, response.message = result.success, result.message
        self.get_logger().info(f"start_recording: {result.message}")
        self.publish_status()
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        result = self.segmenter.stop()
        self._log_events()
        response.success, response.message = result.success, result.message
        if result.demo is not None:
            path = self._submit(result.demo).result()  # after the demos queued before it
            if path is None:
                response.success = False
                response.message = f"{result.message}, but the bag could not be written (see the log)"
            else:
                response.message = f"{result.message}; saved to {path}"
        self.get_logger().info(f"stop_recording: {response.message}")
        self.publish_status()
        return response

    # ------------------------------------------------------------------ output
    def _submit(self, demo: RecordedDemo) -> Any:
        """Queue ``demo`` for the bag worker (with the scene of now); a future of its bag path."""
        with self._pending_lock:
            self._pending += 1
        return self._saver.submit(self._save, demo, self._obstacles)

    def _save(self, demo: RecordedDemo, obstacles: tuple[Obstacle, ...] | None) -> Path | None:
        """Worker: bag first (closed, fsynced), then publish, then log; None if the bag failed."""
        try:
            try:
                path = self.writer.write(demo, obstacles=obstacles, frame_id=self.config.world_frame)
            except RecordingError as err:
                self.write_failures += 1
                self.get_logger().error(f"demo {demo.key} NOT saved (and not published): {err}")
                return None
            self.demos_saved += 1
            self.last_bag = str(path)
            try:
                self.demo_pub.publish(demo_to_joint_trajectory(demo, self._types))
            except Exception as err:  # noqa: BLE001 - e.g. the context is shutting down
                self.get_logger().warning(f"demo {demo.key} saved to {path} but not published: {err}")
                return path
            scene = "no scene" if obstacles is None else f"{len(obstacles)} obstacles"
            self.get_logger().info(
                f"demo {self.demos_saved} saved to {path} (key {demo.key}, {demo.trigger}, "
                f"{demo.raw_samples} samples -> {demo.positions.shape[0]} points, "
                f"{demo.duration:.2f} s, {scene})"
            )
            return path
        except Exception as err:  # noqa: BLE001 - never lose a worker error silently
            self.write_failures += 1
            self.get_logger().error(
                f"demo {demo.key}: unexpected error while saving: {type(err).__name__}: {err}"
            )
            return None
        finally:
            with self._pending_lock:
                self._pending -= 1

    def destroy_node(self) -> None:
        """Save what the operator meant to keep, then destroy (runs on SIGTERM / Ctrl-C).

        The demos already cut are in the saver's queue and are written.  A manual recording still
        running is stopped and saved: ending the node implies ``stop_recording``.  An automatic
        segment still in motion has not come to rest, so it is not a demo; it is dropped with a
        warning.
        """
        if hasattr(self, "segmenter"):
            state, samples = self.segmenter.state, self.segmenter.segment_samples
            if state == "manual":
                result = self.segmenter.stop()
                if result.demo is not None:
                    self.get_logger().info(f"stopping during a manual recording: {result.message}; saving it")
                    self._submit(result.demo)
                else:
                    self.get_logger().warning(f"stopping during a manual recording: {result.message}")
            elif state == "moving":
                self.get_logger().warning(
                    f"stopping during a motion: the unfinished automatic segment ({samples} samples) never "
                    "came to rest and is not saved"
                )
        if hasattr(self, "_saver"):
            self._saver.shutdown(wait=True)
        super().destroy_node()

    def _log_events(self, *, gap_note: str = "") -> None:
        """Log the segmenter's events; ``gap_note`` explains a gap made of dropped out-of-limit states."""
        for event in self.segmenter.pop_events():
            if event.key in ("non_finite", "time_not_increasing"):
                self._warn_throttled(
                    f"segmenter/{event.key}", f"{event.text} ({self.segmenter.counts[event.key]} so far)"
                )
            else:
                self.get_logger().warning(event.text + (gap_note if event.key == "gap" else ""))

    def _warn_throttled(self, key: str, text: str) -> None:
        """A warning at most every ``_WARN_PERIOD`` s per kind of bad input (the first one always)."""
        now = time.monotonic()
        if now - self._last_warning.get(key, -math.inf) >= _WARN_PERIOD:
            self._last_warning[key] = now
            self.get_logger().warning(text)

    def status_values(self) -> dict[str, object]:
        """The key/values of the status message."""
        seg = self.segmenter
        values: dict[str, object] = {
            "state": seg.state,
            "recording": seg.recording,
            "auto_segment": seg.options.auto_segment,
            "demos_saved": self.demos_saved,
            "pending_writes": self._pending,
            "last_bag": self.last_bag,
            "output_dir": str(self.config.output_dir),
            "storage": self.config.storage,
            "samples_accepted": seg.samples_accepted,
            "segment_samples": seg.segment_samples,
            "joint_speed": seg.speed,
            "scene_obstacles": "none" if self._obstacles is None else len(self._obstacles),
            "bad_scenes": self.bad_scenes,
            "write_failures": self.write_failures,
        }
        values.update({f"dropped/{reason}": count for reason, count in sorted(self.dropped.items())})
        values.update({f"segmenter/{key}": count for key, count in sorted(seg.counts.items())})
        return values

    def publish_status(self) -> None:
        level = 2 if self.write_failures else 0
        message = "recording" if self.segmenter.recording else self.segmenter.state
        if self.write_failures:
            message = f"{self.write_failures} demos could not be saved; {message}"
        self.status_pub.publish(
            diagnostics(
                STATUS_NAME,
                self.status_values(),
                self._types,
                level=level,
                message=message,
                stamp=self.get_clock().now().nanoseconds * 1e-9,
            )
        )


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dlmioc_ros demo_recorder``."""
    return run_node(DemoRecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
