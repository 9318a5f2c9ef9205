"""Helpers shared by the experiment scripts: evaluators, contexts, scripted teachers, tables.

Generic on purpose (no experiment's settings live here): each script keeps its own constants and
calls these.  Everything random takes an explicit ``np.random.Generator``.

* ``make_evaluator``: a process pool over ``workers`` processes (0: serial, in this process).
* ``align_frame_axis`` / ``reach_contexts``: free-space reach contexts from a chosen start posture,
  optionally with every start projected onto a constraint (e.g. "palm level").
* ``ScriptedTeacher``: a virtual teacher with a hidden θ* (by name) that plans contexts with it and
  turns the plans into noisy full joint demos (``learning.synthetic.noisy_joint_demo``), like
  ``bags/make_sample_bags.py`` and ``benchmarks/recover.py`` do.
* ``feasible_contexts``: draw contexts until every given θ plans them successfully.
* ``normalize_theta`` and ratio helpers: compare θ across runs up to the common scale.
* ``markdown_table``, ``write_csv``, ``mean_std``, ``fmt``: tables in the format of experiment 1.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from dlmioc_ros.learning import (
    Evaluator,
    JointTrajectoryDemo,
    PlanJob,
    PlannerSpec,
    PlanResultLike,
    ProcessPoolEvaluator,
    SerialEvaluator,
    atomic_write_text,
)
from dlmioc_ros.learning.synthetic import noisy_joint_demo
from dlmioc_ros.planning import ParameterSpace, PlanningContext, PositionGoal
from dlmioc_ros.robot import ArmModel

__all__ = [
    "ScriptedTeacher",
    "align_frame_axis",
    "feasible_contexts",
    "fmt",
    "frame_axis_tilt",
    "make_evaluator",
    "markdown_table",
    "mean_of",
    "mean_std",
    "normalize_theta",
    "plan_all",
    "reach_contexts",
    "write_csv",
]


# ----------------------------------------------------------------------------- evaluators
def make_evaluator(spec: PlannerSpec, workers: int) -> Evaluator:
    """A ``ProcessPoolEvaluator`` with ``workers`` processes, or a ``SerialEvaluator`` for 0."""
    if workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if workers == 0:
        return SerialEvaluator(spec.build_optimizer())
    return ProcessPoolEvaluator(spec, workers=workers)


def plan_all(
    evaluator: Evaluator, space: ParameterSpace, theta: np.ndarray, contexts: Sequence[PlanningContext]
) -> list[PlanResultLike]:
    """Cold-started plans of every context with one θ, in one batch."""
    theta = np.asarray(theta, dtype=float)
    weights = space.decode(theta)
    jobs = [PlanJob(f"c{i}", 0, c, theta, weights) for i, c in enumerate(contexts)]
    return evaluator.evaluate(jobs)


# ----------------------------------------------------------------------------- contexts
def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def frame_axis_tilt(
    model: ArmModel, q: np.ndarray, *, frame: str, axis: Sequence[float], direction: Sequence[float]
) -> np.ndarray:
    """Angle in degrees between the body ``axis`` of ``frame`` and the world ``direction`` per row of q
    (T, n)."""
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    n = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    _, rot, _ = model.frame_pose(np.atleast_2d(np.asarray(q, dtype=float)), frame)
    return np.degrees(np.arccos(np.clip(rot @ a @ n, -1.0, 1.0)))


def align_frame_axis(
    model: ArmModel,
    q: np.ndarray,
    *,
    frame: str,
    axis: Sequence[float],
    direction: Sequence[float],
    iterations: int = 40,
    regularization: float = 1e-3,
    margin: float = 0.1,
) -> tuple[np.ndarray, float]:
    """q moved (damped Gauss-Newton) so that the body ``axis`` of ``frame`` points along the world
    ``direction``, staying close to the input; returns (q, remaining ‖direction − R axis‖).

    Minimizes ‖n − R(q) a‖² + ``regularization`` ‖q − q_in‖², joints kept ``margin`` rad inside
    their limits.
    """
    a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    n = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    q_ref = np.asarray(q, dtype=float)
    q = q_ref.copy()
    fid = model.frame_id(frame)
    lower, upper = model.lower + margin, model.upper - margin
    for _ in range(iterations):
        _, rot, jac = model.frame_pose(q, fid, jacobian=True)
        world_axis = rot[0] @ a
        r = n - world_axis
        # d(R a)/dq = ω × (R a) = −[R a]× J_ω  (J_ω: angular rows, world axes)
        jacobian = -_skew(world_axis) @ jac[0, 3:]
        lhs = jacobian.T @ jacobian + (regularization + 1e-3) * np.eye(model.n_joints)
        rhs = jacobian.T @ r - regularization * (q - q_ref)
        q = np.clip(q + np.linalg.solve(lhs, rhs), lower, upper)
    _, rot, _ = model.frame_pose(q, fid)
    return q, float(np.linalg.norm(n - rot[0] @ a))


def reach_contexts(
    model: ArmModel,
    rng: np.random.Generator,
    count: int,
    *,
    start_posture: Sequence[float] | None = None,
    start_spread: float = 0.15,
    goal_spread: float = 0.7,
    min_distance: float = 0.25,
    min_goal_x: float = 0.35,
    min_goal_z: float = 0.15,
    project_start: Callable[[np.ndarray], np.ndarray] | None = None,
) -> list[PlanningContext]:
    """Free-space reaches: start = ``start_posture`` (default q_default) + U(±start_spread),
    optionally projected by ``project_start``; goal = end-effector position of start_posture +
    U(±goal_spread), in front of the robot (x ≥ ``min_goal_x``), above ``min_goal_z`` with every
    key point above 5 cm, and ≥ ``min_distance`` m from the start's end effector."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    base = np.asarray(model.default_posture if start_posture is None else start_posture, dtype=float)
    lower, upper = model.lower + 0.15, model.upper - 0.15
    contexts: list[PlanningContext] = []
    for _ in range(1000 * count):
        if len(contexts) == count:
            break
        q0 = np.clip(base + rng.uniform(-start_spread, start_spread, model.n_joints), lower, upper)
        if project_start is not None:
            q0 = np.asarray(project_start(q0), dtype=float)
        qg = np.clip(base + rng.uniform(-goal_spread, goal_spread, model.n_joints), lower, upper)
        ee0, eeg = model.end_effector_positions(np.stack([q0, qg]))
        kp0, kpg = model.key_point_positions(np.stack([q0, qg]))
        if (
            eeg[0] < min_goal_x
            or eeg[2] < min_goal_z
            or min(kp0[:, 2].min(), kpg[:, 2].min()) < 0.05
            or np.linalg.norm(eeg - ee0) < min_distance
        ):
            continue
        contexts.append(PlanningContext(q_start=q0, goal=PositionGoal(eeg)))
    if len(contexts) < count:
        raise ValueError(f"could only draw {len(contexts)} of {count} contexts; relax the settings")
    return contexts


def feasible_contexts(
    draw: Callable[[int], list[PlanningContext]],
    count: int,
    *,
    evaluator: Evaluator,
    space: ParameterSpace,
    thetas: Sequence[np.ndarray],
    max_rounds: int = 20,
) -> tuple[list[PlanningContext], list[list[PlanResultLike]]]:
    """``count`` contexts from ``draw(k)`` that every θ in ``thetas`` plans successfully (cold),
    and those plans as ``plans[i][j]`` for θ i and context j."""
    contexts: list[PlanningContext] = []
    plans: list[list[PlanResultLike]] = [[] for _ in thetas]
    for _ in range(max_rounds):
        if len(contexts) >= count:
            break
        batch = draw(count - len(contexts))
        results = [plan_all(evaluator, space, theta, batch) for theta in thetas]
        for j, context in enumerate(batch):
            if all(r[j].success for r in results):
                contexts.append(context)
                for i, r in enumerate(results):
                    plans[i].append(r[j])
    if len(contexts) < count:
        raise ValueError(f"only {len(contexts)} of {count} contexts were planned successfully by every θ")
    return contexts, plans


# ----------------------------------------------------------------------------- teachers
@dataclass(frozen=True)
class ScriptedTeacher:
    """A virtual teacher: plans with a hidden θ* and demonstrates the plans with noise.

    Attributes:
        name: short name (table rows, file names).
        theta: θ* entries by name (search units, |θ| × factor = raw weight); exposed entries
            missing here take ``default`` (or the space's default θ when ``default`` is None).
        description: one line for reports.
        key_point_noise: RMS key-point displacement of the demo noise in metres.
        correlation: noise correlation length as a fraction of the demo (0: white).
        samples_factor: demo rows = this × the plan's rows (exercises the resampling).
        default: θ of exposed entries not named in ``theta``.
    """

    name: str
    theta: Mapping[str, float]
    description: str = ""
    key_point_noise: float = 0.015
    correlation: float = 0.0
    samples_factor: int = 3
    default: float | None = None

    def theta_vector(self, space: ParameterSpace) -> np.ndarray:
        """θ* in ``space.names`` order."""
        unknown = sorted(set(self.theta) - set(space.names))
        if unknown:
            raise ValueError(f"teacher {self.name!r} sets {unknown}, which the space does not expose")
        base = space.default_theta() if self.default is None else np.full(space.dim, float(self.default))
        return np.array([self.theta.get(name, base[i]) for i, name in enumerate(space.names)], dtype=float)

    def demonstrate(
        self,
        model: ArmModel,
        contexts: Sequence[PlanningContext],
        trajectories: Sequence[np.ndarray],
        rng: np.random.Generator,
        *,
        prefix: str = "d",
    ) -> dict[str, JointTrajectoryDemo]:
        """Noisy full joint demos of the teacher's plans, keyed ``<prefix>00``, ``<prefix>01``, ..."""
        demos = {}
        for j, (context, trajectory) in enumerate(zip(contexts, trajectories)):
            rows = self.samples_factor * np.asarray(trajectory).shape[0]
            demo = noisy_joint_demo(
                model,
                context,
                trajectory,
                rng,
                key_point_noise=self.key_point_noise,
                samples=rows,
                correlation=self.correlation,
            )
            demos[f"{prefix}{j:02d}"] = JointTrajectoryDemo(
                context=demo.context,
                positions=demo.positions,
                joint_names=demo.joint_names,
                label=f"{self.name} teacher, context {j}",
            )
        return demos


# ----------------------------------------------------------------------------- θ comparisons
def normalize_theta(
    theta: np.ndarray, names: Sequence[str], reference: Sequence[str], *, level: float = 5.0
) -> tuple[np.ndarray, float]:
    """|θ| scaled so that the mean of the ``reference`` entries is ``level``; returns (θ̃, scale)."""
    theta = np.abs(np.asarray(theta, dtype=float))
    index = [list(names).index(name) for name in reference]
    mean = float(np.mean(theta[index]))
    scale = level / mean if mean > 0 else math.nan
    return theta * scale, scale


def mean_of(theta: np.ndarray, names: Sequence[str], chosen: Sequence[str]) -> float:
    """Mean of the ``chosen`` entries of θ."""
    return float(np.mean([abs(float(theta[list(names).index(n)])) for n in chosen]))


# ----------------------------------------------------------------------------- tables
def fmt(value: Any, digits: int = 3) -> str:
    """A number with ``digits`` significant digits ('-' for None / NaN), anything else as str."""
    if value is None:
        return "-"
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        if not math.isfinite(float(value)):
            return "-" if math.isnan(float(value)) else ("∞" if value > 0 else "−∞")
        return f"{float(value):.{digits}g}"
    return str(value)


def mean_std(values: Sequence[float], digits: int = 3) -> str:
    """'mean ± std' (population std) of finite values; '-' when there are none."""
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=float)
    if arr.size == 0:
        return "-"
    return f"{fmt(float(arr.mean()), digits)} ± {fmt(float(arr.std()), digits)}"


def markdown_table(
    header: Sequence[str], rows: Sequence[Sequence[Any]], *, align: str | None = None, digits: int = 3
) -> str:
    """A GitHub Markdown table; ``align`` is one char per column ('l', 'r', 'c'), default: first
    column left, the rest right."""
    align = align or ("l" + "r" * (len(header) - 1))
    marks = {"l": "---", "r": "---:", "c": ":---:"}
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(marks[a] for a in align) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(fmt(v, digits) for v in row) + " |")
    return "\n".join(lines)


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> None:
    """Rows of dicts as CSV (columns: union of keys in first-seen order), written atomically."""
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: row.get(k, "") for k in columns})
    atomic_write_text(path, buffer.getvalue())
