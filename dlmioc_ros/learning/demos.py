"""Demonstrations: frozen, validated domain types, each carrying its planning context γ.

Four kinds, from most to least informative (paper II-B, V):

* ``JointTrajectoryDemo``: a recorded joint-space trajectory (kinesthetic teaching): noisy, any
  number of samples, any timing.  It is resampled equidistantly along its joint-space path to
  the planner's T + 1 rows (``joint_path_rows``).
* ``SketchDemo``: an end-effector path sketch: any number of 3-D points, no timing.
* ``FinalConfigurationDemo``: only the configuration at t = T.
* ``GraspPointDemo``: only the point (on an object) where the hand should end.

Joint values are radians, positions metres in the robot model's world frame.  Joint-valued demos
keep the joint names they were recorded with; ``conform(model)`` checks them against an
``ArmModel`` (names, count, limits) and reorders the columns into ``ArmModel.joint_names``.
``reference(model, rows)`` turns a demo into the arrays the losses compare plans with.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar, Self, Sequence, Union, cast

import numpy as np

from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.planning.scene import PlanningContext
from dlmioc_ros.robot import ArmModel

__all__ = [
    "DEFAULT_LIMIT_TOLERANCE",
    "DEMO_TYPES",
    "MAX_DEMO_SAMPLES",
    "PATH_SMOOTHING",
    "Demonstration",
    "DemoReference",
    "FinalConfigurationDemo",
    "GraspPointDemo",
    "JointTrajectoryDemo",
    "SketchDemo",
    "joint_path_rows",
    "path_length",
    "resample_path",
]

# Recorded joint states may overshoot a limit a little (sensor noise, soft limits); beyond this
# (radians, ≈ 3°) the demo more likely has wrong units or a wrong joint mapping.
DEFAULT_LIMIT_TOLERANCE = 0.05
# How far (metres) a grasp point may lie outside the grasp object's bounding cylinder.
GRASP_POINT_TOLERANCE = 0.05
# Joint-space arc length is measured on a copy smoothed over this many planner steps
# (see joint_path_rows).
PATH_SMOOTHING = 0.75
# Cap on samples per demo: a recording this long is a mistake, and losses are O(samples).
MAX_DEMO_SAMPLES = 100_000


def _frozen(arr: np.ndarray) -> np.ndarray:
    arr.setflags(write=False)
    return arr


def _numeric(value: object, name: str, ndim: int, last: int | None) -> np.ndarray:
    """A float copy of ``value`` with ``ndim`` (1 or 2) axes, the last one ``last`` long (None: any)."""
    try:
        arr = np.array(value, dtype=float, copy=True)
    except (TypeError, ValueError) as err:
        raise LearningError(f"{name} is not a numeric array: {err}") from err
    if arr.ndim != ndim or (last is not None and arr.shape[-1] != last):
        size = "n" if last is None else last
        want = f"(M, {size})" if ndim == 2 else f"({size},)"
        raise LearningError(f"{name} must have shape {want}, got {arr.shape}")
    return arr


def _points(value: object, name: str, width: int | None, *, min_rows: int = 2) -> np.ndarray:
    """A finite (M, width) float array with min_rows <= M <= MAX_DEMO_SAMPLES."""
    arr = _numeric(value, name, 2, width)
    if arr.shape[0] < min_rows:
        raise LearningError(f"{name} needs at least {min_rows} points, got {arr.shape[0]}")
    if arr.shape[0] > MAX_DEMO_SAMPLES:
        raise LearningError(f"{name} has {arr.shape[0]} points, more than {MAX_DEMO_SAMPLES}")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if np.any(bad):
        raise LearningError(f"{name} contains NaN or inf in rows {np.flatnonzero(bad)[:10].tolist()}")
    return _frozen(arr)


def _vector(value: object, name: str, size: int | None) -> np.ndarray:
    arr = _numeric(value, name, 1, size)
    if not np.all(np.isfinite(arr)):
        raise LearningError(f"{name} contains NaN or inf: {arr}")
    return _frozen(arr)


def _names(value: Sequence[str] | None, name: str, count: int) -> tuple[str, ...] | None:
    if value is None:
        return None
    names = tuple(str(v) for v in value)
    if len(names) != count:
        raise LearningError(f"{name} has {len(names)} names for {count} columns")
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise LearningError(f"{name} contains duplicates: {dup}")
    return names


def _check_context(context: object, owner: str) -> None:
    if not isinstance(context, PlanningContext):
        raise LearningError(f"{owner}.context must be a PlanningContext, got {type(context).__name__}")


def _model_columns(model: ArmModel, names: tuple[str, ...] | None, count: int, owner: str) -> np.ndarray:
    """Column permutation taking demo columns to model joint order (names, count checked)."""
    if names is None:
        if count != model.n_joints:
            raise LearningError(
                f"{owner} has {count} joints but the model has {model.n_joints} {list(model.joint_names)}; "
                "pass joint_names to map columns by name"
            )
        return np.arange(count)
    unknown = [n for n in names if n not in model.joint_names]
    missing = [n for n in model.joint_names if n not in names]
    if unknown or missing:
        raise LearningError(
            f"{owner}.joint_names do not match the model: unknown {unknown}, missing {missing}"
        )
    return np.array([names.index(n) for n in model.joint_names], dtype=int)


def _check_limits(model: ArmModel, q: np.ndarray, tolerance: float, owner: str) -> None:
    """Raise naming the worst joint if any sample is outside the limits by more than tolerance."""
    q = np.atleast_2d(q)
    excess = np.maximum(q - model.upper, model.lower - q)  # > 0 outside the limits
    worst = np.unravel_index(int(np.argmax(excess)), excess.shape)
    if excess[worst] > tolerance:
        joint = model.joint_names[worst[1]]
        raise LearningError(
            f"{owner} is outside the joint limits of {joint} by {excess[worst]:.4f} rad at sample {worst[0]} "
            f"(q = {q[worst]:.4f}, limits [{model.lower[worst[1]]:.4f}, {model.upper[worst[1]]:.4f}], "
            f"tolerance {tolerance} rad)"
        )


def _check_context_size(model: ArmModel, context: PlanningContext, owner: str) -> None:
    if context.q_start.shape != (model.n_joints,):
        raise LearningError(
            f"{owner}.context.q_start has shape {context.q_start.shape}, "
            f"the model has {model.n_joints} joints"
        )


def path_length(points: np.ndarray) -> float:
    """Length of a polyline (M, d), in the points' units."""
    points = np.asarray(points, dtype=float)
    return float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))


def _smoothed(points: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian-smoothed copy of a path (σ in samples), padded by straight-line extrapolation.

    The pads continue a least-squares line through the first / last ~3σ samples: a smooth path
    keeps its end speed (constant padding would shorten the ends), and a noisy end sample is
    averaged rather than mirrored (point reflection doubles its noise).
    """
    from scipy.ndimage import gaussian_filter1d

    pad = int(math.ceil(4.0 * sigma))
    n = min(points.shape[0], max(2, int(math.ceil(3.0 * sigma))))
    design = np.stack([np.ones(n), np.arange(n, dtype=float)], axis=1)
    head_fit = np.linalg.lstsq(design, points[:n], rcond=None)[0]
    tail_fit = np.linalg.lstsq(design, points[::-1][:n], rcond=None)[0]
    head = head_fit[0] + head_fit[1] * -np.arange(pad, 0, -1, dtype=float)[:, None]
    tail = tail_fit[0] + tail_fit[1] * -np.arange(1, pad + 1, dtype=float)[:, None]
    padded = np.concatenate([head, points, tail])
    return cast(
        np.ndarray, gaussian_filter1d(padded, sigma, axis=0, mode="nearest")[pad : pad + points.shape[0]]
    )


def resample_path(points: np.ndarray, rows: int, *, smoothing: float = 0.0) -> np.ndarray:
    """``rows`` points equidistant in arc length along the polyline ``points`` (M, d).

    The first and last points are kept.  Timing is ignored: a demo that pauses (repeated samples)
    gives the same result as one that does not.  A path of zero length gives ``rows`` copies of
    its first point.

    Args:
        smoothing: σ in samples of a Gaussian filter applied to a copy of the path on which the
            arc length is *measured*; the returned points still lie on the given polyline.  0
            measures on the raw path.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[0] < 1:
        raise LearningError(f"resample_path needs (M, d) points, got {points.shape}")
    if rows < 2:
        raise LearningError(f"resample_path needs rows >= 2, got {rows}")
    if not (math.isfinite(smoothing) and smoothing >= 0):
        raise LearningError(f"resample_path smoothing must be >= 0 samples, got {smoothing!r}")
    guide = _smoothed(points, smoothing) if smoothing > 0 and points.shape[0] > 2 else points
    arc = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(guide, axis=0), axis=1))))
    total = arc[-1]
    if total <= 1e-12:
        return np.repeat(points[:1], rows, axis=0)
    keep = np.concatenate(([True], np.diff(arc) > 0.0))  # np.interp needs increasing abscissae
    arc, pts = arc[keep], points[keep]
    target = np.linspace(0.0, total, rows)
    return np.stack([np.interp(target, arc, pts[:, j]) for j in range(pts.shape[1])], axis=1)


def joint_path_rows(positions: np.ndarray, rows: int) -> np.ndarray:
    """A joint trajectory (M, n) resampled to ``rows`` rows equidistant along its joint-space path.

    This is how both joint demos and plans are brought to the same rows before key points are
    compared.  Two passes: first equidistant along the raw path (at least 4 samples per row),
    which removes the timing — pauses and speed changes; then equidistant along that path's
    arc length measured on a copy smoothed over ``PATH_SMOOTHING`` rows.  On a raw noisy
    recording, noise lengthens the path unevenly and the accumulated error shifts rows along the
    path — a structured error that θ then fits (in the recovery benchmark, white 2 cm key-point
    noise let the learned θ fit the training demos ~10 % better than the true θ and generalize
    worse).  Demos and plans get the same rule, so a demo identical to a plan gives identical rows.
    """
    positions = np.asarray(positions, dtype=float)
    dense = max(positions.shape[0], 4 * (rows - 1) + 1)
    uniform = resample_path(positions, dense)
    return resample_path(uniform, rows, smoothing=PATH_SMOOTHING * (dense - 1) / (rows - 1))


@dataclass(frozen=True)
class DemoReference:
    """What the losses compare a plan with: one demonstration at one planner horizon.

    Only the fields the demo kind provides are set; loss terms use those they need.

    Attributes:
        rows: T + 1, the number of rows of the planner's trajectory.
        joint_trajectory: (T + 1, n) demo resampled along its joint-space path, model joint order.
        key_points: (T + 1, K, 3) key-point positions of ``joint_trajectory``, metres, world.
        sketch: (P, 3) sketched end-effector path, metres, world.
        final_configuration: (n,) demonstrated q_T, radians, model joint order.
        final_key_points: (K, 3) key-point positions of the final configuration.
        grasp_point: (3,) point the end effector should reach at t = T, metres, world.
    """

    rows: int
    joint_trajectory: np.ndarray | None = None
    key_points: np.ndarray | None = None
    sketch: np.ndarray | None = None
    final_configuration: np.ndarray | None = None
    final_key_points: np.ndarray | None = None
    grasp_point: np.ndarray | None = None

    def __post_init__(self) -> None:
        if int(self.rows) != self.rows or self.rows < 2:
            raise LearningError(f"DemoReference.rows must be an integer >= 2, got {self.rows!r}")
        for name in ("joint_trajectory", "key_points"):
            arr = getattr(self, name)
            if arr is not None and arr.shape[0] != self.rows:
                raise LearningError(f"DemoReference.{name} has {arr.shape[0]} rows, expected {self.rows}")


class _Demo:
    """What every demonstration kind shares: its context is checked when the demo is made and
    against the model it is fitted to (``conform``); each kind adds its own checks."""

    context: PlanningContext

    def __post_init__(self) -> None:
        _check_context(self.context, type(self).__name__)
        self._check()

    def _check(self) -> None:
        """Check (and store as read-only arrays) the kind's own fields."""

    def conform(self, model: ArmModel, *, limit_tolerance: float = DEFAULT_LIMIT_TOLERANCE) -> Self:
        """This demo checked against ``model`` (and, for joint-space demos, with its joints in
        ``model.joint_names`` order)."""
        _check_context_size(model, self.context, type(self).__name__)
        return self._conformed(model, limit_tolerance)

    def _conformed(self, model: ArmModel, limit_tolerance: float) -> Self:
        return self


@dataclass(frozen=True)
class _JointSpaceDemo(_Demo):
    """Joint values with the joints on their last axis, named by ``joint_names``: checked,
    reordered to a model's joints and limit-checked alike by both joint-space demo kinds."""

    context: PlanningContext
    positions: np.ndarray
    joint_names: tuple[str, ...] | None = None
    label: str = ""

    _rows: ClassVar[bool]  # positions are (M, n) rows of a path, not one (n,) configuration

    def _check(self) -> None:
        owner = type(self).__name__
        where = f"{owner}.positions"
        positions = (
            _points(self.positions, where, None) if self._rows else _vector(self.positions, where, None)
        )
        object.__setattr__(self, "positions", positions)
        names = _names(self.joint_names, f"{owner}.joint_names", positions.shape[-1])
        object.__setattr__(self, "joint_names", names)

    def _conformed(self, model: ArmModel, limit_tolerance: float) -> Self:
        owner = type(self).__name__
        columns = _model_columns(model, self.joint_names, self.positions.shape[-1], owner)
        positions = self.positions[..., columns]
        _check_limits(model, positions, limit_tolerance, f"{owner}.positions")
        return dataclasses.replace(self, positions=positions, joint_names=model.joint_names)


@dataclass(frozen=True)
class JointTrajectoryDemo(_JointSpaceDemo):
    """A full joint-space demonstration (e.g. kinesthetic teaching), noisy, any sampling.

    Attributes:
        context: planning context γ the demo was recorded in (start, goal, obstacles).
        positions: (M, n) joint values in radians, M >= 2, columns in ``joint_names`` order.
        joint_names: names of the M columns; ``None`` means the model's joint order.
        label: free text for reports (e.g. the bag it came from).
        times: (M,) seconds of each sample (any origin, strictly increasing), or ``None`` for an
            untimed demo; the losses ignore it, the duration model (``learning.timing``) learns
            from it.
    """

    times: np.ndarray | None = None

    _rows: ClassVar[bool] = True

    def _check(self) -> None:
        super()._check()
        if self.times is not None:
            where = "JointTrajectoryDemo.times"
            times = _vector(self.times, where, self.positions.shape[0])
            if np.any(np.diff(times) <= 0):
                raise LearningError(f"{where} must increase strictly")
            object.__setattr__(self, "times", _frozen(times))

    def reference(self, model: ArmModel, rows: int) -> DemoReference:
        q = joint_path_rows(self.conform(model).positions, rows)
        return DemoReference(
            rows=rows, joint_trajectory=_frozen(q), key_points=_frozen(model.key_point_positions(q))
        )


@dataclass(frozen=True)
class SketchDemo(_Demo):
    """A sketched end-effector path: points in order along the path, no timing.

    Attributes:
        context: planning context γ of the sketch.
        points: (P, 3) path points in metres, world frame, P >= 2, not all identical.
        label: free text for reports.
    """

    context: PlanningContext
    points: np.ndarray
    label: str = ""

    def _check(self) -> None:
        points = _points(self.points, "SketchDemo.points", 3)
        if path_length(points) <= 1e-9:
            raise LearningError("SketchDemo.points has zero length: all points coincide")
        object.__setattr__(self, "points", points)

    def reference(self, model: ArmModel, rows: int) -> DemoReference:
        self.conform(model)
        return DemoReference(rows=rows, sketch=self.points)


@dataclass(frozen=True)
class FinalConfigurationDemo(_JointSpaceDemo):
    """Only the demonstrated configuration at t = T (posture and grasp, paper V-E).

    Attributes:
        context: planning context γ.
        positions: (n,) joint values in radians, in ``joint_names`` order.
        joint_names: names of the n entries; ``None`` means the model's joint order.
        label: free text for reports.
    """

    _rows: ClassVar[bool] = False

    def reference(self, model: ArmModel, rows: int) -> DemoReference:
        q = self.conform(model).positions
        return DemoReference(
            rows=rows, final_configuration=q, final_key_points=_frozen(model.key_point_positions(q))
        )


@dataclass(frozen=True)
class GraspPointDemo(_Demo):
    """Only the demonstrated grasp point: where the end effector should be at t = T.

    Attributes:
        context: planning context γ, usually with a ``grasp_object``.
        point: (3,) grasp point on the object surface or axis, metres, world frame.
        label: free text for reports.
    """

    context: PlanningContext
    point: np.ndarray
    label: str = ""

    def _check(self) -> None:
        object.__setattr__(self, "point", _vector(self.point, "GraspPointDemo.point", 3))

    def _conformed(self, model: ArmModel, limit_tolerance: float) -> Self:
        obj = self.context.grasp_object
        if obj is not None:
            # A point far off the object is a frame or unit mistake, not a grasp.
            rel = self.point - obj.base
            height = float(rel @ obj.axis)
            radial = float(np.linalg.norm(rel - height * obj.axis))
            reach = float(np.max(obj.profile_radii)) + GRASP_POINT_TOLERANCE
            if not (-GRASP_POINT_TOLERANCE <= height <= obj.height + GRASP_POINT_TOLERANCE) or radial > reach:
                raise LearningError(
                    f"GraspPointDemo.point is not on the grasp object: height {height:.3f} m along its axis "
                    f"(object height {obj.height:.3f} m), {radial:.3f} m from the axis (widest radius "
                    f"{float(np.max(obj.profile_radii)):.3f} m, tolerance {GRASP_POINT_TOLERANCE} m)"
                )
        return self

    def reference(self, model: ArmModel, rows: int) -> DemoReference:
        self.conform(model)
        return DemoReference(rows=rows, grasp_point=self.point)


Demonstration = Union[JointTrajectoryDemo, SketchDemo, FinalConfigurationDemo, GraspPointDemo]
DEMO_TYPES = (JointTrajectoryDemo, SketchDemo, FinalConfigurationDemo, GraspPointDemo)
