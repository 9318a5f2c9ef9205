"""Reports: results (YAML / JSON), history (CSV), learning curve (PNG), cross-validation tables,
the sensitivity report (YAML, PNG; ``dlmioc_ros.learning.sensitivity``).

The cross-validation table has the shape of the paper's Fig. 6: the loss of each policy (learned
ones and an initial random one) on each demo set (training and test), split into per-term
contributions.  Plots use matplotlib's Agg canvas directly (no pyplot, no display); every file is
written atomically.
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import numpy as np
import yaml

from dlmioc_ros.learning.checkpoint import atomic_write_bytes, atomic_write_text
from dlmioc_ros.learning.demos import Demonstration, JointTrajectoryDemo
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.evaluators import Evaluator, PlanResultLike
from dlmioc_ros.learning.losses import CompositeLoss
from dlmioc_ros.learning.sensitivity import SensitivityReport
from dlmioc_ros.learning.timing import DurationModel, time_aligned_error, timing_free_error
from dlmioc_ros.learning.tuner import GenerationRecord, TunerResult, evaluate_policies
from dlmioc_ros.planning import ParameterSpace
from dlmioc_ros.robot import ArmModel

__all__ = [
    "CrossValidationRow",
    "CrossValidationTable",
    "cross_validate",
    "history_rows",
    "plot_cross_validation",
    "plot_learning_curve",
    "plot_sensitivity",
    "random_policy",
    "result_document",
    "split_demos",
    "write_history_csv",
    "write_results",
    "write_sensitivity",
]

_HISTORY_COLUMNS = (
    "generation",
    "restart",
    "population",
    "demos",
    "epoch",
    "best_loss",
    "median_loss",
    "best_permanent",
    "mean_loss",
    "best_so_far",
    "evaluations",
    "failed_plans",
    "sigma",
    "wall_time",
    "elapsed",
    "advice",
)


def _plain(value: Any) -> Any:
    """YAML/JSON-safe copy: numpy scalars and arrays to Python numbers and lists."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value


def history_rows(history: Sequence[GenerationRecord]) -> list[dict[str, Any]]:
    """One dict per generation: the fixed columns plus ``term:<name>`` for the best candidate."""
    terms: list[str] = []
    for record in history:
        terms.extend(n for n in record.terms if n not in terms)
    rows = []
    for record in history:
        row = {name: getattr(record, name) for name in _HISTORY_COLUMNS}
        row.update({f"term:{n}": record.terms.get(n, 0.0) for n in terms})
        rows.append(row)
    return rows


def write_history_csv(path: str | Path, history: Sequence[GenerationRecord]) -> None:
    rows = history_rows(history)
    columns = list(rows[0]) if rows else list(_HISTORY_COLUMNS)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(path, buffer.getvalue())


def result_document(result: TunerResult, space: ParameterSpace) -> dict[str, Any]:
    """The tuner result as plain data: named θ, raw weights, totals and the stop reasons."""
    theta = None if result.theta is None else result.theta
    parameters = []
    for row in space.describe():
        entry = dict(row)
        if theta is not None:
            index = cast(int, row["index"])  # describe(): "index" is an int, "factor" a float
            entry["theta"] = float(theta[index])
            entry["raw_weight"] = float(theta[index] * cast(float, row["factor"]))
        parameters.append(entry)
    document: dict[str, Any] = _plain(
        {
            "loss": result.loss,
            # which θ this is and why (the validation gate, or advice still active at the end)
            "published": {
                "reason": result.reason,
                "training_loss": result.training_loss,
                "validation_loss": None if math.isnan(result.validation_loss) else result.validation_loss,
                "validation_demos": list(result.validation_demos),
            },
            "generations": result.generations,
            "evaluations": result.evaluations,
            "failed_plans": result.failed_plans,
            "elapsed_s": result.elapsed,
            "stop": {k: (v if isinstance(v, (int, float, str)) else str(v)) for k, v in result.stop.items()},
            "theta": None if theta is None else dict(zip(result.names, theta.tolist())),
            "cma_mean": dict(zip(result.names, np.asarray(result.mean, dtype=float).tolist())),
            "loss_terms": {k: float(v) for k, v in result.terms.items()},
            "per_demo_loss": {k: float(v) for k, v in sorted(result.per_demo.items())},
            # duration(γ) = clip(intercept + slope · end-effector start→goal distance, low, high)
            "timing": (
                {"model": "fixed (the planner's duration)"}
                if result.durations is None
                else {"model": "learned", **result.durations.to_dict()}
            ),
            "parameters": parameters,
        }
    )
    return document


def _save_png(fig: Any, path: str | Path) -> None:
    """Lay a figure out and write it as a PNG atomically (a reader never sees half a file)."""
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png")
    atomic_write_bytes(path, buffer.getvalue())


def plot_learning_curve(path: str | Path, history: Sequence[GenerationRecord], *, title: str = "") -> None:
    """Best, median and best-so-far loss per plan evaluation, log scale, failures marked."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    if history:
        evals = [r.evaluations for r in history]
        ax.plot(evals, [r.median_loss for r in history], color="0.6", label="median of generation")
        ax.plot(evals, [r.best_loss for r in history], color="tab:blue", label="best of generation")
        if any(math.isfinite(r.mean_loss) for r in history):
            ax.plot(evals, [r.mean_loss for r in history], color="tab:green", label="CMA mean (cold start)")
        ax.plot(evals, [r.best_so_far for r in history], color="tab:red", label="best so far (permanent)")
        failed = [(r.evaluations, r.best_loss) for r in history if r.failed_plans]
        if failed:
            failed_evals, failed_losses = zip(*failed)
            ax.scatter(
                failed_evals, failed_losses, marker="x", color="k", s=18, label="generation with failed plans"
            )
        if all(r.best_loss > 0 and r.median_loss > 0 and not r.mean_loss <= 0 for r in history):
            ax.set_yscale("log")
    ax.set_xlabel("plans evaluated")
    ax.set_ylabel("loss")
    ax.set_title(title or "learning curve")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    _save_png(fig, path)


def write_results(
    directory: str | Path,
    result: TunerResult,
    space: ParameterSpace,
    *,
    fmt: str = "yaml",
    plot: bool = True,
) -> dict[str, Path]:
    """Write ``result.{yaml,json}``, ``history.csv`` and ``learning_curve.png`` into ``directory``."""
    if fmt not in ("yaml", "json"):
        raise LearningError(f"fmt must be 'yaml' or 'json', got {fmt!r}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    document = result_document(result, space)
    paths = {"result": directory / f"result.{fmt}", "history": directory / "history.csv"}
    if fmt == "yaml":
        atomic_write_text(paths["result"], yaml.safe_dump(document, sort_keys=False))
    else:
        atomic_write_text(paths["result"], json.dumps(document, indent=2) + "\n")
    write_history_csv(paths["history"], result.history)
    if plot:
        paths["learning_curve"] = directory / "learning_curve.png"
        plot_learning_curve(paths["learning_curve"], result.history)
    return paths


# ---------------------------------------------------------------------- cross-validation
def split_demos(
    demos: Mapping[str, Demonstration], *, test_fraction: float, rng: np.random.Generator
) -> tuple[dict[str, Demonstration], dict[str, Demonstration]]:
    """Random train / test split of a keyed demo set (at least one demo in each part)."""
    if not 0.0 < test_fraction < 1.0:
        raise LearningError(f"test_fraction must be in (0, 1), got {test_fraction!r}")
    keys = list(demos)
    if len(keys) < 2:
        raise LearningError(f"a train/test split needs at least 2 demos, got {len(keys)}")
    n_test = min(len(keys) - 1, max(1, round(test_fraction * len(keys))))
    order = rng.permutation(len(keys))
    test = {keys[i] for i in order[:n_test]}
    return ({k: demos[k] for k in keys if k not in test}, {k: demos[k] for k in keys if k in test})


def random_policy(
    space: ParameterSpace, rng: np.random.Generator, domain: tuple[float, float] = (0.0, 10.0)
) -> np.ndarray:
    """An initial random policy as the tuner would start from: θ ~ U(domain)."""
    return rng.uniform(domain[0], domain[1], space.dim)


@dataclass(frozen=True)
class CrossValidationRow:
    """Loss of one policy on one demo set.

    Attributes:
        policy: policy name.
        demo_set: demo set name (e.g. ``train``, ``test``).
        total: mean loss over the set's demos.
        terms: mean contribution of each term (sums to ``total``).
        failures: failed plans.
        demos: number of demos in the set.
        timing_free_cm: mean key-point distance in cm between plan and demo along their paths
            (``timing.timing_free_error``) over the set's joint-trajectory demos; NaN: none.
        time_aligned_cm: the same at equal times (``timing.time_aligned_error``) over the timed
            ones: what the robot's motion looks like next to the demo; NaN: none timed.
    """

    policy: str
    demo_set: str
    total: float
    terms: Mapping[str, float]
    failures: int
    demos: int
    timing_free_cm: float = math.nan
    time_aligned_cm: float = math.nan


@dataclass(frozen=True)
class CrossValidationTable:
    """Rows of ``cross_validate``, one per (policy, demo set)."""

    rows: tuple[CrossValidationRow, ...]

    @property
    def term_names(self) -> list[str]:
        names: list[str] = []
        for row in self.rows:
            names.extend(n for n in row.terms if n not in names)
        return names

    def row(self, policy: str, demo_set: str) -> CrossValidationRow:
        for r in self.rows:
            if r.policy == policy and r.demo_set == demo_set:
                return r
        raise LearningError(f"no row for policy {policy!r} on set {demo_set!r}")

    def format(self) -> str:
        """A fixed-width text table: policy, set, total, per-term contributions, failures."""
        terms = self.term_names
        header = ["policy", "set", "total", *terms, "path cm", "timed cm", "failed"]
        lines = [
            [
                r.policy,
                r.demo_set,
                f"{r.total:.4g}",
                *(f"{r.terms.get(t, 0.0):.4g}" for t in terms),
                f"{r.timing_free_cm:.3g}",
                f"{r.time_aligned_cm:.3g}",
                str(r.failures),
            ]
            for r in self.rows
        ]
        widths = [max(len(h), *(len(line[i]) for line in lines)) for i, h in enumerate(header)]
        out = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
        out.append("  ".join("-" * w for w in widths))
        out.extend("  ".join(c.ljust(w) for c, w in zip(line, widths)) for line in lines)
        return "\n".join(out)

    def to_csv(self, path: str | Path) -> None:
        terms = self.term_names
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(
            ["policy", "set", "total", *terms, "failures", "demos", "timing_free_cm", "time_aligned_cm"]
        )
        for r in self.rows:
            writer.writerow(
                [
                    r.policy,
                    r.demo_set,
                    r.total,
                    *(r.terms.get(t, 0.0) for t in terms),
                    r.failures,
                    r.demos,
                    r.timing_free_cm,
                    r.time_aligned_cm,
                ]
            )
        atomic_write_text(path, buffer.getvalue())

    def as_dicts(self) -> list[dict[str, Any]]:
        return [
            _plain(
                {
                    "policy": r.policy,
                    "set": r.demo_set,
                    "total": r.total,
                    "terms": dict(r.terms),
                    "failures": r.failures,
                    "demos": r.demos,
                    "timing_free_cm": None if math.isnan(r.timing_free_cm) else r.timing_free_cm,
                    "time_aligned_cm": None if math.isnan(r.time_aligned_cm) else r.time_aligned_cm,
                }
            )
            for r in self.rows
        ]


def cross_validate(
    policies: Mapping[str, np.ndarray],
    demo_sets: Mapping[str, Mapping[str, Demonstration]],
    *,
    space: ParameterSpace,
    loss: CompositeLoss,
    model: ArmModel,
    evaluator: Evaluator,
    durations: DurationModel | None = None,
) -> CrossValidationTable:
    """Loss of every policy on every demo set, per term (the paper's Fig. 6), and the key-point
    errors in cm, timing-free and time-aligned, of the plans against the joint-trajectory demos.

    ``loss`` is the evaluation loss: it may contain terms a policy was not trained on (e.g. the
    elbow height for a pure-imitation policy) so that their contribution is shown too.
    ``durations``: the duration model the tuner planned with (``None``: the planner's duration).
    """
    rows = []
    names = list(policies)
    for set_name, demos in demo_sets.items():
        model_demos = {k: d.conform(model) for k, d in demos.items()}
        reports, results = evaluate_policies(
            [policies[n] for n in names],
            model_demos,
            space=space,
            loss=loss,
            model=model,
            evaluator=evaluator,
            durations=durations,
        )
        for name, report, plans in zip(names, reports, results):
            free, aligned = _key_point_errors(model, list(model_demos.values()), plans)
            rows.append(
                CrossValidationRow(
                    name,
                    set_name,
                    report.total,
                    dict(report.terms),
                    report.failures,
                    len(demos),
                    timing_free_cm=free,
                    time_aligned_cm=aligned,
                )
            )
    return CrossValidationTable(tuple(rows))


def _key_point_errors(
    model: ArmModel, demos: Sequence[Demonstration], plans: Sequence[PlanResultLike]
) -> tuple[float, float]:
    """Mean timing-free and time-aligned key-point errors in cm over the joint-trajectory demos
    with a plan (NaN where there are none)."""
    free, aligned = [], []
    for demo, plan in zip(demos, plans):
        if not isinstance(demo, JointTrajectoryDemo) or plan.trajectory is None:
            continue
        free.append(100.0 * timing_free_error(model, demo, plan.trajectory))
        if demo.times is not None:
            aligned.append(100.0 * time_aligned_error(model, demo, plan.trajectory, plan.dt))
    return (
        float(np.mean(free)) if free else math.nan,
        float(np.mean(aligned)) if aligned else math.nan,
    )


def plot_cross_validation(path: str | Path, table: CrossValidationTable, *, title: str = "") -> None:
    """Stacked bars of per-term contributions, grouped by demo set, one bar per policy."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    sets = list(dict.fromkeys(r.demo_set for r in table.rows))
    policies = list(dict.fromkeys(r.policy for r in table.rows))
    terms = table.term_names
    fig = Figure(figsize=(max(5.0, 1.2 * len(sets) * len(policies)), 4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    width = 0.8 / max(1, len(policies))
    colors = [f"C{i % 10}" for i in range(len(terms))]
    ticks, labels = [], []
    for s, set_name in enumerate(sets):
        for p, policy in enumerate(policies):
            x = s + (p - (len(policies) - 1) / 2) * width
            row = table.row(policy, set_name)
            bottom = 0.0
            for t, term in enumerate(terms):
                value = row.terms.get(term, 0.0)
                ax.bar(
                    x,
                    value,
                    width * 0.9,
                    bottom=bottom,
                    color=colors[t],
                    label=term if (s == 0 and p == 0) else None,
                )
                bottom += value
            ticks.append(x)
            labels.append(policy)
    ax.set_xticks(ticks)
    ax.set_xticklabels(labels, rotation=45, ha="right", fontsize=8)
    for s, set_name in enumerate(sets):
        ax.text(s, 1.02, set_name, transform=ax.get_xaxis_transform(), ha="center", fontsize=9)
    ax.set_ylabel("mean loss per demo")
    ax.set_title(title or "cross-validation", pad=18)
    ax.legend(fontsize=8)
    _save_png(fig, path)


# ---------------------------------------------------------------------- sensitivity
_CLASS_COLORS = {"determined": "tab:green", "weak": "tab:orange", "free": "tab:red"}


def plot_sensitivity(path: str | Path, report: SensitivityReport, *, title: str = "") -> None:
    """Horizontal bars: relative loss increase of a one-unit change of each entry, log scale.

    One bar per θ entry (coloured by class) and a grey one for the overall scale; the dashed lines
    are the class thresholds; a curvature <= 0 is drawn at the left edge and labelled "<= 0".
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    rows = [*report.entries, report.scale]
    values = [e.one_unit for e in rows]
    positive = [v for v in values if math.isfinite(v) and v > 0]
    floor = min([report.free_threshold / 10.0, *positive]) / 3.0
    fig = Figure(figsize=(8, 1.2 + 0.32 * len(rows)), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    y = np.arange(len(rows))[::-1]
    for yi, entry, value in zip(y, rows, values):
        is_scale = entry is report.scale
        shown = value if math.isfinite(value) and value > 0 else floor
        ax.barh(
            yi,
            shown - floor,
            left=floor,
            color="0.6" if is_scale else _CLASS_COLORS[entry.classification],
            hatch="//" if is_scale else None,
        )
        if not math.isfinite(value) or value <= 0:
            note = "<= 0" if math.isfinite(value) else "failed plans"
        else:
            note = f"{100.0 * value:.2g} %" if value < 0.1 else f"{100.0 * value:.0f} %"
        size = f"‖θ‖ {entry.value:.2f}" if is_scale else f"|θ| {entry.value:.2f}"
        ax.text(
            shown * 1.15,
            yi,
            f"{note}  ({size}, ± {entry.uncertainty:.2g})",
            va="center",
            fontsize=7,
        )
    ax.set_xscale("log")
    ax.set_xlim(floor, max([*positive, report.determined_threshold]) * 30.0)
    ax.set_yticks(y)
    ax.set_yticklabels([e.name for e in rows], fontsize=8)
    for threshold, label in ((report.free_threshold, "free"), (report.determined_threshold, "determined")):
        ax.axvline(threshold, color="k", linestyle="--", linewidth=0.8)
        ax.text(threshold, 1.01, label, transform=ax.get_xaxis_transform(), ha="center", fontsize=7)
    handles = [Patch(color=c, label=k) for k, c in _CLASS_COLORS.items()]
    handles.append(Patch(facecolor="0.6", hatch="//", label="overall scale"))
    ax.legend(handles=handles, loc="lower right", fontsize=7)
    ax.set_xlabel(
        "relative loss increase of a one-unit change "
        f"(½ curvature / loss; 0.1 = 10 %; step h = {report.step:g})"
    )
    scale = "the overall scale is free" if report.scale.classification == "free" else "see the scale's bar"
    ax.set_title(title or f"sensitivity of the loss to each θ entry ({scale})", pad=14)
    ax.grid(True, axis="x", alpha=0.3)
    _save_png(fig, path)


def write_sensitivity(
    output_dir: str | Path,
    report: SensitivityReport,
    *,
    result_file: str | None = "result.yaml",
    plot: bool = True,
) -> dict[str, Path]:
    """Write ``sensitivity.yaml`` and ``sensitivity.png`` into ``output_dir``; add the report as the
    ``sensitivity`` section of ``result_file`` (YAML or JSON by its suffix) when that file exists
    (``write_results`` wrote it).  Returns the paths written, by label."""
    directory = Path(output_dir)
    directory.mkdir(parents=True, exist_ok=True)
    document = _plain(report.to_dict())
    paths = {"sensitivity": directory / "sensitivity.yaml"}
    atomic_write_text(paths["sensitivity"], yaml.safe_dump(document, sort_keys=False, allow_unicode=True))
    if plot:
        paths["sensitivity_plot"] = directory / "sensitivity.png"
        plot_sensitivity(paths["sensitivity_plot"], report)
    if result_file is not None and (directory / result_file).is_file():
        target = directory / result_file
        if target.suffix == ".json":
            merged = json.loads(target.read_text())
            merged["sensitivity"] = document
            atomic_write_text(target, json.dumps(merged, indent=2) + "\n")
        else:
            merged = yaml.safe_load(target.read_text()) or {}
            merged["sensitivity"] = document
            atomic_write_text(target, yaml.safe_dump(merged, sort_keys=False, allow_unicode=True))
        paths["result"] = target
    return paths
