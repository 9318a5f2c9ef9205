"""Learned timing: a duration model fitted to the demos' own timing, and time-aligned errors.

The planner's trajectory has T + 1 rows spaced ``duration / T`` apart, rest to rest; with one fixed
duration every reach takes as long, while people move short reaches faster than long ones.  The
demos carry their timing (``JointTrajectoryDemo.times``), so the tuner fits

    duration(γ) = clip(intercept + slope · distance(γ), low, high)

where ``distance`` is the straight-line distance in metres from the end effector at the start
configuration to the goal (``context_distance``).  The fit is robust (Theil–Sen, slope ≥ 0): one
demo recorded with a pause, or a hand that lingered, does not tilt it.

**What a demo's duration is.**  A recording starts and ends at rest, with an arbitrary amount of
rest around the motion, and the rest carries sensor noise.  The *span* of a motion is the time from
where the arm has left the start by ``SPAN_PROGRESS`` of the start→end distance (joint space) to
where it is that close to the end; noise at rest (~1 mrad) is far below that threshold on any real
reach.  The planner's plans spend a fraction f(D) of their duration D inside that span
(``planner_span_fraction``: measured on the bundled arm, 0.91 at 0.5 s to 0.965 at 6 s — shorter
motions are dominated by the acceleration cost and start more gently —, within ±0.005 over
default and random θ; a test keeps the table true), so a demo whose span is S is matched by the
plan of duration D with f(D)·D = S.

**Errors in cm.**  ``timing_free_error``: mean key-point distance between demo and plan after both
are resampled along their joint-space paths (the rows the paper's key-point loss compares), so
speed does not count.  ``time_aligned_error``: mean key-point distance at equal times, both
measured from the start of their spans (a recording's leading rest is arbitrary), each held at
its end once it is over: what a user watching the robot next to the demo sees.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from scipy import stats

from dlmioc_ros.learning.demos import JointTrajectoryDemo, joint_path_rows
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.planning import JointGoal, PlanningContext, PositionGoal
from dlmioc_ros.planning.scene import MAX_DURATION
from dlmioc_ros.robot import ArmModel

__all__ = [
    "PLANNER_SPAN_FRACTIONS",
    "SPAN_PROGRESS",
    "DurationModel",
    "context_distance",
    "demo_duration",
    "fit_demo_durations",
    "fit_duration_model",
    "motion_span",
    "planner_span_fraction",
    "time_aligned_error",
    "timed_context",
    "timing_free_error",
]

SPAN_PROGRESS = 0.02
# (duration s, share of it inside the span) of the planner's plans, T = 20, median over 10 random
# reaches and 4 θ (default + 3 random); between the rows the fraction is interpolated in log D.
PLANNER_SPAN_FRACTIONS: tuple[tuple[float, float], ...] = (
    (0.5, 0.913),
    (0.7, 0.926),
    (1.0, 0.938),
    (1.5, 0.948),
    (2.0, 0.953),
    (3.0, 0.958),
    (4.0, 0.962),
    (6.0, 0.965),
)
# Shortest duration a fit may predict (s); the planner's rows get too dense to mean anything below.
MIN_DURATION = 0.1
# Samples of the time-aligned comparison (key points at equal times).
_ALIGNED_SAMPLES = 60


def motion_span(times: np.ndarray, positions: np.ndarray) -> tuple[float, float]:
    """(onset, offset) in seconds of a motion (M,) × (M, n): where it has left the start by
    ``SPAN_PROGRESS`` of the start→end joint-space distance, and the last time it is still that
    far from the end.

    Raises ``LearningError`` for a motion without a start→end distance (it never went anywhere).
    """
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if times.ndim != 1 or positions.ndim != 2 or positions.shape[0] != times.shape[0] or times.size < 2:
        raise LearningError(
            f"motion_span needs (M,) times and (M, n) positions, got {times.shape} and {positions.shape}"
        )
    # Sensor noise: start and end are medians over the first / last (at most 5) samples still at
    # rest — within a quarter of the threshold of the first / last one.  A plan's sparse rows are
    # farther apart than that, so it gives its first / last row alone.
    rough = float(np.linalg.norm(positions[-1] - positions[0]))
    start = _rest_median(positions[:5], 0.25 * SPAN_PROGRESS * rough)
    end = _rest_median(positions[::-1][:5], 0.25 * SPAN_PROGRESS * rough)
    distance = float(np.linalg.norm(end - start))
    if not distance > 1e-6:
        raise LearningError("the motion's start and end coincide: it has no duration to learn from")
    threshold = SPAN_PROGRESS * distance
    left = np.linalg.norm(positions - start, axis=1) >= threshold
    away = np.linalg.norm(positions - end, axis=1) >= threshold
    onset = _crossing(times, positions, start, threshold, int(np.argmax(left)), rising=True)
    last = positions.shape[0] - 1 - int(np.argmax(away[::-1]))
    offset = _crossing(times, positions, end, threshold, last, rising=False)
    return onset, max(offset, onset)


def _rest_median(samples: np.ndarray, radius: float) -> np.ndarray:
    """Median of the leading ``samples`` within ``radius`` of the first one."""
    near = np.linalg.norm(samples - samples[0], axis=1) <= radius
    count = int(np.argmin(near)) if not near.all() else near.size
    return np.asarray(np.median(samples[: max(1, count)], axis=0), dtype=float)


def _crossing(
    times: np.ndarray, positions: np.ndarray, anchor: np.ndarray, threshold: float, i: int, *, rising: bool
) -> float:
    """The time between samples where the distance to ``anchor`` crosses ``threshold`` (linear
    interpolation; sample ``i`` is the first beyond it when ``rising``, the last beyond it when not):
    a plan has only T + 1 rows, so the crossing must not snap to a row."""
    j = i - 1 if rising else i + 1
    if j < 0 or j >= times.size:
        return float(times[i])
    d_i = float(np.linalg.norm(positions[i] - anchor))
    d_j = float(np.linalg.norm(positions[j] - anchor))
    if abs(d_i - d_j) < 1e-15:
        return float(times[i])
    w = (threshold - d_j) / (d_i - d_j)
    return float(times[j] + min(max(w, 0.0), 1.0) * (times[i] - times[j]))


def planner_span_fraction(duration: float) -> float:
    """Share of a plan of ``duration`` seconds inside its motion span (``PLANNER_SPAN_FRACTIONS``)."""
    table = np.array(PLANNER_SPAN_FRACTIONS)
    return float(np.interp(math.log(max(duration, 1e-9)), np.log(table[:, 0]), table[:, 1]))


def demo_duration(demo: JointTrajectoryDemo) -> float | None:
    """The planner duration (s) whose plan spans as long as the timed demo's motion; ``None``
    without timing.  f(D) varies slowly, so a few fixed-point steps of D = S / f(D) settle it."""
    if demo.times is None:
        return None
    onset, offset = motion_span(demo.times, demo.positions)
    span = offset - onset
    duration = span / planner_span_fraction(2.0)
    for _ in range(4):
        duration = span / planner_span_fraction(duration)
    return duration


def context_distance(model: ArmModel, context: PlanningContext) -> float:
    """Metres from the end effector at ``q_start`` to where the context's goal puts it: the goal
    position, the end effector of a joint goal, or the grasp object's centre of mass."""
    here = model.end_effector_positions(context.q_start)[0]
    goal = context.goal
    if isinstance(goal, PositionGoal):
        there = np.asarray(goal.position, dtype=float)
    elif isinstance(goal, JointGoal):
        there = model.end_effector_positions(goal.positions)[0]
    elif context.grasp_object is not None:
        obj = context.grasp_object
        there = np.asarray(obj.base) + obj.center_of_mass_height * np.asarray(obj.axis)
    else:  # PlanningContext refuses a context without goal and object
        raise LearningError("a context needs a goal or a grasp object")
    return float(np.linalg.norm(there - here))


@dataclass(frozen=True)
class DurationModel:
    """duration(γ) = clip(intercept + slope · distance(γ), low, high), seconds.

    Attributes:
        intercept: seconds at zero distance.
        slope: seconds per metre of end-effector start→goal distance, >= 0.
        low, high: bounds of a prediction in seconds, 0 < low <= high (half the shortest and twice
            the longest demo duration it was fitted to: no wild extrapolation).
        demos: how many timed demos it was fitted to.
        spread: median absolute deviation (s) of those demos' durations from the fit.
    """

    intercept: float
    slope: float
    low: float
    high: float
    demos: int
    spread: float = 0.0

    def __post_init__(self) -> None:
        for name in ("intercept", "slope", "low", "high", "spread"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise LearningError(f"DurationModel.{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.slope < 0:
            raise LearningError(f"DurationModel.slope must be >= 0 s/m, got {self.slope}")
        if not (MIN_DURATION <= self.low <= self.high <= MAX_DURATION):
            raise LearningError(
                f"DurationModel bounds must satisfy {MIN_DURATION} <= low <= high <= {MAX_DURATION} s, "
                f"got low {self.low}, high {self.high}"
            )
        if int(self.demos) != self.demos or self.demos < 1:
            raise LearningError(f"DurationModel.demos must be a positive integer, got {self.demos!r}")

    def predict(self, distance: float) -> float:
        """Duration in seconds for an end-effector start→goal distance in metres."""
        return float(min(max(self.intercept + self.slope * float(distance), self.low), self.high))

    def duration(self, model: ArmModel, context: PlanningContext) -> float:
        return self.predict(context_distance(model, context))

    def to_dict(self) -> dict[str, float | int]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "DurationModel":
        """The model from ``to_dict`` output; ``LearningError`` for missing or bad entries."""
        try:
            return cls(**{f.name: values[f.name] for f in dataclasses.fields(cls) if f.name in values})
        except TypeError as err:
            raise LearningError(f"not a duration model: {err}") from err


def fit_duration_model(distances: Sequence[float], durations: Sequence[float]) -> DurationModel | None:
    """Theil–Sen fit of durations (s) on distances (m); ``None`` without samples.

    One or two demos (or a negative slope) give a constant model at their median duration.
    """
    d = np.asarray(distances, dtype=float)
    y = np.asarray(durations, dtype=float)
    if d.shape != y.shape or d.ndim != 1:
        raise LearningError(f"fit_duration_model needs matching (N,) arrays, got {d.shape} and {y.shape}")
    keep = np.isfinite(d) & np.isfinite(y) & (y > 0)
    d, y = d[keep], y[keep]
    if y.size == 0:
        return None
    slope, intercept = 0.0, float(np.median(y))
    if y.size >= 3 and np.ptp(d) > 1e-9:
        fitted_slope, fitted_intercept = stats.theilslopes(y, d, method="joint")[:2]
        if fitted_slope > 0:
            slope, intercept = float(fitted_slope), float(fitted_intercept)
    residuals = y - (intercept + slope * d)
    low = min(max(MIN_DURATION, 0.5 * float(y.min())), MAX_DURATION)
    high = max(low, min(MAX_DURATION, 2.0 * float(y.max())))
    return DurationModel(
        intercept=intercept,
        slope=slope,
        low=low,
        high=high,
        demos=int(y.size),
        spread=float(np.median(np.abs(residuals))),
    )


def fit_demo_durations(model: ArmModel, demos: Iterable[object]) -> DurationModel | None:
    """The duration model of the timed joint-trajectory demos among ``demos`` (others, and demos
    that never leave their start, give no timing); ``None`` when none is timed."""
    distances, durations = [], []
    for demo in demos:
        if not isinstance(demo, JointTrajectoryDemo):
            continue
        try:
            duration = demo_duration(demo)
        except LearningError:  # no start→end distance: nothing to time
            continue
        if duration is not None:
            distances.append(context_distance(model, demo.context))
            durations.append(duration)
    return fit_duration_model(distances, durations)


def timed_context(
    context: PlanningContext, model: ArmModel, durations: DurationModel | None
) -> PlanningContext:
    """``context`` with the model's duration (unchanged without a model)."""
    if durations is None:
        return context
    return dataclasses.replace(context, duration=durations.duration(model, context))


def timing_free_error(model: ArmModel, demo: JointTrajectoryDemo, trajectory: np.ndarray) -> float:
    """Mean key-point distance (m) between demo and plan, both resampled along their joint paths."""
    trajectory = np.asarray(trajectory, dtype=float)
    rows = trajectory.shape[0]
    demo_rows = joint_path_rows(demo.conform(model).positions, rows)
    plan_rows = joint_path_rows(trajectory, rows)
    gap = model.key_point_positions(plan_rows) - model.key_point_positions(demo_rows)
    return float(np.mean(np.linalg.norm(gap, axis=-1)))


def time_aligned_error(
    model: ArmModel, demo: JointTrajectoryDemo, trajectory: np.ndarray, dt: float
) -> float:
    """Mean key-point distance (m) at equal times from both spans' onsets (module docstring)."""
    if demo.times is None:
        raise LearningError("a time-aligned error needs a demo with timing")
    trajectory = np.asarray(trajectory, dtype=float)
    if not (math.isfinite(dt) and dt > 0):
        raise LearningError(f"time_aligned_error needs a positive dt, got {dt!r}")
    positions = demo.conform(model).positions
    demo_times = np.asarray(demo.times, dtype=float)
    plan_times = np.arange(trajectory.shape[0]) * dt
    demo_on, demo_off = motion_span(demo_times, positions)
    plan_on, plan_off = motion_span(plan_times, trajectory)
    horizon = max(demo_off - demo_on, plan_off - plan_on)
    clock = np.linspace(0.0, horizon, _ALIGNED_SAMPLES)
    demo_q = _at(demo_times, positions, demo_on + clock)
    plan_q = _at(plan_times, trajectory, plan_on + clock)
    gap = model.key_point_positions(plan_q) - model.key_point_positions(demo_q)
    return float(np.mean(np.linalg.norm(gap, axis=-1)))


def _at(times: np.ndarray, positions: np.ndarray, when: np.ndarray) -> np.ndarray:
    """Positions linearly interpolated at ``when``, held at the first / last sample outside."""
    return np.stack([np.interp(when, times, positions[:, j]) for j in range(positions.shape[1])], axis=1)
