"""The demo recorder's rules (ROS-free): parameters, which samples and scenes are taken, bags, status.

The node (``dlmioc_ros.nodes.demo_recorder``) converts messages with ``msg_adapters`` and hands
the results to a :class:`RecorderSession`:

* A JointState that cannot be read (NaN/inf, missing joints, mismatched lengths) is dropped and
  counted under its reason (``MESSAGE_DROPS``, see :func:`joint_state_drop_reason`); so is one
  whose positions leave the joint limits by more than ``LIMIT_TOLERANCE`` (the tuner's own
  tolerance, so that it never rejects an announced demo).  Only the sample is lost: the segmenter
  bridges the hole, and if the arm stays out longer than ``max_gap`` the first sample back aborts
  the segment like any gap (the gap warning says how many out-of-limit samples it held).
* Sample times are the header stamps (the receive time when a stamp is zero).
* A scene whose added markers are in another frame than ``world_frame`` ('' counts as it when no
  marker names a frame) is dropped and counted (``bad_scenes``); the previous scene stays.
* Every finished demo is queued with the scene of the moment it finished, then written to its own
  bag, then announced, in order (:meth:`RecorderSession.save_pending`); a demo whose bag failed is
  not announced.  Stopping the session saves a manual recording still running; an automatic
  segment still moving never came to rest and is dropped with a warning.
* A joint-state step faster than ``velocity_margin`` × the URDF velocity limit is a discontinuity
  (``learning.plausibility``): it ends the segment and is counted (``dropped/discontinuities``).
* Warnings about one kind of bad input go out at most every ``WARN_PERIOD`` seconds; the
  segmenter's ``no_rest`` / ``long_motion`` warnings (the arm has not come to rest, or has seemingly
  been moving, for ``STUCK_WARNING`` s) once each.

The session is thread-safe: the node's input callbacks, its bag writer and its teardown may call
it from different threads.
"""

from __future__ import annotations

import collections
import datetime
import math
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol, Sequence

import numpy as np

from dlmioc_ros.learning.demos import DEFAULT_LIMIT_TOLERANCE
from dlmioc_ros.options import OptionError, OptionSpec, check_all
from dlmioc_ros.recording.errors import RecordingError
from dlmioc_ros.recording.segmenter import OPTION_RANGES, DemoSegmenter, RecordedDemo, SegmenterOptions

__all__ = [
    "BAG_STORAGES",
    "LIMIT_TOLERANCE",
    "MESSAGE_DROPS",
    "RECORDER_OPTIONS",
    "SEGMENTER_OPTIONS",
    "WARN_PERIOD",
    "RecorderConfig",
    "RecorderSession",
    "joint_state_drop_reason",
    "segmenter_options",
]

DEFAULT_ROOT = "~/.dlmioc_ros/demos"
BAG_STORAGES = ("mcap", "sqlite3")
"""rosbag2 storages of demo bags (the writer's ``msg_adapters.bags.STORAGES``; a test keeps them equal)."""
LIMIT_TOLERANCE = DEFAULT_LIMIT_TOLERANCE
"""rad beyond a joint limit still recorded: the tuner's tolerance (resampling stays inside the box)."""
MESSAGE_DROPS = ("missing_joints", "wrong_length", "non_finite", "malformed", "out_of_limits")
"""Reasons a JointState is dropped before it reaches the segmenter."""
WARN_PERIOD = 2.0
"""s between warnings about the same kind of bad input."""

_SEGMENTER_TEXT = {
    "auto_segment": "cut demos rest-to-rest automatically (the Trigger services always work)",
    "move_speed": "lowest move threshold: filtered joint speed (rad/s, norm over joints) above which a "
    "motion starts; scales with the calibrated rest threshold",
    "rest_speed": "lowest rest threshold: joint speed (rad/s) below which the arm rests; "
    "must be < move_speed",
    "rest_duration": "seconds below the rest threshold that end a motion",
    "min_duration": "shortest accepted motion in s (leaving rest -> coming to rest)",
    "min_path": "shortest accepted joint-space path length in rad",
    "max_gap": "longest time in s between joint states; a longer gap aborts the demo",
    "pre_roll": "seconds of rest kept before a motion",
    "post_roll": "seconds of rest kept after a motion (<= rest_duration)",
    "filter_time_constant": "time constant in s of the joint-velocity low-pass (0: none)",
    "noise_factor": "rest threshold = this x the estimated noise floor of the joint speed at rest, "
    "within [rest_speed, max_rest_speed] (0: fixed rest_speed / move_speed)",
    "max_rest_speed": "highest calibrated rest threshold in rad/s",
    "velocity_margin": "a joint-state step faster than this x the URDF velocity limit is a "
    "discontinuity: it ends the segment and is counted",
    "max_samples": "most joint states in one demo; longer demos are aborted",
    "max_points": "most points of a published/bagged demo (resampled along its joint-space path)",
}


def _segmenter_spec(name: str, default: Any) -> OptionSpec:
    low, high = OPTION_RANGES.get(name, (None, None))
    return OptionSpec(name, default, _SEGMENTER_TEXT[name], low, high, read_only=False)


SEGMENTER_OPTIONS: tuple[OptionSpec, ...] = tuple(
    _segmenter_spec(f.name, f.default) for f in fields(SegmenterOptions)
)
"""The segmentation options (``SegmenterOptions``; they may change while the node runs)."""
_RECORDER_OWN: tuple[OptionSpec, ...] = (
    OptionSpec(
        "output_dir",
        "",
        f"directory of the demo bags (demo_NNNN/ inside); empty = {DEFAULT_ROOT}/<YYYYmmdd-HHMMSS>",
    ),
    OptionSpec(
        "storage",
        "mcap",
        "rosbag2 storage of the demo bags",
        choices=BAG_STORAGES,
        constraints=" or ".join(BAG_STORAGES),
    ),
    OptionSpec("status_period", 1.0, "seconds between demo_recorder/status messages", 0.05, 3600.0),
    OptionSpec(
        "world_frame",
        "world",
        "frame of the scene markers ('' is read as this frame; other frames are dropped); "
        "bagged with each demo",
    ),
)
RECORDER_OPTIONS: tuple[OptionSpec, ...] = (*_RECORDER_OWN, *SEGMENTER_OPTIONS)
"""Every parameter of the recorder besides the shared model ones."""


def segmenter_options(values: Mapping[str, Any]) -> SegmenterOptions:
    """``SegmenterOptions`` from parameter values by name; ``RecordingError`` naming a bad one."""
    try:
        return SegmenterOptions(**{spec.name: values[spec.name] for spec in SEGMENTER_OPTIONS})
    except RecordingError as err:
        raise RecordingError(f"parameter {err}") from err


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's own parameters, validated.

    Attributes:
        output_dir: directory the demo bags go into (created if missing).
        storage: one of ``BAG_STORAGES``.
        segmenter: segmentation options.
        status_period: seconds between status messages.
        world_frame: frame the scene markers must be in ('' counts as it); the bagged scene's frame.
    """

    output_dir: Path
    storage: str
    segmenter: SegmenterOptions
    status_period: float
    world_frame: str = "world"

    @classmethod
    def from_values(
        cls, values: Mapping[str, Any], *, now: datetime.datetime | None = None
    ) -> "RecorderConfig":
        """From parameter values by name; an empty ``output_dir`` is ``DEFAULT_ROOT/<now>``."""
        try:
            check_all(_RECORDER_OWN, values)
        except OptionError as err:
            raise RecordingError(f"parameter {err}") from err
        output = str(values["output_dir"] or "").strip()
        if not output:
            output = f"{DEFAULT_ROOT}/{(now or datetime.datetime.now()).strftime('%Y%m%d-%H%M%S')}"
        world = str(values["world_frame"])
        if not world.strip():
            raise RecordingError("parameter world_frame must not be empty")
        return cls(
            output_dir=Path(output).expanduser(),
            storage=str(values["storage"]),
            segmenter=segmenter_options(values),
            status_period=float(values["status_period"]),
            world_frame=world,
        )


def joint_state_drop_reason(msg: Any, joint_names: Sequence[str]) -> str:
    """Why a JointState that could not be read was refused (one of ``MESSAGE_DROPS``).

    ``msg`` needs ``name``, ``position``, ``velocity`` and ``effort`` (a sensor_msgs/JointState).
    """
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


class Log(Protocol):
    """Where the session's lines go (an rclpy logger is one)."""

    def info(self, message: str) -> Any: ...
    def warning(self, message: str) -> Any: ...
    def error(self, message: str) -> Any: ...


Obstacles = tuple[Any, ...]


class RecorderSession:
    """A recorder's segmenter, counters, scene and bag queue (rules in the module docstring).

    Args:
        joint_names: the model's joints, in order.
        lower, upper: (n,) joint limits in rad.
        config: the recorder's parameters.
        write: writes a demo's bag with its scene (``None``: no scene yet) and returns its path;
            ``RecordingError`` when it cannot.
        announce: publishes a demo whose bag was written.
        log: where info, warnings and errors go.
        clock: monotonic seconds, for throttling warnings.
        velocity_limit: (n,) URDF velocity limits in rad/s (``ArmModel.velocity_limit``) for the
            discontinuity check; None: no check.
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        lower: np.ndarray,
        upper: np.ndarray,
        config: RecorderConfig,
        *,
        write: Callable[[RecordedDemo, Obstacles | None], Path],
        announce: Callable[[RecordedDemo], None],
        log: Log,
        clock: Callable[[], float] = time.monotonic,
        velocity_limit: np.ndarray | None = None,
    ) -> None:
        self.joint_names = tuple(joint_names)
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.config = config
        self.segmenter = DemoSegmenter(self.joint_names, config.segmenter, velocity_limit=velocity_limit)
        self._write, self._announce, self.log, self._clock = write, announce, log, clock
        self._lock = threading.RLock()  # segmenter, counters, scene, queue
        self._save_lock = threading.Lock()  # one bag at a time, in order
        self._queue: collections.deque[tuple[RecordedDemo, Obstacles | None, Future[Path | None]]] = (
            collections.deque()
        )
        self.obstacles: Obstacles | None = None  # None: no scene received yet
        self.dropped: collections.Counter[str] = collections.Counter({reason: 0 for reason in MESSAGE_DROPS})
        self.bad_scenes = self.write_failures = self.demos_saved = self.pending = 0
        self.last_bag = ""
        self._limit_run = 0  # out-of-limit samples dropped since the last accepted one
        self._last_warning: dict[str, float] = {}

    # ------------------------------------------------------------------ joint states
    def reject(self, reason: str, error: object) -> None:
        """Count a JointState that could not be read (reason from :func:`joint_state_drop_reason`)."""
        with self._lock:
            self.dropped[reason] += 1
            self._warn(reason, f"dropped a JointState ({reason}, {self.dropped[reason]} so far): {error}")

    def feed(self, q: np.ndarray, stamp_ns: int, receive_ns: int) -> bool:
        """One sample (model order); True when it finished a demo, now queued for ``save_pending``."""
        q = np.asarray(q, dtype=float)
        excess = np.maximum(q - self.upper, self.lower - q)
        with self._lock:
            if np.any(excess > LIMIT_TOLERANCE):
                self.dropped["out_of_limits"] += 1
                self._limit_run += 1
                bad = [self.joint_names[i] for i in np.flatnonzero(excess > LIMIT_TOLERANCE)]
                k = int(np.argmax(excess))
                self._warn(
                    "out_of_limits",
                    f"dropped a JointState (out_of_limits, {self.dropped['out_of_limits']} so far): "
                    f"JointState.position leave the joint limits (tolerance {LIMIT_TOLERANCE}) for joints "
                    f"{bad}; {self.joint_names[k]} = {q[k]:.4f} rad is {excess[k]:.4f} rad beyond "
                    f"[{self.lower[k]:.4f}, {self.upper[k]:.4f}]",
                )
                return False
            ns = stamp_ns if stamp_ns > 0 else receive_ns
            run, self._limit_run = self._limit_run, 0
            demo = self.segmenter.feed(ns * 1e-9, q, stamp_ns=ns)
            self._log_events(gap_note=f" ({run} out-of-limit joint states were dropped in it)" if run else "")
            if demo is None:
                return False
            self._queue_demo(demo)
            return True

    # ------------------------------------------------------------------ scenes
    def scene_frame(self, frames: Sequence[str]) -> str:
        """The frame a scene's added markers (``frames``) must be in: '' means ``world_frame`` only
        when no marker names a frame (a mix of '' and a frame is ambiguous)."""
        return "" if all(frame == "" for frame in frames) else self.config.world_frame

    def set_scene(self, obstacles: Sequence[Any]) -> None:
        with self._lock:
            self.obstacles = tuple(obstacles)
        self.log.info(f"scene: {len(obstacles)} obstacles in frame {self.config.world_frame!r}")

    def reject_scene(self, error: object) -> None:
        with self._lock:
            self.bad_scenes += 1
            kept = (
                "no scene"
                if self.obstacles is None
                else f"the previous scene ({len(self.obstacles)} obstacles)"
            )
            self.log.error(
                f"ignored an invalid scene ({self.bad_scenes} so far), keeping {kept}: {error} "
                f"(scene markers must be in world_frame {self.config.world_frame!r}; "
                "the recorder does not transform them)"
            )

    # ------------------------------------------------------------------ triggers and options
    def start(self) -> tuple[bool, str]:
        """``start_recording``: (success, message)."""
        with self._lock:
            result = self.segmenter.start()
            self._log_events()
        self.log.info(f"start_recording: {result.message}")
        return result.success, result.message

    def stop(self) -> tuple[bool, str]:
        """``stop_recording``: the demo is saved (after those queued before it) before this returns."""
        with self._lock:
            result = self.segmenter.stop()
            self._log_events()
            saved = self._queue_demo(result.demo) if result.demo is not None else None
        success, message = result.success, result.message
        if saved is not None:
            self.save_pending()
            path = saved.result()
            success = path is not None
            message += f"; saved to {path}" if success else ", but the bag could not be written (see the log)"
        self.log.info(f"stop_recording: {message}")
        return success, message

    def set_options(self, values: Mapping[str, Any]) -> None:
        """New segmentation options from parameter values by name (``RecordingError`` if invalid)."""
        options = segmenter_options(values)
        with self._lock:
            self.segmenter.set_options(options)
            self._log_events()

    def close(self) -> None:
        """Save what the operator meant to keep: the queued demos and a manual recording still running."""
        with self._lock:
            state, samples = self.segmenter.state, self.segmenter.segment_samples
            if state == "manual":
                result = self.segmenter.stop()
                if result.demo is not None:
                    self.log.info(f"stopping during a manual recording: {result.message}; saving it")
                    self._queue_demo(result.demo)
                else:
                    self.log.warning(f"stopping during a manual recording: {result.message}")
            elif state == "moving":
                self.log.warning(
                    f"stopping during a motion: the unfinished automatic segment ({samples} samples) never "
                    "came to rest and is not saved"
                )
        self.save_pending()

    # ------------------------------------------------------------------ bags
    def _queue_demo(self, demo: RecordedDemo) -> Future[Path | None]:
        done: Future[Path | None] = Future()
        self._queue.append((demo, self.obstacles, done))
        self.pending += 1
        return done

    def save_pending(self) -> None:
        """Write, then announce, every queued demo in order (any thread; one bag at a time)."""
        with self._save_lock:
            while True:
                with self._lock:
                    if not self._queue:
                        return
                    demo, obstacles, done = self._queue.popleft()
                try:
                    done.set_result(self._save(demo, obstacles))
                finally:
                    with self._lock:
                        self.pending -= 1

    def _save(self, demo: RecordedDemo, obstacles: Obstacles | None) -> Path | None:
        try:
            try:
                path = self._write(demo, obstacles)
            except RecordingError as err:
                with self._lock:
                    self.write_failures += 1
                self.log.error(f"demo {demo.key} NOT saved (and not published): {err}")
                return None
            with self._lock:
                self.demos_saved += 1
                self.last_bag, number = str(path), self.demos_saved
            try:
                self._announce(demo)
            except Exception as err:  # noqa: BLE001 - e.g. the context is shutting down
                self.log.warning(f"demo {demo.key} saved to {path} but not published: {err}")
                return path
            scene = "no scene" if obstacles is None else f"{len(obstacles)} obstacles"
            self.log.info(
                f"demo {number} saved to {path} (key {demo.key}, {demo.trigger}, {demo.raw_samples} samples "
                f"-> {demo.positions.shape[0]} points, {demo.duration:.2f} s, {scene})"
            )
            return path
        except Exception as err:  # noqa: BLE001 - the bag writer must survive and say what happened
            with self._lock:
                self.write_failures += 1
            self.log.error(f"demo {demo.key}: unexpected error while saving: {type(err).__name__}: {err}")
            return None

    # ------------------------------------------------------------------ logs and status
    def _log_events(self, *, gap_note: str = "") -> None:
        for event in self.segmenter.pop_events():
            if event.key in ("non_finite", "time_not_increasing"):
                count = self.segmenter.counts[event.key]
                self._warn(f"segmenter/{event.key}", f"{event.text} ({count} so far)")
            else:
                self.log.warning(event.text + (gap_note if event.key == "gap" else ""))

    def _warn(self, key: str, text: str) -> None:
        """A warning at most every ``WARN_PERIOD`` s per kind of bad input (the first one always)."""
        now = self._clock()
        if now - self._last_warning.get(key, -math.inf) >= WARN_PERIOD:
            self._last_warning[key] = now
            self.log.warning(text)

    def status_values(self) -> dict[str, object]:
        """The key/values of ``demo_recorder/status``."""
        with self._lock:
            seg = self.segmenter
            limits, floor = seg.thresholds, seg.noise_floor
            values: dict[str, object] = {
                "state": seg.state,
                "recording": seg.recording,
                "auto_segment": seg.options.auto_segment,
                "demos_saved": self.demos_saved,
                "pending_writes": self.pending,
                "last_bag": self.last_bag,
                "output_dir": str(self.config.output_dir),
                "storage": self.config.storage,
                "samples_accepted": seg.samples_accepted,
                "segment_samples": seg.segment_samples,
                "joint_speed": seg.speed,
                "noise_floor": math.nan if floor is None else floor,
                "rest_threshold": limits.rest,
                "move_threshold": limits.move,
                "warnings": ",".join(seg.warnings),
                "scene_obstacles": "none" if self.obstacles is None else len(self.obstacles),
                "bad_scenes": self.bad_scenes,
                "write_failures": self.write_failures,
            }
            values.update({f"dropped/{reason}": count for reason, count in sorted(self.dropped.items())})
            values["dropped/discontinuities"] = seg.counts["discontinuities"]
            values.update(
                {f"segmenter/{key}": n for key, n in sorted(seg.counts.items()) if key != "discontinuities"}
            )
        return values

    def status_level(self) -> tuple[int, str]:
        """Diagnostic level and message: an error once a demo could not be saved."""
        with self._lock:
            message = "recording" if self.segmenter.recording else self.segmenter.state
            if self.write_failures:
                return 2, f"{self.write_failures} demos could not be saved; {message}"
        return 0, message
