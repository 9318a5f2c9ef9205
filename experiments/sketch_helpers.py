"""Helpers of the V-B/V-C (sketches + elbow) and V-E (reach and grasp) experiments.

Things the package does not offer and these experiments need, kept out of ``dlmioc_ros/``:

* ``ScaledParameterSpace``: a ``ParameterSpace`` whose normalization factors can be overridden
  per entry (the registry's factors are fixed) and whose chosen entries can be *signed*
  (raw = factor × (|θ| − offset), so θ ∈ [0, 10] covers raw ∈ [−5 factor, 5 factor]).  V-E uses
  it for ``grasp_surface_scale``, whose registry factor (2) makes the surface-width cost ~300× the
  centre-of-mass pull at θ = 5, and for the three α entries ``grasp_surface/*``, which the paper
  has in ℝ³ but the registry's |θ| × factor keeps ≥ 0.
* ``UpwardPlannerSpec`` / ``UpwardPotentialOptimizer``: the planner plus a fixed extra terminal
  potential ``k (H − z)`` on the palm height along the grasp object's axis — the "system change"
  of V-E (an upward potential): a ``Problem`` subclass returned by the optimizer's
  ``make_problem`` hook; the spec subclass is what ``ProcessPoolEvaluator`` workers build their
  planner from.
* ``grasp_height_cost``: the planner's own height cost g(z) of the grasp potential at a point on
  the object's axis (evaluated by ``Problem._grasp``, not re-implemented).
* ``reach_start`` / ``pre_grasp_configuration``: natural start configurations (a plan from the
  default posture; damped-least-squares IK with a horizontal hand).
* ``fig6_bars``: grouped, stacked bars in the shape of the paper's Fig. 6.

Planning a list of contexts, tables and CSV files: ``experiments.common``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from dlmioc_ros.learning import CrossValidationTable, PlannerSpec
from dlmioc_ros.planning import (
    CostWeights,
    MotionOptimizer,
    ParameterSpace,
    PlannerOptions,
    PlanningContext,
    PositionGoal,
)
from dlmioc_ros.planning.objective import Problem
from dlmioc_ros.robot import ArmModel
from experiments import common

__all__ = [
    "ScaledParameterSpace",
    "UpwardPlannerSpec",
    "UpwardPotentialOptimizer",
    "fig6_bars",
    "grasp_height_cost",
    "pre_grasp_configuration",
    "reach_start",
    "theta_from",
]


# ---------------------------------------------------------------------- θ encoding
class ScaledParameterSpace(ParameterSpace):
    """A ``ParameterSpace`` with some normalization factors replaced and some entries signed.

    Unsigned entries decode as in the package, raw = |θ| × factor.  A *signed* entry decodes to
    raw = factor × (|θ| − offset): θ = offset is raw 0, the domain [0, 10] with offset 5 covers
    [−5 factor, 5 factor].  It is still a function of |θ| because the tuner folds the policies it
    plans (the anchor ``|mean|``) to |θ|; with it, every θ the tuner plans means the same raw
    weight, and raw values below −offset × factor cannot be reached.  Only entries whose
    ``CostWeights`` field accepts negative values may be signed (the ``grasp_surface/*`` α).

    Args:
        factors: new factor by θ name (names must be exposed).
        signed: exposed names decoded as factor × (|θ| − offset).
        offset: θ of raw 0 for the signed entries (default 5, the middle of [0, 10]).
    """

    SIGNABLE_PREFIX = "grasp_surface/"

    def __init__(
        self,
        joint_names: Sequence[str],
        exposed: Sequence[str] | None = None,
        *,
        defaults: Mapping[str, float] | None = None,
        factors: Mapping[str, float] | None = None,
        signed: Sequence[str] = (),
        offset: float = 5.0,
    ) -> None:
        super().__init__(joint_names, exposed, defaults=defaults)
        self.factors = self.factors.copy()
        for name, factor in (factors or {}).items():
            if name not in self.names:
                raise ValueError(f"factor override for {name!r}, which is not exposed: {list(self.names)}")
            if not (np.isfinite(factor) and factor > 0):
                raise ValueError(f"factor of {name!r} must be > 0, got {factor!r}")
            self.factors[self.names.index(name)] = float(factor)
        for name in signed:
            if name not in self.names:
                raise ValueError(f"signed entry {name!r} is not exposed: {list(self.names)}")
            if not name.startswith(self.SIGNABLE_PREFIX):
                raise ValueError(f"{name!r} cannot be signed: its cost weight must be >= 0")
        if not (np.isfinite(offset) and offset > 0):
            raise ValueError(f"offset must be finite and > 0, got {offset!r}")
        self.offset = float(offset)
        self.signed = np.array([name in signed for name in self.names], dtype=bool)

    def raw_values(self, theta: np.ndarray) -> dict[str, float]:
        raw = super().raw_values(theta)  # validates θ; |θ| × factor
        theta = np.asarray(theta, dtype=float)
        for i in np.flatnonzero(self.signed):
            raw[self.names[i]] = float(self.factors[i] * (abs(theta[i]) - self.offset))
        return raw

    def exposed_raw(self, theta: np.ndarray) -> np.ndarray:
        """The raw weights of the exposed entries for θ, in ``names`` order (signed where signed)."""
        raw = self.raw_values(theta)
        return np.array([raw[n] for n in self.names])

    def encode(self, raw: Mapping[str, float]) -> np.ndarray:
        """θ (non-negative) for raw weights of the exposed names (missing names: their defaults);
        a signed raw value below −offset × factor has no θ and raises ``ValueError``."""
        theta = super().encode(raw)
        theta[self.signed] += self.offset
        bad = [n for n, t, s in zip(self.names, theta, self.signed) if s and t < 0]
        if bad:
            raise ValueError(f"raw values of {bad} are below −offset × factor, which no θ decodes to")
        return theta

    def describe(self) -> list[dict[str, object]]:
        rows = super().describe()
        for row in rows:
            i = row["index"]
            row["factor"] = float(self.factors[i])
            row["encoding"] = f"factor × (|θ| − {self.offset:g})" if self.signed[i] else "|θ| × factor"
        return rows


def theta_from(space: ParameterSpace, values: Mapping[str, float]) -> np.ndarray:
    """θ with the given entries (by name) and every other exposed entry at its default."""
    theta = space.default_theta()
    for name, value in values.items():
        theta[space.names.index(name)] = float(value)
    return theta


# ---------------------------------------------------------------------- upward potential (V-E)
class _UpwardProblem(Problem):
    """``Problem`` plus ``upward × (H − z)`` at t = T, z the palm height along the object's axis."""

    upward: float = 0.0

    def _grasp(self, pos, jac, system, terms) -> None:
        super()._grasp(pos, jac, system, terms)
        if self.grasp is None or self.upward == 0.0:
            return
        obj = self.grasp.obj
        z = float((pos[-1, self.ee_slot] - obj.base) @ obj.axis)
        terms["grasp"] += self.upward * (obj.height - z)
        if system is not None:
            system.grad[-1] += -self.upward * (obj.axis @ jac[-1, self.ee_slot, :3])


class UpwardPotentialOptimizer(MotionOptimizer):
    """``MotionOptimizer`` whose grasp potential has a fixed extra linear term pushing the hand up
    (``make_problem`` returns ``_UpwardProblem`` in place of ``Problem``)."""

    def __init__(
        self, model: ArmModel, options: PlannerOptions | None = None, *, upward: float = 0.0
    ) -> None:
        super().__init__(model, options)
        if not (np.isfinite(upward) and upward >= 0):
            raise ValueError(f"upward must be finite and >= 0, got {upward!r}")
        self.upward = float(upward)

    def make_problem(self, context: PlanningContext, weights: CostWeights) -> Problem:
        problem = _UpwardProblem(self.model, self.options, context, weights)
        problem.upward = self.upward
        return problem


@dataclass(frozen=True)
class UpwardPlannerSpec(PlannerSpec):
    """A ``PlannerSpec`` whose workers build an ``UpwardPotentialOptimizer``.

    Attributes:
        upward: slope k of the extra terminal potential k (H − z) (cost per metre; 0 = none).
    """

    upward: float = 0.0

    @classmethod
    def from_spec(cls, spec: PlannerSpec, upward: float) -> "UpwardPlannerSpec":
        """``spec`` (every field of it) plus the upward potential."""
        fields = {f.name: getattr(spec, f.name) for f in dataclasses.fields(PlannerSpec)}
        return cls(**fields, upward=upward)

    def build_optimizer(self) -> MotionOptimizer:
        return UpwardPotentialOptimizer(self.build_model(), self.options, upward=self.upward)


def grasp_height_cost(
    model: ArmModel,
    options: PlannerOptions,
    context: PlanningContext,
    weights: CostWeights,
    heights: np.ndarray,
) -> np.ndarray:
    """The planner's grasp potential at points on the object's axis at ``heights`` (metres).

    On the axis the axis pull is zero, so this is the height cost g(z) (centre pull, end barriers,
    surface-width cost) exactly as ``Problem._grasp`` computes it.
    """
    problem = Problem(model, options, context, weights)
    obj = context.grasp_object
    pos = np.zeros((1, len(problem.frames), 3))
    out = np.empty(len(heights))
    for i, z in enumerate(heights):
        pos[0, problem.ee_slot] = obj.base + float(z) * obj.axis
        terms: dict[str, float] = {}
        problem._grasp(pos, None, None, terms)
        out[i] = terms["grasp"]
    return out


# ---------------------------------------------------------------------- start configurations
def reach_start(optimizer: MotionOptimizer, weights: CostWeights, position: np.ndarray) -> np.ndarray | None:
    """The last configuration of a free-space plan from the default posture to ``position``
    (a natural posture there), or ``None`` if the plan fails."""
    model = optimizer.model
    context = PlanningContext(
        q_start=np.asarray(model.default_posture, dtype=float), goal=PositionGoal(position)
    )
    result = optimizer.solve(context, weights)
    if not result.success:
        return None
    return np.clip(result.trajectory[-1], model.lower + 1e-6, model.upper - 1e-6)


def pre_grasp_configuration(
    model: ArmModel,
    position: np.ndarray,
    approach: np.ndarray,
    *,
    iterations: int = 300,
    limit_margin: float = 0.1,
) -> np.ndarray | None:
    """A configuration with the palm at ``position`` and its approach axis (body z) along ``approach``.

    Damped least squares on position and approach direction from the default posture, the null
    space pulled towards the default posture, joints kept ``limit_margin`` inside their limits.
    Returns ``None`` when it does not converge (1 mm, 0.6°).
    """
    fid = model.frame_id(model.end_effector)
    q_default = np.asarray(model.default_posture, dtype=float)
    q = q_default.copy()
    approach = np.asarray(approach, dtype=float) / np.linalg.norm(approach)
    lower, upper = model.lower + limit_margin, model.upper - limit_margin
    for _ in range(iterations):
        pos, rot, jac = model.frame_pose(q[None], fid, jacobian=True)
        e_pos = np.asarray(position) - pos[0]
        e_rot = np.cross(rot[0][:, 2], approach)  # rotation vector taking body z towards the approach
        if np.linalg.norm(e_pos) < 1e-3 and np.linalg.norm(e_rot) < 1e-2:
            return q
        J = np.vstack([jac[0, :3], 0.5 * jac[0, 3:]])
        err = np.concatenate([e_pos, 0.5 * e_rot])
        step = J.T @ np.linalg.solve(J @ J.T + 1e-3 * np.eye(6), err)
        step += (np.eye(model.n_joints) - np.linalg.pinv(J) @ J) @ (0.2 * (q_default - q))
        q = np.clip(q + np.clip(step, -0.2, 0.2), lower, upper)
    return None


# ---------------------------------------------------------------------- reporting
def fig6_bars(
    path,
    table: CrossValidationTable,
    *,
    sets: Sequence[str],
    policies: Sequence[str],
    trained_on_elbow: Sequence[str],
    imitation: str = "sketch",
    elbow: str = "elbow_height",
    set_labels: Mapping[str, str] | None = None,
    title: str = "",
) -> None:
    """Fig. 6 layout: per demo set a group of bars, one per policy, imitation (yellow) stacked
    under the elbow term (red; light red for policies not trained on it), failures in black."""
    fig = common.new_figure((10, 4.2), dpi=110)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / len(policies)
    ticks, labels = [], []
    for s, set_name in enumerate(sets):
        for p, policy in enumerate(policies):
            x = s + (p - (len(policies) - 1) / 2) * width
            row = table.row(policy, set_name)
            imi = row.terms.get(imitation, 0.0)
            elb = row.terms.get(elbow, 0.0)
            fail = row.terms.get("failure", 0.0)
            ax.bar(x, imi, width * 0.9, color="gold", edgecolor="0.3", lw=0.4)
            ax.bar(
                x,
                elb,
                width * 0.9,
                bottom=imi,
                color="tab:red" if policy in trained_on_elbow else "lightcoral",
                edgecolor="0.3",
                lw=0.4,
            )
            if fail:
                ax.bar(x, fail, width * 0.9, bottom=imi + elb, color="k")
            ticks.append(x)
            labels.append(policy)
        label = (set_labels or {}).get(set_name, set_name)
        ax.text(s, 1.01, label, transform=ax.get_xaxis_transform(), ha="center", fontsize=9)
    ax.set_xticks(ticks)
    ax.set_xticklabels(labels, fontsize=8)
    ax.bar(0, 0, color="gold", label="sketch distance (m)")
    ax.bar(0, 0, color="tab:red", label="elbow term, trained on it")
    ax.bar(0, 0, color="lightcoral", label="elbow term, not trained on it")
    ax.set_ylabel("mean loss per demo")
    ax.set_title(title, pad=16)
    ax.legend(fontsize=8, loc="upper left")
    ax.grid(True, axis="y", alpha=0.3)
    common.save_figure(fig, path)
