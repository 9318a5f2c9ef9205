"""Sensitivity of the loss to each θ entry at the final θ: which entries the demos determine.

For the final |θ| (0–10 scale) the mean permanent loss L of cold plans on the permanent demos (the
value the tuner judges a θ on, ``evaluate_policies(..., cold=[True] * k)``) is evaluated at θ, at
θ ± h e_i for every entry i and at θ (1 ± h / ‖θ‖), the overall-scale direction: 2d + 3 policies
in ONE evaluator batch ((2d + 3) × demos plans; d = 12, 8 demos, horizon 20: ~5 s on one core).
From those, per entry and along the unit overall-scale direction θ / ‖θ‖:

* ``curvature`` c_i = ∂²L/∂θ_i² by the central second difference [loss per unit² on the 0–10 scale],
  ``slope`` g_i = ∂L/∂θ_i by the central first difference, and the measured loss changes
  L(θ ± h e_i) − L(θ);
* ``one_unit`` = ½ c_i / L(θ): the relative loss increase a one-unit change of that entry alone
  would cause (quadratic model);
* ``uncertainty`` = sd_j(g_ij) / (√N c_i): the standard error of the entry's optimum if the N demos
  were drawn again, from the spread of the per-demo slopes g_ij (the optimum of the mean loss moves
  by δḡ / c when the mean slope moves by δḡ; demos are independent).  In units of the 0–10 scale.
* ``dominant_demo``: the demo with the largest share of the (positive) per-demo curvatures — an
  entry determined by one demo alone is determined by that demo's noise too.

**Step.**  h = 0.5 by default, on the 0–10 scale the tuner searches (σ0 = 2) and learned θ's are
compared on: about CMA's step size late in a run, so the differences show what a half-unit error
costs.  On bags/sample the curvatures for h = 0.02, 0.1, 0.5 and 1 agree within a factor 1.5
(most within 5 %) and give the same classes, except for an entry at a class threshold and one where
a plan switches between local optima inside the 0.5 step (CMA's steps see such switches too); a
much larger step leaves the region where L is quadratic.  Near 0 the low-side
step is shortened to θ_i (but not below h / 4) so that it does not cross 0, where |θ| folds the
search space back onto itself and L has a kink; an entry below h / 4 sits at that lower bound and
its low point is θ_i − h, read as |θ_i − h| by the cost exactly as CMA's candidates are (the
curvature of the loss in the tuner's signed search space).  Uneven steps use the three-point
formulas for uneven spacing.

**The overall scale is free.**  A plan depends on the ratios of the weights, so multiplying every
entry of θ by one factor changes a plan only through the weights that are not exposed (with the
default exposure: joint accelerations and the joint-limit penalty, which keep their raw defaults):
the demos hardly determine it, and entries are determined relative to each other, never in absolute
size.  The report measures the curvature along that direction, classifies it like an entry and
says so in its first advice line; when a space leaves weights that matter unexposed (e.g. only two
of seven joint velocities), the scale is no longer free and the line says that instead.

**Classes** (thresholds on ``one_unit``, documented defaults): ``determined`` if a one-unit change
alone raises the loss by ≥ 10 %, ``free`` if by < 1 %, ``weak`` in between; a curvature ≤ 0 (flat,
or a plan switching between local optima inside the step) is ``free``.  With noisy demos the loss
at the optimum is mostly their noise floor: an entry whose unit change costs under a percent of it
drifts by units wherever the noise pulls it (``benchmarks/recover.py`` measured that for posture).
``relative_curvature`` (c_i / the largest c) ranks the entries among each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal, Mapping

import numpy as np

from dlmioc_ros.learning.demos import Demonstration
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.evaluators import Evaluator
from dlmioc_ros.learning.losses import CompositeLoss
from dlmioc_ros.learning.timing import DurationModel
from dlmioc_ros.learning.tuner import ReferenceCache, evaluate_policies
from dlmioc_ros.planning import ParameterSpace
from dlmioc_ros.robot import ArmModel

__all__ = [
    "DEFAULT_DETERMINED_THRESHOLD",
    "DEFAULT_FREE_THRESHOLD",
    "DEFAULT_SENSITIVITY_STEP",
    "SCALE_NAME",
    "EntrySensitivity",
    "SensitivityClass",
    "SensitivityReport",
    "entry_advice",
    "finite_difference_steps",
    "sensitivity_policies",
    "sensitivity_report",
]

DEFAULT_SENSITIVITY_STEP = 0.5
"""Finite-difference step h on the 0–10 scale (see the module docstring)."""
DEFAULT_DETERMINED_THRESHOLD = 0.10
"""An entry is determined when a one-unit change alone raises the loss by at least this share."""
DEFAULT_FREE_THRESHOLD = 0.01
"""An entry is free when a one-unit change alone raises the loss by less than this share."""
SCALE_NAME = "overall scale"
"""Name of the overall-scale direction θ / ‖θ‖ in the report."""

SensitivityClass = Literal["determined", "weak", "free"]


@dataclass(frozen=True)
class EntrySensitivity:
    """How the mean permanent loss reacts to one θ entry (or to the overall scale).

    Attributes:
        name: θ entry name (``SCALE_NAME`` for the overall-scale direction).
        value: |θ_i| at the final θ (for the scale: ‖θ‖).
        step_up, step_down: the steps taken up and down (h, or the shortened low side).
        loss_up, loss_down: L(θ + step_up e_i) − L(θ) and L(θ − step_down e_i) − L(θ).
        curvature: ∂²L/∂θ_i² by the second difference [loss / unit²].
        slope: ∂L/∂θ_i by the first difference [loss / unit].
        one_unit: ½ curvature / L(θ), the relative loss increase of a one-unit change.
        relative_curvature: curvature / the largest entry curvature (the scale not counted).
        uncertainty: standard error of the entry's optimum over resampled demos [units]; inf when
            the curvature is ≤ 0, NaN with fewer than 2 demos.
        dominant_demo: key of the demo with the largest share of the per-demo curvatures.
        dominant_share: that share (0–1; 1 = that demo alone curves the loss).
        classification: ``determined``, ``weak`` or ``free`` (see the module docstring).
        failures: failed plans at θ ± step (they carry the failure penalty into the differences).
    """

    name: str
    value: float
    step_up: float
    step_down: float
    loss_up: float
    loss_down: float
    curvature: float
    slope: float
    one_unit: float
    relative_curvature: float
    uncertainty: float
    dominant_demo: str
    dominant_share: float
    classification: SensitivityClass
    failures: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "value": self.value,
            "class": self.classification,
            "curvature": self.curvature,
            "slope": self.slope,
            "step_up": self.step_up,
            "step_down": self.step_down,
            "loss_change_up": self.loss_up,
            "loss_change_down": self.loss_down,
            "one_unit_relative_loss_change": self.one_unit,
            "relative_curvature": self.relative_curvature,
            "uncertainty": self.uncertainty,
            "dominant_demo": self.dominant_demo,
            "dominant_share": self.dominant_share,
            "failed_plans": self.failures,
        }


@dataclass(frozen=True)
class SensitivityReport:
    """The per-entry sensitivity of the mean permanent loss at the final θ.

    Attributes:
        theta: (d,) the |θ| examined.
        loss: L(θ), mean permanent loss of cold plans over ``demos`` demos.
        step: the finite-difference step h.
        entries: one per θ entry, in the space's order.
        scale: the overall-scale direction θ / ‖θ‖ (its curvature is per unit² along that
            direction, comparable to the entries').
        demos: number of demos evaluated.
        failures: failed plans in the whole batch (incl. at θ itself).
        determined_threshold, free_threshold: the class thresholds on ``one_unit``.
        meanings: one line per entry for humans (``ParameterSpace.registry``).
    """

    theta: np.ndarray
    loss: float
    step: float
    entries: tuple[EntrySensitivity, ...]
    scale: EntrySensitivity
    demos: int
    failures: int
    determined_threshold: float = DEFAULT_DETERMINED_THRESHOLD
    free_threshold: float = DEFAULT_FREE_THRESHOLD
    meanings: Mapping[str, str] | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.entries)

    def entry(self, name: str) -> EntrySensitivity:
        for entry in self.entries:
            if entry.name == name:
                return entry
        raise LearningError(f"no θ entry {name!r} in the sensitivity report; have {list(self.names)}")

    def named(self, classification: SensitivityClass) -> tuple[str, ...]:
        """The entries of one class, most sensitive (largest curvature) first."""
        chosen = [e for e in self.entries if e.classification == classification]
        return tuple(e.name for e in sorted(chosen, key=lambda e: -e.curvature))

    @property
    def determined(self) -> tuple[str, ...]:
        return self.named("determined")

    @property
    def weakly_determined(self) -> tuple[str, ...]:
        """Entries the demos determine weakly or not at all (classes ``weak``, then ``free``)."""
        return self.named("weak") + self.named("free")

    def scale_statement(self) -> str:
        """The sentence about the overall scale (always the first line of the advice)."""
        largest = max((e.curvature for e in self.entries), default=0.0)
        ratio = self.scale.curvature / largest if largest > 0 else math.nan
        numbers = (
            f"curvature along θ/‖θ‖ {self.scale.curvature:.3g}, {_percent(ratio)} of the largest "
            f"entry's; a one-unit step along it changes the loss by {_percent(self.scale.one_unit)}"
        )
        if self.scale.classification == "free":
            return (
                "the overall scale of θ is free: the plans depend on the ratios of the weights, so "
                "multiplying every entry by one factor changes them only through the fixed, non-exposed "
                f"weights ({numbers}); compare θ's by their ratios, not their size"
            )
        how = "only weakly determined" if self.scale.classification == "weak" else "determined"
        return (
            f"the overall scale of θ is {how} here ({numbers}), and only because weights that matter "
            "are not exposed and keep their fixed raw values (the plans depend on the ratios of all "
            "weights): read θ relative to those, or expose them"
        )

    def advice(self) -> list[str]:
        """Human-readable lines: the scale, the determined entries, what to demonstrate for the rest."""
        lines = [self.scale_statement()]
        if self.determined:
            lines.append("determined by these demos: " + ", ".join(self.determined))
        for name in self.weakly_determined:
            e = self.entry(name)
            if e.curvature <= 0:
                how = (
                    f"not determined by these demos (curvature {e.curvature:.2g} <= 0: the loss is flat, "
                    "or a plan switches between local optima within the step)"
                )
            else:
                what = "not determined" if e.classification == "free" else "only weakly determined"
                how = (
                    f"{what} by these demos (a one-unit change alone moves the loss by "
                    f"{_percent(e.one_unit)}, optimum ± {e.uncertainty:.2g})"
                )
            lines.append(f"{name} is {how}: add {entry_advice(name)}")
        for e in self.entries:
            single = e.classification != "free" and e.dominant_share > 0.8 and self.demos > 2
            if single:
                lines.append(
                    f"{e.name} is determined almost only by demo {e.dominant_demo} "
                    f"({100 * e.dominant_share:.0f} % of its curvature): add more demos like it"
                )
        for e in self.entries:
            drop = -min(e.loss_up, e.loss_down) / self.loss if self.loss > 0 else 0.0
            if drop >= self.free_threshold:  # measured at one step, not extrapolated
                direction = "up" if e.loss_up < e.loss_down else "down"
                step = e.step_up if direction == "up" else e.step_down
                lines.append(
                    f"{e.name}: moving it {direction} by {step:g} lowers the loss by {_percent(drop)}: "
                    "this θ is not at the optimum of these demos in this entry"
                )
        failed = [e.name for e in (*self.entries, self.scale) if e.failures]
        if failed:
            lines.append(
                "plans failed next to this θ for "
                + ", ".join(failed)
                + ": their differences contain the failure penalty"
            )
        return lines

    def format(self) -> str:
        """A fixed-width table: entry, |θ|, curvature, loss changes, one-unit change, ±, class."""
        header = ["entry", "|θ|", "curvature", "ΔL(+h)", "ΔL(−h)", "slope", "1 unit", "±", "class"]
        rows = [
            [
                e.name,
                f"{e.value:.3f}",
                f"{e.curvature:.3g}",
                f"{e.loss_up:.3g}",
                f"{e.loss_down:.3g}",
                f"{e.slope:.3g}",
                _percent(e.one_unit),
                f"{e.uncertainty:.2g}",
                e.classification if e is not self.scale else f"{e.classification} (scale)",
            ]
            for e in (*self.entries, self.scale)
        ]
        widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
        out = [
            f"loss at θ {self.loss:.6g} over {self.demos} demos, step h = {self.step:g} (0–10 scale), "
            f"{self.failures} failed plans; 1 unit = ½ curvature / loss, ± = standard error of the optimum",
            "  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip(),
            "  ".join("-" * w for w in widths),
        ]
        out.extend("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows)
        return "\n".join(out)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for result.yaml (floats, ints, strings, lists, dicts)."""
        meanings = self.meanings or {}
        entries = []
        for e in self.entries:
            row = e.to_dict()
            if e.name in meanings:
                row["meaning"] = meanings[e.name]
            entries.append(row)
        scale = {**self.scale.to_dict(), "statement": self.scale_statement()}
        return {
            "loss": self.loss,
            "demos": self.demos,
            "step": self.step,
            "failed_plans": self.failures,
            "method": (
                "mean permanent loss of cold plans at theta and theta +- step per entry (0-10 scale, low "
                "side shortened near 0) and along theta/|theta|; one_unit_relative_loss_change = "
                "curvature / 2 / loss; uncertainty = standard error of the optimum over resampled demos"
            ),
            "thresholds": {"determined": self.determined_threshold, "free": self.free_threshold},
            "determined": list(self.determined),
            "weakly_determined": list(self.named("weak")),
            "free": list(self.named("free")),
            "overall_scale": scale,
            "entries": entries,
            "advice": self.advice(),
        }


def _percent(value: float) -> str:
    if not math.isfinite(value):
        return "n/a"
    return f"{100.0 * value:.2g} %" if abs(value) < 0.1 else f"{100.0 * value:.0f} %"


def entry_advice(name: str) -> str:
    """What kind of demos determine entry ``name`` (the words after "add")."""
    family, _, detail = name.partition("/")
    if family == "joint_velocity":
        return f"demos that move {detail} by different amounts (some moving it a lot, some hardly at all)"
    if family == "joint_acceleration":
        return f"demos in which {detail} starts and stops differently (short and long moves of that joint)"
    if family == "task_velocity":
        return (
            "demos whose end-effector paths differ from joint-space straight lines (long reaches "
            "across the workspace, some straight and some curved in task space)"
        )
    if family == "cylinder_radial":
        return "demos with obstacles close to the path, approached and left at different distances"
    if family == "cylinder_angular":
        return "demos with obstacles close to the path, passed around on different sides and radii"
    if family == "posture":
        return "demos that differ in start and goal posture (away from the default posture and each other)"
    if family == "terminal_posture":
        return "demos that differ in goal posture (similar goals reached in different final postures)"
    if family == "joint_limit":
        return "demos that move close to the joint limits"
    if family == "orientation":
        return "demos in which the end-effector orientation differs"
    if family.startswith("grasp_"):
        return "grasp demos (grasp points on objects of different sizes and shapes)"
    return "demos that differ in what this entry penalizes"


def finite_difference_steps(theta: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """(up, down) step per entry of |θ|: h up; h down, shortened near 0 (see the module docstring)."""
    theta = np.abs(np.asarray(theta, dtype=float))
    up = np.full(theta.shape, float(step))
    down = np.minimum(float(step), theta)
    down[theta < step / 4.0] = step  # at the lower bound: through 0, read as |θ| like CMA's candidates
    return up, down


def sensitivity_policies(theta: np.ndarray, step: float) -> list[np.ndarray]:
    """The 2d + 3 policies of one report: θ, θ + up_i e_i and θ − down_i e_i per entry, θ (1 ± h/‖θ‖)."""
    theta = np.abs(np.asarray(theta, dtype=float))
    up, down = finite_difference_steps(theta, step)
    policies = [theta.copy()]
    for i in range(theta.shape[0]):
        plus, minus = theta.copy(), theta.copy()
        plus[i] += up[i]
        minus[i] -= down[i]
        policies.extend([plus, minus])
    unit = theta / float(np.linalg.norm(theta))
    policies.extend([theta + step * unit, theta - step * unit])
    return policies


def _differences(
    l0: np.ndarray | float, l_up: np.ndarray | float, l_down: np.ndarray | float, a: float, b: float
) -> np.ndarray:
    """(2, ...) curvature and slope from L(x + a), L(x), L(x − b) by the uneven three-point formulas."""
    du, dd = np.asarray(l_up, dtype=float) - l0, np.asarray(l_down, dtype=float) - l0
    denominator = a * b * (a + b)
    return np.stack([2.0 * (b * du + a * dd) / denominator, (b * b * du - a * a * dd) / denominator])


def _classify(curvature: float, one_unit: float, determined: float, free: float) -> SensitivityClass:
    if math.isnan(one_unit) or curvature <= 0:
        return "free"
    if one_unit >= determined:  # incl. inf: failed plans next to θ, the entry matters
        return "determined"
    return "free" if one_unit < free else "weak"


def sensitivity_report(
    theta: np.ndarray,
    demos: Mapping[str, Demonstration],
    *,
    space: ParameterSpace,
    loss: CompositeLoss,
    model: ArmModel,
    evaluator: Evaluator,
    step: float = DEFAULT_SENSITIVITY_STEP,
    determined_threshold: float = DEFAULT_DETERMINED_THRESHOLD,
    free_threshold: float = DEFAULT_FREE_THRESHOLD,
    generation: int = 0,
    references: ReferenceCache | None = None,
    durations: DurationModel | None = None,
) -> SensitivityReport:
    """Curvature, loss changes and classes of the mean permanent loss per θ entry, one evaluator batch.

    Args:
        theta: (d,) the final θ (its absolute value is used, as the tuner's cost does).
        demos: the permanent demos θ was judged on (``Tuner.demos`` without its temporary ones).
        step: finite-difference step h on the 0–10 scale (> 0, < ‖θ‖).
        determined_threshold, free_threshold: class thresholds on ½ c / L (0 < free <= determined).
        generation: generation the loss is evaluated at (only temporary terms depend on it; the
            permanent loss leaves them out).
        references: the tuner's reference cache, to reuse its resampled demos.
    """
    theta = np.abs(np.asarray(theta, dtype=float))
    if theta.shape != (space.dim,) or not np.all(np.isfinite(theta)):
        raise LearningError(f"theta must be a finite ({space.dim},) vector for {list(space.names)}")
    if not (math.isfinite(step) and step > 0):
        raise LearningError(f"step must be finite and > 0, got {step!r}")
    if not (0 < free_threshold <= determined_threshold and math.isfinite(determined_threshold)):
        raise LearningError(
            "thresholds must satisfy 0 < free_threshold <= determined_threshold, got "
            f"{free_threshold!r}, {determined_threshold!r}"
        )
    norm = float(np.linalg.norm(theta))
    if not norm > step:
        raise LearningError(f"‖θ‖ = {norm:.3g} must exceed the step {step} for the scale direction")
    d = space.dim
    policies = sensitivity_policies(theta, step)
    reports, _ = evaluate_policies(
        policies,
        demos,
        space=space,
        loss=loss,
        model=model,
        evaluator=evaluator,
        cold=[True] * len(policies),
        generation=generation,
        references=references,
        durations=durations,
    )
    keys = list(demos)
    # All demos are permanent here (no demo weights): LossReport.permanent is the mean of this row.
    per_demo = np.array([[r.per_demo[k].permanent for k in keys] for r in reports])
    values = [r.permanent for r in reports]
    l0 = values[0]
    up, down = finite_difference_steps(theta, step)
    # (name, value, step up, step down, index of the up policy; the down one follows it)
    probes = [
        (name, float(theta[i]), float(up[i]), float(down[i]), 1 + 2 * i) for i, name in enumerate(space.names)
    ]
    probes.append((SCALE_NAME, norm, float(step), float(step), 1 + 2 * d))
    mean_differences = [_differences(l0, values[k], values[k + 1], a, b) for _, _, a, b, k in probes]
    largest = max((float(c) for c, _ in mean_differences[:d] if math.isfinite(c)), default=0.0)
    entries = []
    for (name, value, a, b, k), (c, g) in zip(probes, mean_differences):
        curvature, slope = float(c), float(g)
        demo_curvature, demo_slope = _differences(per_demo[0], per_demo[k], per_demo[k + 1], a, b)
        if len(keys) < 2 or not np.all(np.isfinite(demo_slope)):
            uncertainty = math.nan
        elif curvature <= 0:
            uncertainty = math.inf
        else:
            uncertainty = float(np.std(demo_slope, ddof=1) / math.sqrt(len(keys)) / curvature)
        positive = np.where(np.isfinite(demo_curvature), np.maximum(demo_curvature, 0.0), 0.0)
        j = int(np.argmax(positive))
        share = float(positive[j] / positive.sum()) if positive.sum() > 0 else 0.0
        one_unit = 0.5 * curvature / l0 if l0 > 0 else (math.inf if curvature > 0 else 0.0)
        entries.append(
            EntrySensitivity(
                name=name,
                value=value,
                step_up=a,
                step_down=b,
                loss_up=values[k] - l0,
                loss_down=values[k + 1] - l0,
                curvature=curvature,
                slope=slope,
                one_unit=one_unit,
                relative_curvature=curvature / largest if largest > 0 else math.nan,
                uncertainty=uncertainty,
                dominant_demo=keys[j],
                dominant_share=share,
                classification=_classify(curvature, one_unit, determined_threshold, free_threshold),
                failures=reports[k].failures + reports[k + 1].failures,
            )
        )
    return SensitivityReport(
        theta=theta,
        loss=l0,
        step=float(step),
        entries=tuple(entries[:d]),
        scale=entries[d],
        demos=len(keys),
        failures=sum(r.failures for r in reports),
        determined_threshold=float(determined_threshold),
        free_threshold=float(free_threshold),
        meanings={name: space.registry[name].meaning for name in space.names},
    )
