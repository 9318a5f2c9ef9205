"""Planning context γ: start configuration, goal, obstacles and object, as validated frozen types.

All positions are metres in the robot model's world frame; joint values are radians in the
model's joint order (``ArmModel.joint_names``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Union

import numpy as np

from dlmioc_ros.errors import DlmiocError

__all__ = [
    "Cylinder",
    "GraspObject",
    "JointGoal",
    "Obstacle",
    "PlanningContext",
    "PlanningError",
    "PositionGoal",
    "Sphere",
    "Goal",
    "MAX_DURATION",
]

# Longest motion a context may ask for, in seconds (the nodes' ``duration`` parameter range).
MAX_DURATION = 120.0


class PlanningError(DlmiocError, ValueError):
    """Invalid planning input: malformed context, options or weights."""


def _vector(value: object, name: str, size: int | None = None) -> np.ndarray:
    arr = np.array(value, dtype=float, copy=True)
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"({size},)" if size is not None else "(n,)"
        raise PlanningError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise PlanningError(f"{name} contains NaN or inf: {arr}")
    arr.setflags(write=False)
    return arr


def _positive(value: float, name: str) -> float:
    value = float(value)
    if not (np.isfinite(value) and value > 0.0):
        raise PlanningError(f"{name} must be finite and > 0, got {value!r}")
    return value


def _unit(value: object, name: str) -> np.ndarray:
    arr = np.array(_vector(value, name, 3))
    norm = float(np.linalg.norm(arr))
    if norm < 1e-9:
        raise PlanningError(f"{name} must be a non-zero 3-vector, got {arr}")
    # A vector that is already unit (to rounding) is kept bit for bit, so normalizing twice (a
    # context sent over the wire and rebuilt) changes nothing: remote plans equal in-process ones.
    if abs(norm - 1.0) > 8 * np.finfo(float).eps:
        arr /= norm
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class Sphere:
    """Spherical obstacle.

    Attributes:
        center: (3,) centre in metres, world frame.
        radius: radius in metres (> 0).
    """

    center: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector(self.center, "Sphere.center", 3))
        object.__setattr__(self, "radius", _positive(self.radius, "Sphere.radius"))

    @property
    def axis(self) -> np.ndarray:
        """Axis of the cylindrical workspace metric around a sphere: world vertical."""
        return np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Cylinder:
    """Capped cylinder obstacle (a table leg, a pole, a bottle).

    Attributes:
        center: (3,) centre of the cylinder (mid-height on the axis), metres, world frame.
        axis: (3,) axis direction (normalized on construction).
        radius: radius in metres (> 0).
        half_length: half the height along the axis in metres (> 0).
    """

    center: np.ndarray
    axis: np.ndarray
    radius: float
    half_length: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "center", _vector(self.center, "Cylinder.center", 3))
        object.__setattr__(self, "axis", _unit(self.axis, "Cylinder.axis"))
        object.__setattr__(self, "radius", _positive(self.radius, "Cylinder.radius"))
        object.__setattr__(self, "half_length", _positive(self.half_length, "Cylinder.half_length"))


Obstacle = Union[Sphere, Cylinder]


@dataclass(frozen=True)
class PositionGoal:
    """Reach a position with a frame at t = T, optionally with an orientation.

    Attributes:
        position: (3,) target position of the frame origin, metres, world frame.
        frame: frame name; ``None`` means the model's end effector.
        orientation: optional (3, 3) rotation matrix of the frame in the world; when given the
            goal constraint also asks for ``log3(R_goal^T R) = 0``.
    """

    position: np.ndarray
    frame: str | None = None
    orientation: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _vector(self.position, "PositionGoal.position", 3))
        if self.orientation is not None:
            rot = np.array(self.orientation, dtype=float)
            if rot.shape != (3, 3) or not np.all(np.isfinite(rot)):
                raise PlanningError(
                    f"PositionGoal.orientation must be a finite (3, 3) matrix, got {rot.shape}"
                )
            if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
                raise PlanningError("PositionGoal.orientation must be a rotation matrix")
            rot.setflags(write=False)
            object.__setattr__(self, "orientation", rot)


@dataclass(frozen=True)
class JointGoal:
    """Reach a joint configuration at t = T.

    Attributes:
        positions: (n,) joint values in radians, model joint order.
    """

    positions: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "positions", _vector(self.positions, "JointGoal.positions"))


Goal = Union[PositionGoal, JointGoal]


@dataclass(frozen=True)
class GraspObject:
    """A rotationally symmetric object standing on its base, to be grasped (paper V-E).

    Attributes:
        base: (3,) centre of the bottom face, metres, world frame.
        axis: (3,) symmetry axis pointing from the bottom to the top (normalized).
        height: object height in metres.
        profile_heights: (M,) strictly increasing heights along the axis in [0, height], metres.
        profile_radii: (M,) surface radius at those heights, metres (> 0).
        center_of_mass_height: height of the centre of mass along the axis, metres.
    """

    base: np.ndarray
    axis: np.ndarray
    height: float
    profile_heights: np.ndarray
    profile_radii: np.ndarray
    center_of_mass_height: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "base", _vector(self.base, "GraspObject.base", 3))
        object.__setattr__(self, "axis", _unit(self.axis, "GraspObject.axis"))
        object.__setattr__(self, "height", _positive(self.height, "GraspObject.height"))
        heights = _vector(self.profile_heights, "GraspObject.profile_heights")
        radii = _vector(self.profile_radii, "GraspObject.profile_radii", heights.shape[0])
        if heights.shape[0] < 4:
            raise PlanningError("GraspObject.profile_heights needs at least 4 samples")
        if np.any(np.diff(heights) <= 0) or heights[0] < 0 or heights[-1] > self.height + 1e-9:
            raise PlanningError("GraspObject.profile_heights must increase strictly within [0, height]")
        if np.any(radii <= 0):
            raise PlanningError("GraspObject.profile_radii must be > 0")
        object.__setattr__(self, "profile_heights", heights)
        object.__setattr__(self, "profile_radii", radii)
        com = float(self.center_of_mass_height)
        if not (np.isfinite(com) and 0.0 <= com <= self.height):
            raise PlanningError(f"GraspObject.center_of_mass_height must lie in [0, height], got {com!r}")
        object.__setattr__(self, "center_of_mass_height", com)


@dataclass(frozen=True)
class PlanningContext:
    """The context γ of one motion-optimization problem.

    Attributes:
        q_start: (n,) start configuration q_0 in radians (model joint order), held fixed.
        goal: position / pose goal or joint goal at t = T; ``None`` only with a grasp object,
            whose terminal potential then decides where the hand ends.
        obstacles: spheres and capped cylinders the key points keep a margin from.
        grasp_object: optional object for the grasp terminal potential.
        duration: motion duration in seconds (rest to rest; the time step is duration / T), e.g.
            from a learned duration model; ``None`` = the planner's ``PlannerOptions.duration``.
    """

    q_start: np.ndarray
    goal: Goal | None
    obstacles: tuple[Obstacle, ...] = field(default=())
    grasp_object: GraspObject | None = None
    duration: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "q_start", _vector(self.q_start, "PlanningContext.q_start"))
        if self.goal is not None and not isinstance(self.goal, (PositionGoal, JointGoal)):
            raise PlanningError(
                f"PlanningContext.goal must be a PositionGoal or JointGoal, got {type(self.goal).__name__}"
            )
        if self.goal is None and self.grasp_object is None:
            raise PlanningError("PlanningContext needs a goal or a grasp_object")
        obstacles = tuple(self.obstacles)
        for i, obstacle in enumerate(obstacles):
            if not isinstance(obstacle, (Sphere, Cylinder)):
                raise PlanningError(
                    f"PlanningContext.obstacles[{i}] must be a Sphere or Cylinder, "
                    f"got {type(obstacle).__name__}"
                )
        object.__setattr__(self, "obstacles", obstacles)
        if self.duration is not None:
            duration = float(self.duration)
            if not (math.isfinite(duration) and 0.0 < duration <= MAX_DURATION):
                raise PlanningError(
                    f"PlanningContext.duration must be in (0, {MAX_DURATION}] s, got {self.duration!r}"
                )
            object.__setattr__(self, "duration", duration)
        if isinstance(self.goal, JointGoal) and self.goal.positions.shape != self.q_start.shape:
            raise PlanningError(
                f"JointGoal.positions shape {self.goal.positions.shape} does not match q_start "
                f"{self.q_start.shape}"
            )
