"""Loss functions of Direct Loss Minimization IOC: imitation terms, extra objectives, composites.

A loss term compares one planned trajectory with one ``DemoReference`` and returns a finite float.
Imitation terms apply only to demos that carry what they need (the key-point loss to joint
trajectories, the sketch loss to sketches, ...); objectives (elbow height, path length,
smoothness) apply to every demo.

``CompositeLoss`` is a weighted sum of terms, averaged over demos (so adding demos does not change
its scale), reported per term and per demo.  A failed plan costs an explicit finite penalty on top
(never NaN: pycma silently replaces NaN by the median).  Temporary terms decay with a half-life in
generations and are dropped below a fraction of their initial weight: the mechanism for advice
given to a live tuner (paper II-B a, c).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Literal, Mapping, Protocol, Sequence, cast, runtime_checkable

import numpy as np

from dlmioc_ros.learning.demos import DemoReference, joint_path_rows, path_length, resample_path
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.robot import ArmModel

__all__ = [
    "DEFAULT_FAILURE_PENALTY",
    "DEFAULT_HALF_LIFE",
    "CompositeLoss",
    "ElbowHeight",
    "FinalConfigurationImitation",
    "GraspPointImitation",
    "JointSmoothness",
    "KeyPointImitation",
    "LossReport",
    "LossTerm",
    "PathLength",
    "PlanFeatures",
    "PlanLoss",
    "SketchImitation",
    "WeightedTerm",
    "imitation_loss",
    "plan_distance",
    "point_polyline_distances",
    "decayed_weight",
    "symmetric_path_distance",
]

# Larger than any loss a successful plan reaches on these arms (Eq. 8 at T = 50 with every key
# point 1 m off is 300 m²), so CMA ranks every failed plan below every successful one.
DEFAULT_FAILURE_PENALTY = 1000.0
# Advice decays to half every 5 generations and is dropped below 1 % (after ~33 generations):
# long enough to steer CMA (a few σ adaptations), short enough not to bias the final policy.
DEFAULT_HALF_LIFE = 5.0
DEFAULT_DROP_FRACTION = 0.01


class PlanFeatures:
    """Kinematic features of one planned trajectory, computed lazily and once.

    Args:
        model: the arm the trajectory was planned for.
        trajectory: (T + 1, n) rows q_0..q_T in radians, model joint order.
        dt: seconds per step.
    """

    def __init__(self, model: ArmModel, trajectory: np.ndarray, dt: float) -> None:
        self.model = model
        self.trajectory = np.asarray(trajectory, dtype=float)
        self.dt = float(dt)

    @property
    def rows(self) -> int:
        return int(self.trajectory.shape[0])

    @cached_property
    def key_points(self) -> np.ndarray:
        """(T + 1, K, 3) key-point positions, metres, world frame."""
        return self.model.key_point_positions(self.trajectory)

    @cached_property
    def path_key_points(self) -> np.ndarray:
        """(T + 1, K, 3) key points of the trajectory resampled along its joint path exactly as
        joint demos are (``joint_path_rows``)."""
        return self.model.key_point_positions(joint_path_rows(self.trajectory, self.rows))

    @cached_property
    def end_effector(self) -> np.ndarray:
        """(T + 1, 3) end-effector positions (a key point's column when the ee is one)."""
        names = self.model.key_point_names
        if self.model.end_effector in names:
            return self.key_points[:, names.index(self.model.end_effector)]
        return self.model.end_effector_positions(self.trajectory)


@runtime_checkable
class LossTerm(Protocol):
    """One loss contribution: ``value`` >= 0 for imitation terms, finite for all."""

    @property
    def name(self) -> str: ...

    def applies_to(self, reference: DemoReference) -> bool: ...

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float: ...


def _check_rows(reference: DemoReference, plan: PlanFeatures, term: str) -> None:
    if reference.rows != plan.rows:
        raise LearningError(
            f"{term}: the demo reference has {reference.rows} rows but the plan has {plan.rows}; "
            "build references with the planner's horizon + 1"
        )


@dataclass(frozen=True)
class KeyPointImitation:
    """Paper Eq. 8: Σ_{t=1..T} Σ_k ‖φ_k(q_demo,t) − φ_k(q_t)‖², metres².

    The demo has lost its timing (it was resampled equidistantly along its joint-space path), so
    by default the plan is resampled the same way before the comparison (``timing="path"``):
    otherwise the planner's slow-in/slow-out velocity profile alone leaves a residual that no θ
    can remove, even for a demo made from that very plan.  ``timing="time"`` compares row t with
    row t (the paper's literal form).  t = 0 is left out: the planner holds q_0 at the context's
    start, so a demo's noisy first sample would only add a constant.

    Attributes:
        timing: ``"path"`` or ``"time"``.
    """

    timing: Literal["path", "time"] = "path"

    def __post_init__(self) -> None:
        if self.timing not in ("path", "time"):
            raise LearningError(f"KeyPointImitation.timing must be 'path' or 'time', got {self.timing!r}")

    @property
    def name(self) -> str:
        return "key_points"

    def applies_to(self, reference: DemoReference) -> bool:
        return reference.key_points is not None

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float:
        _check_rows(reference, plan, self.name)
        if reference.key_points is None:
            raise LearningError(f"{self.name}: the demo reference has no key points")
        planned = plan.path_key_points if self.timing == "path" else plan.key_points
        diff = reference.key_points[1:] - planned[1:]
        return float(np.sum(diff * diff))


def point_polyline_distances(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """(P,) distance of each point (P, 3) to the nearest *segment* of ``polyline`` (S + 1, 3)."""
    points = np.asarray(points, dtype=float)
    polyline = np.asarray(polyline, dtype=float)
    if polyline.shape[0] == 1:
        return cast(np.ndarray, np.linalg.norm(points - polyline[0], axis=1))
    a = polyline[:-1]
    d = polyline[1:] - a
    dd = np.einsum("sj,sj->s", d, d)
    rel = points[:, None, :] - a[None, :, :]  # (P, S, 3)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(dd > 0.0, np.einsum("psj,sj->ps", rel, d) / np.where(dd > 0.0, dd, 1.0), 0.0)
    s = np.clip(s, 0.0, 1.0)
    closest = rel - s[:, :, None] * d[None, :, :]
    return cast(np.ndarray, np.sqrt(np.min(np.einsum("psj,psj->ps", closest, closest), axis=1)))


def _arc_samples(polyline: np.ndarray, resolution: float, min_samples: int, max_samples: int) -> np.ndarray:
    rows = int(np.clip(math.ceil(path_length(polyline) / resolution) + 1, min_samples, max_samples))
    return resample_path(polyline, rows)


def symmetric_path_distance(
    path_a: np.ndarray,
    path_b: np.ndarray,
    *,
    resolution: float = 0.005,
    min_samples: int = 32,
    max_samples: int = 2000,
) -> float:
    """Average distance between two 3-D paths, both ways, in metres.

    Each path is resampled equidistantly along its arc length (spacing ``resolution`` metres,
    within [min_samples, max_samples]) and the mean distance of those samples to the other path's
    segments is taken; the result is the mean of both directions.  Averaging over arc-length
    samples rather than over given vertices makes it independent of how densely either path was
    sampled; measuring to segments rather than vertices makes it exact for coarse polylines.
    """
    a = _arc_samples(path_a, resolution, min_samples, max_samples)
    b = _arc_samples(path_b, resolution, min_samples, max_samples)
    a_to_b = float(np.mean(point_polyline_distances(a, np.asarray(path_b, dtype=float))))
    b_to_a = float(np.mean(point_polyline_distances(b, np.asarray(path_a, dtype=float))))
    return 0.5 * (a_to_b + b_to_a)


def plan_distance(reference: DemoReference, plan: PlanFeatures) -> float:
    """How far a plan is from a demo, in metres, for people rather than for the search.

    Trajectory demos: mean distance over rows 1..T and key points of the path-resampled plan's
    key points to the demo's (the timing-free comparison ``KeyPointImitation`` makes).  Sketches:
    the symmetric end-effector path distance.  Final configurations: mean final key-point
    distance.  Grasp points: the final end-effector distance.
    """
    if reference.key_points is not None:
        diff = reference.key_points[1:] - plan.path_key_points[1:]
        return float(np.mean(np.linalg.norm(diff, axis=-1)))
    if reference.sketch is not None:
        return symmetric_path_distance(plan.end_effector, reference.sketch)
    if reference.final_key_points is not None:
        return float(np.mean(np.linalg.norm(reference.final_key_points - plan.key_points[-1], axis=-1)))
    if reference.grasp_point is not None:
        return float(np.linalg.norm(reference.grasp_point - plan.end_effector[-1]))
    raise LearningError("plan_distance: the demo reference has nothing to compare a plan with")


@dataclass(frozen=True)
class SketchImitation:
    """Paper V-B: average distance between the planned end-effector trace and the sketch, metres.

    Attributes:
        resolution: arc-length sample spacing in metres used for both paths (> 0).
    """

    resolution: float = 0.005

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution) and self.resolution > 0):
            raise LearningError(f"SketchImitation.resolution must be > 0 m, got {self.resolution!r}")

    @property
    def name(self) -> str:
        return "sketch"

    def applies_to(self, reference: DemoReference) -> bool:
        return reference.sketch is not None

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float:
        if reference.sketch is None:
            raise LearningError(f"{self.name}: the demo reference has no sketch")
        return symmetric_path_distance(plan.end_effector, reference.sketch, resolution=self.resolution)


@dataclass(frozen=True)
class FinalConfigurationImitation:
    """Σ_k ‖φ_k(q_demo) − φ_k(q_T)‖² over key points at t = T, metres².

    Key points rather than joint angles, as in Eq. 8: joint differences the body does not show
    (e.g. a wrist roll of a symmetric hand) cost little, large-lever joints cost much.
    """

    @property
    def name(self) -> str:
        return "final_configuration"

    def applies_to(self, reference: DemoReference) -> bool:
        return reference.final_key_points is not None

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float:
        diff = reference.final_key_points - plan.key_points[-1]
        return float(np.sum(diff * diff))


@dataclass(frozen=True)
class GraspPointImitation:
    """Distance of the end effector (palm) at t = T to the demonstrated grasp point, metres."""

    @property
    def name(self) -> str:
        return "grasp_point"

    def applies_to(self, reference: DemoReference) -> bool:
        return reference.grasp_point is not None

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float:
        return float(np.linalg.norm(plan.end_effector[-1] - reference.grasp_point))


@dataclass(frozen=True)
class ElbowHeight:
    """Paper V-C: mean height of the elbow key point over t = 0..T above ``reference_height``, metres.

    Attributes:
        key_point: key-point frame of the elbow.
        reference_height: height (world z, metres) subtracted so that the value reads as
            "how far above the reference"; does not change the argmin.
    """

    key_point: str = "lwr_elbow"
    reference_height: float = 0.0

    @property
    def name(self) -> str:
        return "elbow_height"

    def applies_to(self, reference: DemoReference) -> bool:
        return True

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float:
        names = plan.model.key_point_names
        if self.key_point not in names:
            raise LearningError(
                f"ElbowHeight.key_point {self.key_point!r} is not a key point of the model: {list(names)}"
            )
        z = plan.key_points[:, names.index(self.key_point), 2]
        return float(np.mean(z) - self.reference_height)


@dataclass(frozen=True)
class PathLength:
    """Length of the planned path: end-effector trace in metres or joint-space path in radians.

    Attributes:
        space: ``"end_effector"`` or ``"joints"``.
    """

    space: Literal["end_effector", "joints"] = "end_effector"

    def __post_init__(self) -> None:
        if self.space not in ("end_effector", "joints"):
            raise LearningError(f"PathLength.space must be 'end_effector' or 'joints', got {self.space!r}")

    @property
    def name(self) -> str:
        return "path_length" if self.space == "end_effector" else "joint_path_length"

    def applies_to(self, reference: DemoReference) -> bool:
        return True

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float:
        return path_length(plan.end_effector if self.space == "end_effector" else plan.trajectory)


_DERIVATIVE_NAMES = {1: "joint_velocity_energy", 2: "joint_acceleration_energy", 3: "joint_jerk"}


@dataclass(frozen=True)
class JointSmoothness:
    """Σ_t ‖d^k q / dt^k‖² dt by finite differences over the whole trajectory.

    k = 1 is a kinetic-energy proxy (rad²/s), k = 2 an effort / energy proxy (rad²/s³),
    k = 3 the integrated squared jerk (rad²/s⁵).

    Attributes:
        order: k in {1, 2, 3}.
    """

    order: int = 2

    def __post_init__(self) -> None:
        if self.order not in _DERIVATIVE_NAMES:
            raise LearningError(f"JointSmoothness.order must be 1, 2 or 3, got {self.order!r}")

    @property
    def name(self) -> str:
        return _DERIVATIVE_NAMES[self.order]

    def applies_to(self, reference: DemoReference) -> bool:
        return True

    def value(self, reference: DemoReference, plan: PlanFeatures) -> float:
        if plan.rows <= self.order:
            return 0.0
        deriv = np.diff(plan.trajectory, n=self.order, axis=0) / plan.dt**self.order
        return float(np.sum(deriv * deriv) * plan.dt)


@dataclass(frozen=True)
class WeightedTerm:
    """A loss term with its weight; temporary when ``half_life`` is set.

    Attributes:
        term: the loss term.
        weight: weight at ``start_generation`` (> 0).
        half_life: generations for the weight to halve; ``None`` = permanent.
        start_generation: generation the term was added at (the tuner sets it).
        drop_fraction: a temporary term is dropped once its weight falls below
            ``drop_fraction × weight``.
        label: name in reports; defaults to ``term.name``.
    """

    term: LossTerm
    weight: float = 1.0
    half_life: float | None = None
    start_generation: int = 0
    drop_fraction: float = DEFAULT_DROP_FRACTION
    label: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.term, LossTerm):
            raise LearningError(f"WeightedTerm.term must be a LossTerm, got {type(self.term).__name__}")
        if not (math.isfinite(self.weight) and self.weight > 0):
            raise LearningError(
                f"WeightedTerm.weight of {self.name!r} must be finite and > 0, got {self.weight!r}"
            )
        if self.half_life is not None and not (math.isfinite(self.half_life) and self.half_life > 0):
            raise LearningError(
                f"WeightedTerm.half_life of {self.name!r} must be > 0 generations, got {self.half_life!r}"
            )
        if not (0.0 < self.drop_fraction < 1.0):
            raise LearningError(f"WeightedTerm.drop_fraction must be in (0, 1), got {self.drop_fraction!r}")

    @property
    def name(self) -> str:
        return self.label if self.label is not None else self.term.name

    @property
    def temporary(self) -> bool:
        return self.half_life is not None

    def weight_at(self, generation: int) -> float:
        """Weight at a generation; 0 once a temporary term has decayed below its drop threshold."""
        if self.half_life is None:
            return self.weight
        return decayed_weight(
            self.weight, self.half_life, self.start_generation, generation, self.drop_fraction
        )


def decayed_weight(
    weight: float, half_life: float, start: int, generation: int, drop_fraction: float
) -> float:
    """``weight × 2^-(generation − start) / half_life``, or 0 once below ``drop_fraction × weight``."""
    factor = 0.5 ** (max(0, generation - start) / half_life)
    return weight * factor if factor >= drop_fraction else 0.0


@dataclass(frozen=True)
class PlanLoss:
    """The loss of one plan against one demo.

    Attributes:
        total: weighted sum of the applicable terms, plus ``penalty`` if the plan failed.
        terms: weighted contribution of each applicable term by name (``"failure"`` for the
            penalty), summing to ``total``.
        raw: unweighted value of each applicable term.
        permanent: ``total`` without temporary terms (what "best θ" is judged on).
        failed: the planner reported failure or returned no usable trajectory.
    """

    total: float
    terms: Mapping[str, float]
    raw: Mapping[str, float]
    permanent: float
    failed: bool


@dataclass(frozen=True)
class LossReport:
    """The loss of one policy θ over a demo set.

    Attributes:
        total: weighted mean of the per-demo totals (the value handed to CMA); every demo has
            weight 1 except temporary ones (advice), whose weight decays.
        permanent: mean of the permanent totals of the permanent demos (what "best θ" is judged
            on); the weighted mean over all demos if every demo is temporary.
        per_demo: plan loss by demo key (unweighted).
        terms: weighted mean contribution of each term (0 where it did not apply); the values
            sum to ``total``.
        failures: number of failed plans.
    """

    total: float
    permanent: float
    per_demo: Mapping[str, PlanLoss]
    terms: Mapping[str, float]
    failures: int

    @classmethod
    def combine(
        cls, per_demo: Mapping[str, PlanLoss], weights: Mapping[str, float] | None = None
    ) -> "LossReport":
        """Combine per-demo losses; ``weights`` (> 0) of the temporary demos, all others weigh 1."""
        if not per_demo:
            raise LearningError("a loss report needs at least one demo")
        weights = weights or {}
        w = {key: float(weights.get(key, 1.0)) for key in per_demo}
        if not all(math.isfinite(v) and v > 0 for v in w.values()):
            raise LearningError(f"demo weights must be finite and > 0, got {w}")
        total_weight = sum(w.values())
        names: list[str] = []
        for loss in per_demo.values():
            names.extend(n for n in loss.terms if n not in names)
        terms = {
            n: sum(w[k] * loss.terms.get(n, 0.0) for k, loss in per_demo.items()) / total_weight
            for n in names
        }
        permanent_keys = [k for k in per_demo if k not in weights]
        if permanent_keys:
            permanent = sum(per_demo[k].permanent for k in permanent_keys) / len(permanent_keys)
        else:
            permanent = sum(w[k] * loss.permanent for k, loss in per_demo.items()) / total_weight
        return cls(
            total=sum(w[k] * loss.total for k, loss in per_demo.items()) / total_weight,
            permanent=permanent,
            per_demo=dict(per_demo),
            terms=terms,
            failures=sum(loss.failed for loss in per_demo.values()),
        )


def _usable(trajectory: object, reference: DemoReference) -> bool:
    """False for a missing or non-finite trajectory (a failed plan); raises for a wrong shape."""
    if trajectory is None:
        return False
    arr = np.asarray(trajectory, dtype=float)
    if arr.ndim != 2 or arr.shape[0] != reference.rows:
        # A planner with another horizon than the references were built for is a set-up bug.
        raise LearningError(
            f"plan trajectory has shape {arr.shape}, the demo reference expects {reference.rows} rows"
        )
    return bool(np.all(np.isfinite(arr)))


@dataclass(frozen=True)
class CompositeLoss:
    """Weighted sum of loss terms with an explicit penalty for failed plans.

    Attributes:
        terms: weighted terms with unique names.
        failure_penalty: added to a failed plan's loss (finite, > 0).  A failed plan's trajectory
            is still scored when it is usable (right shape, finite), so a population of failures
            keeps a ranking; an unusable one costs 2 × the penalty.
    """

    terms: tuple[WeightedTerm, ...]
    failure_penalty: float = DEFAULT_FAILURE_PENALTY

    def __post_init__(self) -> None:
        terms = tuple(self.terms)
        for i, t in enumerate(terms):
            if not isinstance(t, WeightedTerm):
                raise LearningError(
                    f"CompositeLoss.terms[{i}] must be a WeightedTerm, got {type(t).__name__}"
                )
        names = [t.name for t in terms]
        if len(set(names)) != len(names):
            raise LearningError(f"CompositeLoss.terms names must be unique, got {names}")
        if "failure" in names:
            raise LearningError("'failure' is reserved for the failed-plan penalty")
        if not (math.isfinite(self.failure_penalty) and self.failure_penalty > 0):
            raise LearningError(
                f"CompositeLoss.failure_penalty must be finite and > 0, got {self.failure_penalty!r}"
            )
        object.__setattr__(self, "terms", terms)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.terms)

    def with_term(
        self,
        term: LossTerm,
        weight: float = 1.0,
        *,
        half_life: float | None = None,
        generation: int = 0,
        drop_fraction: float = DEFAULT_DROP_FRACTION,
        label: str | None = None,
    ) -> "CompositeLoss":
        """A copy with one more term (temporary if ``half_life`` is given, decaying from ``generation``)."""
        new = WeightedTerm(term, weight, half_life, generation, drop_fraction, label)
        return replace(self, terms=self.terms + (new,))

    def without(self, name: str) -> "CompositeLoss":
        if name not in self.names:
            raise LearningError(f"no loss term named {name!r}; terms are {list(self.names)}")
        return replace(self, terms=tuple(t for t in self.terms if t.name != name))

    def pruned(self, generation: int) -> "CompositeLoss":
        """A copy without the temporary terms that have decayed below their threshold."""
        return replace(self, terms=tuple(t for t in self.terms if t.weight_at(generation) > 0.0))

    def applicable(self, reference: DemoReference) -> bool:
        """True if at least one permanent term measures something for this demo."""
        return any(not t.temporary and t.term.applies_to(reference) for t in self.terms)

    def evaluate(
        self,
        reference: DemoReference,
        *,
        model: ArmModel,
        trajectory: np.ndarray | None,
        dt: float,
        success: bool,
        generation: int = 0,
    ) -> PlanLoss:
        """Loss of one plan (trajectory (T + 1, n), ``dt`` s) against one demo reference."""
        usable = _usable(trajectory, reference)
        terms: dict[str, float] = {}
        raw: dict[str, float] = {}
        permanent = 0.0
        if usable:
            plan = PlanFeatures(model, np.asarray(trajectory, dtype=float), dt)
            for t in self.terms:
                weight = t.weight_at(generation)
                if weight <= 0.0 or not t.term.applies_to(reference):
                    continue
                value = float(t.term.value(reference, plan))
                raw[t.name] = value
                terms[t.name] = weight * value
                if not t.temporary:
                    permanent += weight * value
            if not all(math.isfinite(v) for v in terms.values()):
                usable, terms, raw, permanent = False, {}, {}, 0.0
        failed = not (success and usable)
        if failed:
            penalty = self.failure_penalty if usable else 2.0 * self.failure_penalty
            terms["failure"] = penalty
            permanent += penalty
        return PlanLoss(
            total=float(sum(terms.values())), terms=terms, raw=raw, permanent=permanent, failed=failed
        )


def imitation_loss(
    *,
    key_points: float = 1.0,
    sketch: float = 1.0,
    final_configuration: float = 1.0,
    grasp_point: float = 1.0,
    failure_penalty: float = DEFAULT_FAILURE_PENALTY,
    extra: Sequence[WeightedTerm] = (),
) -> CompositeLoss:
    """The four imitation terms, each applying to its demo kind; weight 0 leaves a term out."""
    terms: list[WeightedTerm] = []
    for weight, term in (
        (key_points, KeyPointImitation()),
        (sketch, SketchImitation()),
        (final_configuration, FinalConfigurationImitation()),
        (grasp_point, GraspPointImitation()),
    ):
        if weight:
            terms.append(WeightedTerm(term, weight))
    return CompositeLoss(tuple(terms) + tuple(extra), failure_penalty=failure_penalty)
