"""Cut a stream of timestamped joint samples into demonstrations: explicitly or rest-to-rest.

A :class:`DemoSegmenter` is fed samples ``(t, q)``: ``t`` in seconds (any epoch, e.g. the
JointState header stamp), ``q`` an (n,) array of joint positions in radians, model joint order.
It returns a :class:`RecordedDemo` whenever a demonstration is finished.

Two ways a demo is cut:

* explicitly: :meth:`DemoSegmenter.start` / :meth:`DemoSegmenter.stop` (the recorder's Trigger
  services) record every sample fed in between;
* automatically (``auto_segment``), rest to rest: the joint speed is the norm of the
  finite-difference velocity after a first-order low-pass filter (time constant
  ``filter_time_constant``).  A motion starts when the speed exceeds the move threshold while the
  arm was at rest; it ends once the speed has stayed below the rest threshold for ``rest_duration``
  seconds.  The thresholds calibrate themselves (``recording.noise``): the rest threshold is
  ``noise_factor`` × the stream's noise floor (a robust running estimate over its still phases),
  kept within [``rest_speed``, ``max_rest_speed``]; the move threshold keeps the configured ratio
  ``move_speed / rest_speed`` to it (``noise_factor`` 0: the fixed ``rest_speed`` / ``move_speed``).
  The demo spans from ``pre_roll`` seconds before the arm left rest (the last sample
  below the rest threshold before the trigger) to ``post_roll`` seconds after it came to rest, so
  it starts and ends at rest.  Segments whose motion (leaving rest → coming to rest, without the
  rolls) is shorter than ``min_duration`` or whose joint-space path length is below ``min_path``
  are rejected and counted.  A demo can only start after the arm has been at rest for
  ``rest_duration`` (at start-up and after an aborted segment), so a motion that was already
  under way is never cut in half.

Bad input never raises: a sample with NaN/inf, or whose time does not increase, is dropped and
counted; a gap longer than ``max_gap`` seconds between accepted samples aborts the segment in
progress (the filter restarts); time jumping back by more than ``max_gap`` is taken as a clock
reset and handled like a gap; a segment longer than ``max_samples`` samples is aborted.

A step between two samples faster than ``velocity_margin`` × the joint's URDF velocity limit
(``learning.plausibility``; only with ``velocity_limit``) is a discontinuity, not a motion: it
ends the segment in progress — an automatic one that had come to rest (for ``post_roll``, or
``rest_duration`` if shorter) before the jump is still a demo, anything else is aborted — and a
fresh search for rest starts at the sample after the jump (counted as ``discontinuities``).

When the arm has seemingly been moving for ``STUCK_WARNING`` seconds (far longer than a demo lasts),
or has not come to rest for that long, the segmenter warns once per kind (events ``long_motion``
and ``no_rest``), naming the measured speeds, the thresholds and the parameters to change.  Every
drop, abort and rejection is counted in :attr:`DemoSegmenter.counts` and described in
:meth:`DemoSegmenter.pop_events`.

Finished demos are resampled to at most ``max_points`` points, equidistant along the joint-space
path (``learning.demos.resample_path``; times are interpolated at the same path positions).
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, fields
from typing import NamedTuple, Sequence

import numpy as np

from dlmioc_ros.learning.demos import MAX_DEMO_SAMPLES, path_length, resample_path
from dlmioc_ros.learning.plausibility import (
    DEFAULT_VELOCITY_MARGIN,
    Discontinuity,
    step_limits,
    velocity_bounds,
)
from dlmioc_ros.recording.errors import RecordingError
from dlmioc_ros.recording.noise import WINDOW, NoiseFloor, Thresholds, thresholds

__all__ = [
    "COUNTERS",
    "OPTION_RANGES",
    "STATES",
    "STUCK_WARNING",
    "WARNINGS",
    "DemoSegmenter",
    "RecordedDemo",
    "SegmentEvent",
    "SegmenterOptions",
    "TriggerResult",
    "resample_demo",
]

OPTION_RANGES: dict[str, tuple[float, float]] = {
    "move_speed": (1e-4, 100.0),
    "rest_speed": (1e-5, 100.0),
    "rest_duration": (0.01, 60.0),
    "min_duration": (0.0, 600.0),
    "min_path": (0.0, 100.0),
    "max_gap": (0.001, 60.0),
    "pre_roll": (0.0, 10.0),
    "post_roll": (0.0, 60.0),
    "filter_time_constant": (0.0, 10.0),
    "noise_factor": (0.0, 100.0),
    "max_rest_speed": (1e-5, 100.0),
    "velocity_margin": (1.0, 1000.0),
    "max_samples": (2, MAX_DEMO_SAMPLES),
    "max_points": (2, MAX_DEMO_SAMPLES),
}
"""Closed range of every numeric option (units as in :class:`SegmenterOptions`); nodes reuse them
as parameter ranges."""

STATES = ("waiting_for_rest", "idle", "moving", "manual")
"""Segmenter states: waiting for the arm to rest, at rest (ready), recording an automatic
segment, recording a manual one."""

COUNTERS = (
    "non_finite",
    "time_not_increasing",
    "gap",
    "clock_reset",
    "too_many_samples",
    "too_short",
    "too_little_motion",
    "too_few_samples",
    "discontinuities",
)
"""Keys of :attr:`DemoSegmenter.counts`: dropped samples (``non_finite``, ``time_not_increasing``),
aborted segments (``gap``, ``clock_reset``, ``too_many_samples``), rejected segments
(``too_short``, ``too_little_motion``, ``too_few_samples``) and implausible steps
(``discontinuities``)."""

WARNINGS = ("no_rest", "long_motion")
"""One-time warning events: the arm has not come to rest, or has seemingly been moving, for
``STUCK_WARNING`` seconds."""
STUCK_WARNING = 30.0
"""s without rest (waiting for it, or in a motion) after which the segmenter warns once."""

# Samples kept before a trigger to find where the arm left rest: pre_roll plus this (s).
_ONSET_LOOKBACK = 2.0


@dataclass(frozen=True, kw_only=True)
class SegmenterOptions:
    """Segmentation settings (validated; ranges in :data:`OPTION_RANGES`).

    Attributes:
        auto_segment: cut demos rest-to-rest automatically (``start``/``stop`` always work).
        move_speed: filtered joint speed (rad/s, norm over the joints) above which a motion starts
            (the lowest move threshold: it scales with the calibrated rest threshold).
        rest_speed: speed (rad/s) below which the arm counts as resting; < ``move_speed``
            (the lowest rest threshold).
        rest_duration: seconds below ``rest_speed`` that end a motion (and arm the trigger).
        min_duration: shortest accepted motion in seconds (leaving rest → coming to rest).
        min_path: shortest accepted joint-space path length of a segment in rad.
        max_gap: longest accepted time between samples in seconds; longer aborts the segment.
        pre_roll: seconds of rest kept before the motion.
        post_roll: seconds of rest kept after the motion; ≤ ``rest_duration``.
        filter_time_constant: time constant in seconds of the velocity low-pass (0: none).
        noise_factor: rest threshold = this × the estimated noise floor (0: fixed thresholds).
        max_rest_speed: highest calibrated rest threshold in rad/s (below ``rest_speed``: fixed).
        velocity_margin: a step faster than this × the joint's velocity limit is a discontinuity.
        max_samples: most samples in one segment; longer segments are aborted.
        max_points: most points of a finished demo (resampled along its path if longer).
    """

    auto_segment: bool = True
    move_speed: float = 0.1
    rest_speed: float = 0.03
    rest_duration: float = 0.5
    min_duration: float = 0.3
    min_path: float = 0.05
    max_gap: float = 0.5
    pre_roll: float = 0.2
    post_roll: float = 0.2
    filter_time_constant: float = 0.05
    noise_factor: float = 3.0
    max_rest_speed: float = 0.3
    velocity_margin: float = DEFAULT_VELOCITY_MARGIN
    max_samples: int = 60_000
    max_points: int = 300

    def __post_init__(self) -> None:
        if not isinstance(self.auto_segment, (bool, np.bool_)):
            raise RecordingError(f"SegmenterOptions.auto_segment must be a bool, got {self.auto_segment!r}")
        object.__setattr__(self, "auto_segment", bool(self.auto_segment))
        for f in fields(self):
            if f.name == "auto_segment":
                continue
            value = getattr(self, f.name)
            low, high = OPTION_RANGES[f.name]
            integer = f.name in ("max_samples", "max_points")
            if integer:
                if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                    raise RecordingError(f"SegmenterOptions.{f.name} must be an integer, got {value!r}")
                value = int(value)
            else:
                try:
                    value = float(value)
                except (TypeError, ValueError) as err:
                    raise RecordingError(
                        f"SegmenterOptions.{f.name} must be a number, got {value!r}"
                    ) from err
                if not math.isfinite(value):
                    raise RecordingError(f"SegmenterOptions.{f.name} must be finite, got {value!r}")
            if not low <= value <= high:
                raise RecordingError(f"SegmenterOptions.{f.name} must lie in [{low}, {high}], got {value!r}")
            object.__setattr__(self, f.name, value)
        if self.rest_speed >= self.move_speed:
            raise RecordingError(
                f"SegmenterOptions.rest_speed ({self.rest_speed}) must be below move_speed "
                f"({self.move_speed})"
            )
        if self.post_roll > self.rest_duration:
            raise RecordingError(
                f"SegmenterOptions.post_roll ({self.post_roll} s) must not exceed rest_duration "
                f"({self.rest_duration} s)"
            )


@dataclass(frozen=True)
class RecordedDemo:
    """A finished demonstration as recorded (after resampling to at most ``max_points``).

    Attributes:
        start_ns: time of the first sample in integer nanoseconds (the demo's identity: its
            JointTrajectory header stamp, kept exact rather than as a float).
        times: (M,) seconds since ``start_stamp``; ``times[0] == 0``, strictly increasing.
        positions: (M, n) joint positions in rad, columns in ``joint_names`` order, M ≥ 2.
        joint_names: the n joint names.
        raw_samples: samples recorded before resampling.
        trigger: ``'auto'`` (rest-to-rest) or ``'manual'`` (start/stop).
    """

    start_ns: int
    times: np.ndarray
    positions: np.ndarray
    joint_names: tuple[str, ...]
    raw_samples: int
    trigger: str = "auto"

    def __post_init__(self) -> None:
        if (
            isinstance(self.start_ns, bool)
            or not isinstance(self.start_ns, (int, np.integer))
            or self.start_ns < 0
        ):
            raise RecordingError(f"RecordedDemo.start_ns must be an integer >= 0, got {self.start_ns!r}")
        object.__setattr__(self, "start_ns", int(self.start_ns))
        times = np.array(self.times, dtype=float)
        positions = np.array(self.positions, dtype=float)
        names = tuple(str(n) for n in self.joint_names)
        if times.ndim != 1 or times.shape[0] < 2:
            raise RecordingError(f"RecordedDemo.times must have shape (M,) with M >= 2, got {times.shape}")
        if positions.shape != (times.shape[0], len(names)):
            raise RecordingError(
                f"RecordedDemo.positions has shape {positions.shape}, expected "
                f"{(times.shape[0], len(names))} for {times.shape[0]} times and joints {list(names)}"
            )
        if len(set(names)) != len(names) or not names:
            raise RecordingError(f"RecordedDemo.joint_names must be unique and non-empty, got {list(names)}")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
            raise RecordingError("RecordedDemo.times/positions contain NaN or inf")
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise RecordingError("RecordedDemo.times must start at 0 and increase strictly")
        if self.trigger not in ("auto", "manual"):
            raise RecordingError(f"RecordedDemo.trigger must be 'auto' or 'manual', got {self.trigger!r}")
        for arr in (times, positions):
            arr.setflags(write=False)
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "raw_samples", int(self.raw_samples))

    @property
    def start_stamp(self) -> float:
        """Time of the first sample in seconds."""
        return self.start_ns * 1e-9

    @property
    def key(self) -> str:
        """The demo key of the contract: ``"<sec>.<nanosec:09d>"`` of the start stamp."""
        return f"{self.start_ns // 1_000_000_000}.{self.start_ns % 1_000_000_000:09d}"

    @property
    def duration(self) -> float:
        """Seconds from the first to the last point."""
        return float(self.times[-1])

    @property
    def end_stamp(self) -> float:
        """Time of the last sample in seconds."""
        return self.start_stamp + self.duration

    @property
    def path_length(self) -> float:
        """Joint-space path length in rad."""
        return path_length(self.positions)


class SegmentEvent(NamedTuple):
    """A drop, abort or rejection: ``key`` is one of :data:`COUNTERS` (or ``'discarded'`` for a
    segment dropped by ``start()`` / switching ``auto_segment`` off), ``text`` says what happened."""

    key: str
    text: str


class TriggerResult(NamedTuple):
    """Outcome of :meth:`DemoSegmenter.start` / :meth:`DemoSegmenter.stop` (a Trigger response)."""

    success: bool
    message: str
    demo: RecordedDemo | None = None


def resample_demo(times: np.ndarray, positions: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_points`` samples equidistant along the joint-space path, times interpolated.

    Shorter inputs are returned unchanged.  First and last samples are kept; the times of the
    new points are those at which the original polyline passes their path positions.  A path of
    zero length is resampled uniformly in time instead.
    """
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if times.shape[0] <= max_points:
        return times.copy(), positions.copy()
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))))
    if arc[-1] <= 1e-12:
        index = np.round(np.linspace(0, times.shape[0] - 1, max_points)).astype(int)
        return times[index].copy(), positions[index].copy()
    keep = np.concatenate(([True], np.diff(arc) > 0.0))  # the same points resample_path keeps
    target = np.linspace(0.0, arc[-1], max_points)
    new_times = np.interp(target, arc[keep], times[keep])
    return new_times, resample_path(positions, max_points)


class DemoSegmenter:
    """Rest-to-rest and start/stop segmentation of joint samples (see the module docstring).

    Args:
        joint_names: the n joints, in sample order.
        options: segmentation settings.
        velocity_limit: (n,) URDF velocity limits in rad/s (``ArmModel.velocity_limit``) for the
            discontinuity check; None: no check.

    Not thread-safe: feed it from one thread (a node's callbacks on one executor).
    """

    def __init__(
        self,
        joint_names: Sequence[str],
        options: SegmenterOptions | None = None,
        *,
        velocity_limit: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        names = tuple(str(n) for n in joint_names)
        if not names or len(set(names)) != len(names):
            raise RecordingError(f"joint_names must be unique and non-empty, got {list(names)}")
        self.joint_names = names
        self._bounds: np.ndarray | None = None
        if velocity_limit is not None:
            self._bounds = velocity_bounds(velocity_limit)
            if self._bounds.shape != (len(names),):
                raise RecordingError(
                    f"velocity_limit has {self._bounds.shape[0]} entries for {len(names)} joints"
                )
        self._noise = NoiseFloor()
        self._warned: list[str] = []
        self._waiting_since: float | None = None
        self._options = options or SegmenterOptions()
        if not isinstance(self._options, SegmenterOptions):
            raise RecordingError(f"options must be SegmenterOptions, got {type(options).__name__}")
        self.counts: Counter[str] = Counter({key: 0 for key in COUNTERS})
        self.demos_finished = 0
        self.samples_accepted = 0
        self._events: deque[SegmentEvent] = deque(maxlen=100)
        self._last_abort = ""
        self._state = "waiting_for_rest"
        self._reset_motion()
        self._history: deque[tuple[tuple[float, int], np.ndarray, float]] = deque()  # (stamp, q, speed)
        self._seg_t: list[tuple[float, int]] = []  # (seconds, exact stamp in ns) per sample
        self._seg_q: list[np.ndarray] = []
        self._onset = 0.0  # time the arm left rest (automatic segments)
        self._rest_index = -1  # segment index of the first sample of the current rest run

    # ------------------------------------------------------------------ public
    @property
    def options(self) -> SegmenterOptions:
        return self._options

    @property
    def state(self) -> str:
        """One of :data:`STATES`."""
        return self._state

    @property
    def recording(self) -> bool:
        """A segment (automatic or manual) is being recorded."""
        return self._state in ("moving", "manual")

    @property
    def segment_samples(self) -> int:
        """Samples in the segment being recorded (0 if none)."""
        return len(self._seg_t) if self.recording else 0

    @property
    def speed(self) -> float:
        """Current filtered joint speed in rad/s (0 before the first sample / after a reset)."""
        return self._speed

    @property
    def noise_floor(self) -> float | None:
        """Estimated noise floor of the filtered speed in rad/s (None until a first window is in)."""
        return self._noise.floor

    @property
    def thresholds(self) -> Thresholds:
        """The rest and move thresholds in use (rad/s), calibrated on the noise floor."""
        opts = self._options
        return thresholds(
            self._noise.floor,
            rest_speed=opts.rest_speed,
            move_speed=opts.move_speed,
            max_rest_speed=opts.max_rest_speed,
            noise_factor=opts.noise_factor,
        )

    @property
    def warnings(self) -> tuple[str, ...]:
        """The one-time warnings given so far (of :data:`WARNINGS`), in order."""
        return tuple(self._warned)

    def set_options(self, options: SegmenterOptions) -> None:
        """Use new settings from the next sample on; switching ``auto_segment`` off drops an automatic
        segment."""
        if not isinstance(options, SegmenterOptions):
            raise RecordingError(f"options must be SegmenterOptions, got {type(options).__name__}")
        self._options = options
        if not options.auto_segment and self._state == "moving":
            self._event(
                "discarded",
                f"automatic segment of {len(self._seg_t)} samples dropped: auto_segment switched off",
            )
            self._clear_segment("waiting_for_rest")

    def pop_events(self) -> list[SegmentEvent]:
        """Drops, aborts and rejections since the last call (the latest 100), oldest first."""
        events = list(self._events)
        self._events.clear()
        return events

    def feed(self, t: float, q: np.ndarray, *, stamp_ns: int | None = None) -> RecordedDemo | None:
        """Add one sample; returns the demo it finished, if any.

        Args:
            t: sample time in seconds (used for all timing).
            q: (n,) joint positions in rad, ``joint_names`` order.
            stamp_ns: the exact stamp in integer nanoseconds if the source has one (a ROS
                header stamp); default ``round(t · 1e9)``.  Only the first sample's ends up in
                the demo (``RecordedDemo.start_ns``).

        Raises:
            RecordingError: ``q`` is not an (n,) array (a programming error, not bad data).
        """
        q_arr = np.array(q, dtype=float)
        if q_arr.shape != (len(self.joint_names),):
            raise RecordingError(f"sample has shape {q_arr.shape}, expected ({len(self.joint_names)},)")
        try:
            t = float(t)
        except (TypeError, ValueError):
            t = math.nan
        if not (math.isfinite(t) and np.all(np.isfinite(q_arr))):
            self._drop("non_finite", f"sample at t={t!r} dropped: NaN or inf")
            return None
        opts = self._options
        if self._last_t is not None:
            dt = t - self._last_t
            if dt <= 0.0 and -dt <= opts.max_gap:
                self._drop(
                    "time_not_increasing",
                    f"sample at t={t:.6f} dropped: not after the previous one ({self._last_t:.6f})",
                )
                return None
            if dt <= 0.0:
                self._abort("clock_reset", f"time jumped back by {-dt:.3f} s (clock reset)")
                self._reset_motion()
            elif dt > opts.max_gap:
                self._abort("gap", f"gap of {dt:.3f} s between samples (max_gap {opts.max_gap} s)")
                self._reset_motion()
        cut: RecordedDemo | None = None
        if self._bounds is not None and self._last_t is not None and self._last_q is not None:
            dt = t - self._last_t
            steps = np.abs(q_arr - self._last_q)
            excess = steps - step_limits(dt, self._bounds, opts.velocity_margin)
            if np.any(excess > 0.0):
                k = int(np.argmax(excess))
                jump = Discontinuity(0, k, float(steps[k]), dt, float(self._bounds[k]), opts.velocity_margin)
                cut = self._discontinuity(t, jump)
                self._reset_motion()
        self.samples_accepted += 1
        self._update_speed(t, q_arr)
        self._noise.add(t, self._speed)
        ns = int(round(t * 1e9)) if stamp_ns is None else int(stamp_ns)
        demo = self._step((t, ns), q_arr)
        self._check_stuck(t)
        return cut if cut is not None else demo

    def start(self) -> TriggerResult:
        """Start a manual recording with the next sample (an automatic segment in progress is dropped)."""
        if self._state == "manual":
            return TriggerResult(False, f"already recording ({len(self._seg_t)} samples so far)")
        note = ""
        if self._state == "moving":
            note = f"; the automatic segment in progress ({len(self._seg_t)} samples) was dropped"
            self._event(
                "discarded",
                f"automatic segment of {len(self._seg_t)} samples dropped: manual recording started",
            )
        self._seg_t, self._seg_q = [], []
        self._state = "manual"
        self._last_abort = ""
        return TriggerResult(True, "recording started" + note)

    def stop(self) -> TriggerResult:
        """Finish the manual recording: the demo, or why there is none."""
        if self._state != "manual":
            reason = f" (the last recording was aborted: {self._last_abort})" if self._last_abort else ""
            return TriggerResult(False, f"not recording{reason}")
        times, positions, start_ns = self._take_segment(len(self._seg_t))
        self._state = "waiting_for_rest"
        if times.shape[0] < 2:
            self._count("too_few_samples", f"manual recording rejected: {times.shape[0]} samples (need >= 2)")
            return TriggerResult(
                False, f"recording rejected: {times.shape[0]} samples recorded, need at least 2"
            )
        duration = float(times[-1] - times[0])
        problem = self._check(duration, positions, "manual recording")
        if problem:
            return TriggerResult(False, f"recording rejected: {problem}")
        demo = self._demo(times, positions, start_ns, "manual")
        return TriggerResult(True, f"recorded {demo.raw_samples} samples over {duration:.2f} s", demo)

    def reset(self) -> None:
        """Forget any segment, the history and the filter (counters are kept)."""
        self._clear_segment("waiting_for_rest")
        self._history.clear()
        self._reset_motion()

    # ------------------------------------------------------------------ internals
    def _reset_motion(self) -> None:
        self._noise.restart_window()
        self._last_t: float | None = None
        self._last_q: np.ndarray | None = None
        self._velocity = np.zeros(len(self.joint_names))
        self._speed = 0.0
        self._rest_since: float | None = None

    def _update_speed(self, t: float, q: np.ndarray) -> None:
        if self._last_t is not None and self._last_q is not None:
            dt = t - self._last_t
            raw = (q - self._last_q) / dt
            tau = self._options.filter_time_constant
            alpha = 1.0 if tau <= 0 else -math.expm1(-dt / tau)
            self._velocity += alpha * (raw - self._velocity)
            self._speed = float(np.linalg.norm(self._velocity))
        self._last_t, self._last_q = t, q

    def _step(self, stamp: tuple[float, int], q: np.ndarray) -> RecordedDemo | None:
        opts = self._options
        t = stamp[0]
        limits = self.thresholds
        resting = self._speed <= limits.rest
        if self._state in ("moving", "manual"):
            self._seg_t.append(stamp)
            self._seg_q.append(q)
            if len(self._seg_t) > opts.max_samples:
                self._abort("too_many_samples", f"segment longer than max_samples = {opts.max_samples}")
                return None
        if not resting:
            self._rest_since = None
        elif self._rest_since is None:
            self._rest_since = t
            self._rest_index = len(self._seg_t) - 1
        at_rest = self._rest_since is not None and t - self._rest_since >= opts.rest_duration

        if self._state == "manual":
            return None
        if self._state == "moving":
            return self._finish_auto() if at_rest else None
        self._remember(stamp, q)
        if self._state == "waiting_for_rest":
            if at_rest:
                self._state = "idle"
            return None
        if opts.auto_segment and self._speed > limits.move:  # idle and the arm starts moving
            self._begin_auto()
        return None

    def _remember(self, stamp: tuple[float, int], q: np.ndarray) -> None:
        self._history.append((stamp, q, self._speed))
        horizon = stamp[0] - (self._options.pre_roll + _ONSET_LOOKBACK)
        while self._history and self._history[0][0][0] < horizon:
            self._history.popleft()

    def _begin_auto(self) -> None:
        history = list(self._history)
        onset_index = 0
        rest = self.thresholds.rest
        for k in range(len(history) - 2, -1, -1):
            if history[k][2] <= rest:
                onset_index = k
                break
        self._onset = history[onset_index][0][0]
        first = self._onset - self._options.pre_roll
        chosen = [(stamp, q) for stamp, q, _ in history if stamp[0] >= first]
        self._seg_t = [t for t, _ in chosen]
        self._seg_q = [q for _, q in chosen]
        self._history.clear()
        self._state = "moving"
        self._rest_index = -1

    def _finish_auto(self) -> RecordedDemo | None:
        opts = self._options
        assert self._rest_since is not None
        rest_start = self._rest_since
        end = rest_start + opts.post_roll
        cut = max(k for k in range(self._rest_index, len(self._seg_t)) if self._seg_t[k][0] <= end) + 1
        times, positions, start_ns = self._take_segment(cut)
        self._state = "idle"
        problem = self._check(rest_start - self._onset, positions, "automatic segment")
        if problem:
            return None
        return self._demo(times, positions, start_ns, "auto")

    def _discontinuity(self, t: float, jump: Discontinuity) -> RecordedDemo | None:
        """End the segment at an implausible step (the module docstring says how); counted."""
        opts = self._options
        text = f"{jump.describe(self.joint_names)} at t={t:.3f}"
        rested = (
            self._rest_since is not None
            and self._last_t is not None
            and self._last_t - self._rest_since >= min(opts.post_roll, opts.rest_duration)
        )
        if self._state == "moving" and rested:
            self._count(
                "discontinuities",
                f"{text}: the automatic segment before it had come to rest and ends there; "
                "searching for rest again",
            )
            demo = self._finish_auto()
            self._history.clear()
            self._clear_segment("waiting_for_rest")
            return demo
        self._abort("discontinuities", f"{text} (a jump, not a motion); searching for rest again")
        return None

    def _check_stuck(self, t: float) -> None:
        """Warn once when the arm has not come to rest, or has been moving, for ``STUCK_WARNING`` s."""
        if self._state == "waiting_for_rest":
            if self._waiting_since is None:
                self._waiting_since = t
            kind, since = "no_rest", self._waiting_since
        else:
            self._waiting_since = None
            if self._state != "moving":
                return
            kind, since = "long_motion", self._onset
        if kind in self._warned or t - since < STUCK_WARNING:
            return
        self._warned.append(kind)
        opts, limits, floor = self._options, self.thresholds, self._noise.floor
        seen = self._noise.summary(t - STUCK_WARNING)
        what = (
            "has not come to rest"
            if kind == "no_rest"
            else "has seemingly been moving, far longer than a demo lasts,"
        )
        floor_text = "not yet estimated" if floor is None else f"{floor:.3g} rad/s"
        self._event(
            kind,
            f"the arm {what} for {t - since:.0f} s: over the last {STUCK_WARNING:.0f} s its filtered joint "
            f"speed was {seen.median:.3g} rad/s (median of {WINDOW:g} s windows, lowest {seen.lowest:.3g}), "
            f"the rest threshold is {limits.rest:.3g} rad/s for {opts.rest_duration:g} s (noise floor "
            f"{floor_text}, noise_factor {opts.noise_factor:g}, bounds rest_speed {opts.rest_speed:g} .. "
            f"max_rest_speed {opts.max_rest_speed:g}). If the arm is still, its sensor noise is above the "
            "threshold: raise max_rest_speed (or rest_speed); no demo is cut until it comes to rest",
        )

    def _take_segment(self, cut: int) -> tuple[np.ndarray, np.ndarray, int]:
        """Times, positions and first stamp (ns) of the first ``cut`` segment samples; the rest
        go back into the history."""
        times = np.array([stamp[0] for stamp in self._seg_t[:cut]], dtype=float)
        positions = np.array(self._seg_q[:cut], dtype=float).reshape(len(times), len(self.joint_names))
        start_ns = self._seg_t[0][1] if cut else 0
        speed = self._speed
        for stamp, q in zip(self._seg_t[cut:], self._seg_q[cut:]):
            self._history.append((stamp, q, speed))
        self._seg_t, self._seg_q = [], []
        return times, positions, start_ns

    def _check(self, duration: float, positions: np.ndarray, what: str) -> str:
        """Empty string if the segment is acceptable, else the reason (counted)."""
        opts = self._options
        if duration < opts.min_duration:
            text = f"motion of {duration:.3f} s is shorter than min_duration = {opts.min_duration} s"
            self._count("too_short", f"{what} rejected: {text}")
            return text
        length = path_length(positions)
        if length < opts.min_path:
            text = f"joint-space path of {length:.4f} rad is shorter than min_path = {opts.min_path} rad"
            self._count("too_little_motion", f"{what} rejected: {text}")
            return text
        return ""

    def _demo(self, times: np.ndarray, positions: np.ndarray, start_ns: int, trigger: str) -> RecordedDemo:
        raw = times.shape[0]
        relative = times - times[0]
        relative, positions = resample_demo(relative, positions, self._options.max_points)
        self.demos_finished += 1
        return RecordedDemo(
            start_ns=start_ns,
            times=relative,
            positions=positions,
            joint_names=self.joint_names,
            raw_samples=raw,
            trigger=trigger,
        )

    def _clear_segment(self, state: str) -> None:
        self._seg_t, self._seg_q = [], []
        self._state = state

    def _abort(self, key: str, reason: str) -> None:
        if self.recording:
            what = "manual recording" if self._state == "manual" else "automatic segment"
            text = f"{what} of {len(self._seg_t)} samples aborted: {reason}"
            self._last_abort = reason
        else:
            text = reason
        self._count(key, text)
        self._history.clear()
        self._clear_segment("waiting_for_rest")

    def _drop(self, key: str, text: str) -> None:
        self._count(key, text)

    def _count(self, key: str, text: str) -> None:
        self.counts[key] += 1
        self._event(key, text)

    def _event(self, key: str, text: str) -> None:
        self._events.append(SegmentEvent(key, text))
