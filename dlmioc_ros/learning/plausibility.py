"""Physical plausibility of joint-space samples: a step faster than the arm can move is a discontinuity.

A recorded stream jumps when the robot driver was paused while the arm was repositioned, when two
recordings are concatenated, or when a joint encoder glitches.  Such a step is no motion: merged
into a demo, it teaches the tuner a motion no plan can follow.  The rule, shared by the recorder's
segmenter (``recording.segmenter``) and the demos the tuner takes in from bags and topics
(``msg_adapters.demos.joint_trajectory_demo``):

    a step Δq_i over Δt is a discontinuity when  |Δq_i| > margin · v_max,i · Δt + STEP_TOLERANCE

with ``v_max`` the URDF velocity limits (Pinocchio ``model.velocityLimit``, ``ArmModel.velocity_limit``;
a joint whose limit is missing, zero or not finite is not checked) and ``margin`` (default
``DEFAULT_VELOCITY_MARGIN``) the slack above the limit a human teacher or a tracking error may take.
``STEP_TOLERANCE`` keeps sensor noise of a fast stream (1 kHz) from counting as a jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from dlmioc_ros.learning.errors import LearningError

__all__ = [
    "DEFAULT_VELOCITY_MARGIN",
    "DISCONTINUITY",
    "STEP_TOLERANCE",
    "Discontinuity",
    "DiscontinuityError",
    "check_plausible",
    "find_discontinuity",
    "step_limits",
    "velocity_bounds",
]

DEFAULT_VELOCITY_MARGIN = 1.5
"""A step implying more than this × the URDF velocity limit is a discontinuity."""
STEP_TOLERANCE = 0.01
"""rad a step may exceed margin · v_max · Δt by (sensor noise, quantization)."""
DISCONTINUITY = "discontinuity"
"""The word that starts every discontinuity's reason (status counters key on it)."""


class DiscontinuityError(LearningError):
    """A demo contains a joint step faster than the velocity limit allows (its text says where)."""


def velocity_bounds(velocity_limit: Sequence[float] | np.ndarray) -> np.ndarray:
    """The (n,) limits in rad/s a check uses: a missing (≤ 0, NaN) limit is +inf (not checked)."""
    limit = np.array(velocity_limit, dtype=float).reshape(-1)
    return np.where(np.isfinite(limit) & (limit > 0.0), limit, np.inf)


def step_limits(dt: float | np.ndarray, bounds: np.ndarray, margin: float) -> np.ndarray:
    """Largest plausible |Δq| per joint for steps of ``dt`` s (``bounds``: :func:`velocity_bounds`)."""
    limits: np.ndarray = margin * bounds * np.asarray(dt, dtype=float)[..., None] + STEP_TOLERANCE
    return limits


@dataclass(frozen=True)
class Discontinuity:
    """One implausible step: from sample ``index`` to ``index + 1``.

    Attributes:
        index: the sample before the step.
        joint: the column of the joint with the largest excess.
        step: |Δq| of that joint in rad.
        dt: the step's time in s.
        limit: that joint's velocity limit in rad/s.
        margin: the margin the check used.
    """

    index: int
    joint: int
    step: float
    dt: float
    limit: float
    margin: float

    @property
    def speed(self) -> float:
        """Implied joint speed in rad/s."""
        return self.step / self.dt if self.dt > 0 else math.inf

    def describe(self, joint_names: Sequence[str] | None = None) -> str:
        name = joint_names[self.joint] if joint_names is not None else f"joint {self.joint}"
        return (
            f"{DISCONTINUITY}: {name} steps {self.step:.4g} rad in {self.dt:.4g} s "
            f"({self.speed:.4g} rad/s, above {self.margin:g} x its velocity limit {self.limit:.4g} rad/s)"
        )


def find_discontinuity(
    times: np.ndarray,
    positions: np.ndarray,
    velocity_limit: Sequence[float] | np.ndarray,
    *,
    margin: float = DEFAULT_VELOCITY_MARGIN,
) -> Discontinuity | None:
    """The first implausible step of (M,) ``times`` (increasing) and (M, n) ``positions``, or None."""
    times = np.asarray(times, dtype=float)
    positions = np.asarray(positions, dtype=float)
    if not (math.isfinite(margin) and margin > 0):
        raise LearningError(f"velocity margin must be finite and > 0, got {margin!r}")
    bounds = velocity_bounds(velocity_limit)
    if positions.ndim != 2 or positions.shape != (times.shape[0], bounds.shape[0]):
        raise LearningError(
            f"positions of shape {positions.shape} do not match {times.shape[0]} times and "
            f"{bounds.shape[0]} velocity limits"
        )
    if times.shape[0] < 2:
        return None
    dt = np.diff(times)
    steps = np.abs(np.diff(positions, axis=0))
    excess = steps - step_limits(dt, bounds, margin)
    bad = np.flatnonzero(np.any(excess > 0.0, axis=1))
    if bad.size == 0:
        return None
    k = int(bad[0])
    joint = int(np.argmax(excess[k]))
    return Discontinuity(k, joint, float(steps[k, joint]), float(dt[k]), float(bounds[joint]), float(margin))


def check_plausible(
    times: np.ndarray,
    positions: np.ndarray,
    velocity_limit: Sequence[float] | np.ndarray,
    joint_names: Sequence[str] | None = None,
    *,
    margin: float = DEFAULT_VELOCITY_MARGIN,
) -> None:
    """Raise :class:`DiscontinuityError` naming the first implausible step, if there is one."""
    found = find_discontinuity(times, positions, velocity_limit, margin=margin)
    if found is not None:
        raise DiscontinuityError(
            f"{found.describe(joint_names)} between points {found.index} and {found.index + 1} "
            f"(t = {float(np.asarray(times)[found.index]):.3f} s): not a physical motion, "
            "the demo is rejected"
        )
