"""Synthetic problems with a known answer: random reach contexts and demos made from oracle plans.

Used by the ground-truth recovery benchmark and the tests: plan with a hidden θ*, turn the plans
into demonstrations of each kind, corrupt them like a human teacher would, learn θ back.

Noise model of full joint demos: joint-angle noise on every sample, scaled so that the RMS
key-point displacement is ``key_point_noise`` metres; white (independent samples) with
``correlation=0``, else Gaussian-filtered over ``correlation`` × the demo's samples (a hand-guided
arm wobbles rather than jitters).  The noise is stationary along the demo, including its first
sample, like sensor noise on a recording: noise whose strength varies along the demo (e.g. faded
in at the start) changes the joint-space arc length unevenly and so shifts where the equidistant
resampling puts the rows, a bias that θ then tries to fit.  The correlation length matters for
learning: the longer it is, the fewer independent noise directions a demo has and the more of the
noise a θ can fit, so held-out losses rise with it.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from dlmioc_ros.learning.demos import FinalConfigurationDemo, JointTrajectoryDemo, SketchDemo, resample_path
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.planning import PlanningContext, PositionGoal, Sphere
from dlmioc_ros.robot import ArmModel

__all__ = [
    "SAMPLE_BAGS_THETA",
    "noisy_final_configuration_demo",
    "noisy_joint_demo",
    "random_reach_contexts",
    "sketch_demo",
    "smooth_noise",
    "smooth_wobble",
    "timed_joint_demo",
]

# The hidden policy of the bundled ``bags/sample`` demos (written by ``bags/make_sample_bags.py``,
# documented in ``bags/sample/TEACHER.md``), by θ name: |θ| × factor = raw weight, θ = 5 is the
# hand-tuned default.  The shoulder (a1, a2) moves freely, the forearm and wrist reluctantly.
SAMPLE_BAGS_THETA: dict[str, float] = {
    "joint_velocity/lwr_a1_joint": 0.8,
    "joint_velocity/lwr_a2_joint": 1.2,
    "joint_velocity/lwr_a3_joint": 9.0,
    "joint_velocity/lwr_a4_joint": 7.0,
    "joint_velocity/lwr_a5_joint": 9.0,
    "joint_velocity/lwr_a6_joint": 9.5,
    "joint_velocity/lwr_a7_joint": 9.5,
    "task_velocity": 1.0,
    "cylinder_radial": 7.0,
    "cylinder_angular": 2.0,
    "posture": 3.0,
    "terminal_posture": 5.0,
}


def random_reach_contexts(
    model: ArmModel,
    rng: np.random.Generator,
    count: int,
    *,
    start_posture: Sequence[float] | None = None,
    start_spread: float = 0.35,
    goal_spread: float = 0.7,
    project_start: Callable[[np.ndarray], np.ndarray] | None = None,
    min_distance: float = 0.25,
    min_goal_x: float | None = None,
    min_goal_z: float = 0.15,
    check_start_key_points: bool = False,
    obstacle: bool = True,
    obstacle_radius: tuple[float, float] = (0.05, 0.08),
    obstacle_offset: tuple[float, float] = (0.03, 0.10),
    clearance: float = 0.06,
) -> list[PlanningContext]:
    """Reaches from a perturbed posture to the end-effector position of another random posture.

    Start = ``start_posture`` (default q_default) + U(±start_spread) per joint, optionally moved
    by ``project_start`` (e.g. onto "palm level"); goal = end-effector position of
    ``start_posture`` + U(±goal_spread): reachable by construction (forward kinematics of a
    configuration within limits), above ``min_goal_z`` with every key point of the goal posture
    above 5 cm, in front of the robot when ``min_goal_x`` is set, and ≥ ``min_distance`` from the
    start's end effector.
    With ``obstacle`` a sphere sits beside the middle of the straight start→goal line, its surface
    ``obstacle_offset`` metres from the line: close enough that the arm must bend away from it,
    not on the line, where plans would flip between passing above and below (a discontinuity no
    weight change resolves smoothly).  Spheres that would touch a key point of the start or goal
    configuration are redrawn.

    Args:
        start_posture: centre of the start and goal-posture draws (default: the model's q_default).
        start_spread: half-width in radians of the uniform start perturbation.
        goal_spread: half-width in radians of the goal-posture perturbation.
        project_start: maps each drawn start to the start used (no random draws of its own).
        min_distance: minimum start→goal end-effector distance in metres.
        min_goal_x: minimum x of the goal in metres (``None``: any).
        min_goal_z: minimum height of the goal in metres.
        check_start_key_points: the start's key points must be above 5 cm too.
        obstacle_radius: (min, max) sphere radius in metres.
        obstacle_offset: (min, max) distance in metres of the sphere surface from the line.
        clearance: metres the sphere keeps from every key-point sphere at start and goal.
    """
    if count < 1:
        raise LearningError(f"count must be >= 1, got {count}")
    base = np.asarray(model.default_posture if start_posture is None else start_posture, dtype=float)
    margin = 0.15  # keep starts and goal postures off the joint limits
    lower, upper = model.lower + margin, model.upper - margin
    radii = model.key_point_radii
    contexts: list[PlanningContext] = []
    for _ in range(1000 * count):
        if len(contexts) == count:
            break
        q0 = np.clip(base + rng.uniform(-start_spread, start_spread, model.n_joints), lower, upper)
        if project_start is not None:
            q0 = np.asarray(project_start(q0), dtype=float)
        qg = np.clip(base + rng.uniform(-goal_spread, goal_spread, model.n_joints), lower, upper)
        kp0, kpg = model.key_point_positions(np.stack([q0, qg]))
        ee0, eeg = model.end_effector_positions(np.stack([q0, qg]))
        lowest = min(kp0[:, 2].min(), kpg[:, 2].min()) if check_start_key_points else kpg[:, 2].min()
        if (
            np.linalg.norm(eeg - ee0) < min_distance
            or eeg[2] < min_goal_z
            or lowest < 0.05
            or (min_goal_x is not None and eeg[0] < min_goal_x)
        ):
            continue
        obstacles: tuple[Sphere, ...] = ()
        if obstacle:
            radius = rng.uniform(*obstacle_radius)
            direction = eeg - ee0
            side = np.cross(direction, rng.normal(size=3))
            side /= np.linalg.norm(side)
            centre = 0.5 * (ee0 + eeg) + side * (radius + rng.uniform(*obstacle_offset))
            points = np.concatenate([kp0, kpg])
            gaps = np.linalg.norm(points - centre, axis=1) - radius - np.concatenate([radii, radii])
            if gaps.min() < clearance:
                continue
            obstacles = (Sphere(centre, radius),)
        contexts.append(PlanningContext(q_start=q0, goal=PositionGoal(eeg), obstacles=obstacles))
    if len(contexts) < count:
        raise LearningError(f"could only draw {len(contexts)} of {count} contexts; relax the settings")
    return contexts


def smooth_noise(rng: np.random.Generator, rows: int, width: int, *, correlation: float = 0.0) -> np.ndarray:
    """(rows, width) zero-mean noise with unit RMS, Gaussian-filtered with σ = correlation × rows
    samples (``correlation=0``: white, independent samples)."""
    if correlation < 0:
        raise LearningError(f"correlation must be >= 0, got {correlation!r}")
    sigma = correlation * rows
    if sigma <= 0:
        smooth = rng.standard_normal((rows, width))
    else:
        half = int(math.ceil(3 * sigma))
        kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
        white = rng.standard_normal((rows + 2 * half, width))
        smooth = np.stack([np.convolve(white[:, j], kernel, mode="valid") for j in range(width)], axis=1)
    smooth -= smooth.mean(axis=0)
    rms = float(np.sqrt(np.mean(smooth**2)))
    return smooth / rms if rms > 0 else smooth


def noisy_joint_demo(
    model: ArmModel,
    context: PlanningContext,
    trajectory: np.ndarray,
    rng: np.random.Generator,
    *,
    key_point_noise: float = 0.02,
    samples: int | None = None,
    joint_names: Sequence[str] | None = None,
    correlation: float = 0.0,
) -> JointTrajectoryDemo:
    """A full joint demo from a planned trajectory (T + 1, n): resampled, smooth noise, named joints.

    Args:
        key_point_noise: RMS key-point displacement of the noise in metres (0: none).
        samples: rows of the demo (default 3 × the plan's), to exercise resampling.
        joint_names: column order of the demo (default: a random permutation of the model's), to
            exercise name-based reordering.
        correlation: noise correlation length as a fraction of the demo's samples.
    """
    trajectory = np.asarray(trajectory, dtype=float)
    rows = samples or 3 * trajectory.shape[0]
    q = resample_path(trajectory, rows)
    if key_point_noise > 0:
        noise = smooth_noise(rng, rows, model.n_joints, correlation=correlation)
        base = model.key_point_positions(q)
        for _ in range(2):  # scale is nearly linear in the noise; two passes hit the target
            shift = model.key_point_positions(q + noise) - base
            rms = float(np.sqrt(np.mean(np.sum(shift**2, axis=2))))
            noise *= key_point_noise / max(rms, 1e-12)
        q = np.clip(q + noise, model.lower, model.upper)
    if joint_names is None:
        order = rng.permutation(model.n_joints)
    else:
        order = model.joint_indices(joint_names)
    return JointTrajectoryDemo(
        context=context, positions=q[:, order], joint_names=tuple(model.joint_names[i] for i in order)
    )


def sketch_demo(
    model: ArmModel,
    context: PlanningContext,
    trajectory: np.ndarray,
    rng: np.random.Generator,
    *,
    points: int = 12,
    noise: float = 0.0,
) -> SketchDemo:
    """A sketch from a plan's end-effector trace: ``points`` points along it plus isotropic noise (m)."""
    trace = model.end_effector_positions(np.asarray(trajectory, dtype=float))
    sketch = resample_path(trace, points)
    if noise > 0:
        sketch = sketch + rng.normal(scale=noise, size=sketch.shape)
    return SketchDemo(context=context, points=sketch)


def noisy_final_configuration_demo(
    model: ArmModel,
    context: PlanningContext,
    trajectory: np.ndarray,
    rng: np.random.Generator,
    *,
    key_point_noise: float = 0.0,
) -> FinalConfigurationDemo:
    """The last row of a plan plus joint noise that moves the key points ``key_point_noise`` m RMS."""
    q = np.asarray(trajectory, dtype=float)[-1]
    if key_point_noise > 0:
        direction = rng.standard_normal(q.shape)
        base = model.key_point_positions(q)
        for _ in range(2):  # nearly linear in the noise; two passes hit the target
            shift = model.key_point_positions(q + direction) - base
            direction *= key_point_noise / max(float(np.sqrt(np.mean(np.sum(shift**2, axis=1)))), 1e-12)
        q = np.clip(q + direction, model.lower, model.upper)
    return FinalConfigurationDemo(context=context, positions=q, joint_names=model.joint_names)


def smooth_wobble(
    model: ArmModel, q: np.ndarray, rng: np.random.Generator, rms_metres: float, *, sample_rate: float = 100.0
) -> np.ndarray:
    """(M, n) smooth joint noise for (M, n) samples ``q`` at ``sample_rate`` Hz: Gaussian-filtered
    over 0.15 s, faded to zero (with zero slope) at both ends, scaled so that the RMS key-point shift
    is ``rms_metres`` (a hand-guided arm wobbles between rest-to-rest ends)."""
    rows, n = q.shape
    sigma = 0.15 * sample_rate
    half = int(math.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
    white = rng.standard_normal((rows + 2 * half, n))
    noise = np.stack([np.convolve(white[:, j], kernel, mode="valid") for j in range(n)], axis=1)
    window = np.sin(np.linspace(0.0, math.pi, rows)) ** 2  # 0 with zero slope at both ends
    noise *= window[:, None]
    base = model.key_point_positions(q)
    for _ in range(3):  # the key-point shift is nearly linear in the noise
        shift = model.key_point_positions(q + noise) - base
        rms = float(np.sqrt(np.mean(np.sum(shift**2, axis=2))))
        noise *= rms_metres / max(rms, 1e-12)
    return noise


def timed_joint_demo(
    model: ArmModel,
    context: PlanningContext,
    trajectory: np.ndarray,
    duration: float,
    rng: np.random.Generator,
    *,
    sample_rate: float = 100.0,
    rest: float = 0.5,
    wobble: float = 0.0,
    sensor_noise: float = 5e-5,
) -> JointTrajectoryDemo:
    """A recorded-looking demo of a plan (T + 1, n) executed in ``duration`` seconds: sampled at
    ``sample_rate`` Hz (linear interpolation between the plan's rows), ``rest`` seconds at rest
    before and after, a smooth hand wobble of ``wobble`` m RMS key-point shift during the motion
    and white sensor noise of ``sensor_noise`` rad on every sample; times start at 0."""
    if not (math.isfinite(duration) and duration > 0 and sample_rate > 0 and rest >= 0):
        raise LearningError(
            "timed_joint_demo needs duration, sample_rate > 0 and rest >= 0, "
            f"got {duration}, {sample_rate}, {rest}"
        )
    trajectory = np.asarray(trajectory, dtype=float)
    motion_t = np.linspace(0.0, duration, max(2, int(round(duration * sample_rate)) + 1))
    rows_t = np.linspace(0.0, duration, trajectory.shape[0])
    q = np.stack([np.interp(motion_t, rows_t, trajectory[:, j]) for j in range(trajectory.shape[1])], axis=1)
    if wobble > 0:
        q = q + smooth_wobble(model, q, rng, wobble, sample_rate=sample_rate)
    pad = int(round(rest * sample_rate))
    q = np.concatenate([np.repeat(q[:1], pad, axis=0), q, np.repeat(q[-1:], pad, axis=0)])
    times = np.arange(q.shape[0]) / sample_rate
    if sensor_noise > 0:
        q = q + rng.normal(scale=sensor_noise, size=q.shape)
    q = np.clip(q, model.lower, model.upper)
    return JointTrajectoryDemo(context=context, positions=q, joint_names=model.joint_names, times=times)
