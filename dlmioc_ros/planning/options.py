"""Planner options: horizon, timing, margins and solver settings (frozen, validated)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from dlmioc_ros.planning.scene import PlanningError

__all__ = ["PlannerOptions"]


@dataclass(frozen=True, kw_only=True)
class PlannerOptions:
    """Settings of the motion optimizer; plain values so that the object pickles to workers.

    Attributes:
        horizon: number of optimized configurations T (q_1..q_T); q_0 is the fixed start.
        duration: motion duration in seconds; the time step is duration / horizon.
        joint_limit_margin: ε in radians of the joint-limit proximity penalty.
        obstacle_margin: clearance in metres key-point spheres keep from obstacle surfaces.
        interval_samples: configurations between consecutive waypoints (joint-space interpolation
            at s = j / (S + 1)) where the obstacle constraints hold too, so that the margin is kept
            along the motion and not only at the waypoints; 0 = waypoints only.
        obstacle_influence: length scale ℓ in metres of the cylindrical metric's proximity weight.
        task_key_points: key-point frames in the task-space velocity term (None: all).
        collision_key_points: key-point frames kept away from obstacles (None: all).
        orientation_frame: frame of the orientation potential (None: end effector).
        orientation_axis: (3,) body axis of that frame.
        orientation_direction: (3,) world direction the axis is pulled towards.
        grasp_end_length: decay length in metres of the grasp barriers at an object's top and bottom.
        grasp_surface_length: width in metres of the Gaussian window of the surface-width grasp cost.
        normalize_weights: divide the objective by ``CostWeights.overall_scale()`` inside the
            solver: the plan does not depend on the overall scale of the weights, and so the
            iterations (and the solve time) do not either.
        max_outer_iterations: augmented-Lagrangian multiplier updates at most.
        max_inner_iterations: Gauss-Newton steps per outer iteration at most.
        constraint_tolerance: violation (m / rad) at which the outer loop stops.
        success_tolerance: violation (m / rad) up to which a plan counts as successful (goal 1 mm).
        step_tolerance: inner loop stops when the largest joint step is below this (rad), or
            when the next step, predicted from the contraction of the last two full steps, would be.
        penalty_initial: initial augmented-Lagrangian penalty μ.
        penalty_growth: factor by which μ grows when the violation does not shrink fast enough.
        penalty_max: cap on μ.
        max_solve_time: wall-clock budget per solve in seconds (never hang).
        initialization: cold start for position goals: ``"ik"`` interpolates in joint space
            towards a damped-least-squares IK solution, ``"constant"`` repeats q_0.
    """

    horizon: int = 20
    duration: float = 2.0
    joint_limit_margin: float = 0.1
    obstacle_margin: float = 0.02
    interval_samples: int = 1
    obstacle_influence: float = 0.15
    task_key_points: tuple[str, ...] | None = None
    collision_key_points: tuple[str, ...] | None = None
    orientation_frame: str | None = None
    orientation_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    orientation_direction: tuple[float, float, float] = (1.0, 0.0, 0.0)
    grasp_end_length: float = 0.03
    grasp_surface_length: float = 0.1
    normalize_weights: bool = True
    max_outer_iterations: int = 30
    max_inner_iterations: int = 4
    constraint_tolerance: float = 1e-4
    success_tolerance: float = 1e-3
    step_tolerance: float = 1e-3
    penalty_initial: float = 300.0
    penalty_growth: float = 10.0
    penalty_max: float = 1e8
    max_solve_time: float = 10.0
    initialization: str = "ik"

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and 3 <= self.horizon <= 1000):
            raise PlanningError(f"PlannerOptions.horizon must be an int in [3, 1000], got {self.horizon!r}")
        positive = (
            "duration",
            "obstacle_influence",
            "grasp_end_length",
            "grasp_surface_length",
            "constraint_tolerance",
            "success_tolerance",
            "step_tolerance",
            "penalty_initial",
            "penalty_max",
            "max_solve_time",
        )
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise PlanningError(f"PlannerOptions.{name} must be finite and > 0, got {value!r}")
        for name in ("joint_limit_margin", "obstacle_margin"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise PlanningError(f"PlannerOptions.{name} must be finite and >= 0, got {value!r}")
        if not self.penalty_growth > 1:
            raise PlanningError(f"PlannerOptions.penalty_growth must be > 1, got {self.penalty_growth!r}")
        for name in ("max_outer_iterations", "max_inner_iterations"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise PlanningError(f"PlannerOptions.{name} must be an int >= 1, got {value!r}")
        for name in ("orientation_axis", "orientation_direction"):
            vec = tuple(float(v) for v in getattr(self, name))
            norm = math.sqrt(sum(v * v for v in vec))
            if len(vec) != 3 or not math.isfinite(norm) or norm < 1e-9:
                raise PlanningError(f"PlannerOptions.{name} must be a non-zero 3-vector, got {vec!r}")
            object.__setattr__(self, name, tuple(v / norm for v in vec))
        if not (isinstance(self.interval_samples, int) and 0 <= self.interval_samples <= 20):
            raise PlanningError(
                f"PlannerOptions.interval_samples must be an int in [0, 20], got {self.interval_samples!r}"
            )
        if not isinstance(self.normalize_weights, bool):
            raise PlanningError(
                f"PlannerOptions.normalize_weights must be a bool, got {self.normalize_weights!r}"
            )
        if self.initialization not in ("ik", "constant"):
            raise PlanningError(
                f"PlannerOptions.initialization must be 'ik' or 'constant', got {self.initialization!r}"
            )
        for name in ("task_key_points", "collision_key_points"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, tuple(value))

    @property
    def dt(self) -> float:
        return self.duration / self.horizon
