"""Training sessions (ROS-free): demos from bags, the loss, a fresh or resumed tuner, the final report.

Shared by the tuner node (``dlmioc_ros.nodes.tuner``) and the offline bag-replay trainer
(``dlmioc_ros.cli.train``): the nodes add ROS transport, this module the policy of a session.
Demos from bags come from ``msg_adapters.bag_demos.load_bag_demos`` (messages are the adapters' job).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Literal, Mapping

import numpy as np
import yaml

from dlmioc_ros.learning.advice import HALF_LIFE_UNITS
from dlmioc_ros.learning.outliers import DEFAULT_THRESHOLD, OUTLIER_POLICIES, OutlierReport, find_outliers
from dlmioc_ros.learning import (
    CompositeLoss,
    CrossValidationTable,
    Demonstration,
    ElbowHeight,
    Evaluator,
    LearningError,
    PathLength,
    Tuner,
    TunerOptions,
    WeightedTerm,
    atomic_write_text,
    cross_validate,
    imitation_loss,
    plot_cross_validation,
    random_policy,
    sensitivity_report,
    split_demos,
    write_results,
    write_sensitivity,
)
from dlmioc_ros.options import OptionError, OptionSpec, check_all
from dlmioc_ros.planning import ParameterSpace
from dlmioc_ros.robot import ArmModel
from dlmioc_ros.resources import ResourceError, sample_bags_path

__all__ = [
    "TRAINING_OPTIONS",
    "TrainingConfig",
    "build_loss",
    "default_bag_path",
    "format_table",
    "open_tuner",
    "outlier_report",
    "split_for_session",
    "write_current_results",
    "write_report",
]

_log = logging.getLogger(__name__)

TIMING_MODES = ("learned", "fixed")
TRAINING_OPTIONS: tuple[OptionSpec, ...] = (
    OptionSpec("seed", 1, "seed of x0, CMA sampling and the train/test split", 0, 2**31 - 1),
    OptionSpec(
        "domain",
        [0.0, 10.0],
        "search box [low, high] of every θ entry",
        constraints="2 values, low < high",
        length=2,
    ),
    OptionSpec("population", 0, "CMA population λ; 0 = Hansen's default", 0, 10_000),
    OptionSpec(
        "restarts",
        "none",
        "CMA-ES restart strategy",
        choices=("none", "ipop", "bipop"),
        constraints="none, ipop or bipop",
    ),
    OptionSpec("test_fraction", 0.25, "share of bag demos held out for the report", 0.0, 0.9),
    OptionSpec("elbow_weight", 0.0, "weight of the average elbow height objective", 0.0, 1e6),
    OptionSpec("failure_penalty", 100.0, "loss of a failed plan", 1e-6, 1e9),
    OptionSpec(
        "temporary_weight",
        1.0,
        "share of an advice (temporary) demo when it arrives, of all permanent demos together "
        "(1 = as much as all of them)",
        0.0,
        1e6,
        read_only=False,
    ),
    OptionSpec(
        "temporary_half_life",
        3.0,
        "generations or seconds (temporary_half_life_unit) for an advice demo's share to halve",
        0.01,
        1e6,
        read_only=False,
    ),
    OptionSpec(
        "temporary_half_life_unit",
        "generations",
        "what temporary_half_life counts",
        choices=HALF_LIFE_UNITS,
        constraints="generations or seconds",
        read_only=False,
    ),
    OptionSpec(
        "advice_sigma",
        1.0,
        "CMA step size of the search an advice starts at the published θ, × σ0 (domain range / 5)",
        0.01,
        10.0,
    ),
    OptionSpec(
        "validation_share",
        0.25,
        "share of the permanent demos kept out of the CMA objective to validate θ before it is "
        "published (every 4th demo by arrival at 0.25); 0 = publish the lowest training loss",
        0.0,
        0.5,
    ),
    OptionSpec(
        "validation_min_demos",
        16,
        "validation starts once this many permanent demos are in (below, holding demos out costs "
        "more generalization than the gate wins)",
        2,
        100_000,
    ),
    OptionSpec(
        "validation_margin",
        0.01,
        "a new θ is published only if its validation loss is below (1 - margin) x the published one's",
        0.0,
        0.99,
    ),
    OptionSpec(
        "prior_weight",
        0.0,
        "weight of a weak prior toward the default θ (5 per entry) in what CMA minimizes; 0 = none",
        0.0,
        1e6,
    ),
    OptionSpec(
        "advice_max_regression",
        3.0,
        "while advice is active, the published θ's permanent loss stays within this factor of "
        "the pre-advice loss",
        1.0,
        1e6,
    ),
    OptionSpec(
        "timing",
        "learned",
        "motion durations: learned = a duration model fitted to the timed permanent demos "
        "(intercept + slope x end-effector start-goal distance) times every plan, scored and live; "
        "fixed = the planner's duration parameter for every context",
        choices=TIMING_MODES,
        constraints=" or ".join(TIMING_MODES),
    ),
    OptionSpec(
        "outlier_policy",
        "keep",
        "what happens to a demo whose loss under the published θ is an outlier (robust z-score above "
        "outlier_threshold): keep = flag it in tuner/status and result.yaml and warn; drop = also remove it",
        choices=OUTLIER_POLICIES,
        constraints=" or ".join(OUTLIER_POLICIES),
    ),
    OptionSpec(
        "outlier_threshold",
        DEFAULT_THRESHOLD,
        "robust z-score (median / MAD of the per-demo losses) above which a demo is an outlier",
        0.1,
        1e6,
    ),
)
"""The session settings a user sets (tuner node parameters, ``train_from_bags`` flags): declared
here once; ``TrainingConfig`` takes its defaults from them and validates with them."""


def _default(name: str) -> Any:
    value = next(spec.default for spec in TRAINING_OPTIONS if spec.name == name)
    return tuple(value) if isinstance(value, list) else value


@dataclass(frozen=True, kw_only=True)
class TrainingConfig:
    """What a training session does, validated.

    Attributes:
        domain: search box of every θ entry (paper: (0, 10)).
        population: CMA population λ; 0 = Hansen's default.
        restarts: ``none``, ``ipop`` or ``bipop``.
        seed: seed of the session's ``np.random.Generator`` (x0, CMA sampling, train/test split).
        test_fraction: share of the demos held out for the cross-validation report (0 = none).
        key_point_weight, sketch_weight, final_weight, grasp_weight: imitation term weights.
        elbow_weight: weight of the average-elbow-height objective (paper V-C); 0 = off.
        path_length_weight: weight of the end-effector path-length objective; 0 = off.
        failure_penalty: loss of a failed plan (finite).
        temporary_weight: share of an advice demo when it arrives (of all permanent demos together).
        temporary_half_life: generations or seconds (``temporary_half_life_unit``) for it to halve.
        temporary_half_life_unit: ``"generations"`` or ``"seconds"``.
        advice_sigma: step size of the search an advice starts, × σ0.
        advice_max_regression: the published θ's permanent-loss limit under advice, × the pre-advice loss.
        validation_share, validation_min_demos, validation_margin: the validation gate
            (``TunerOptions``).
        prior_weight: the weak prior toward the default θ (``TunerOptions.prior_weight``).
        outlier_policy, outlier_threshold: outlier demos (``learning.outliers``).
        timing: ``learned`` or ``fixed`` motion durations (``TunerOptions.timing``).
    """

    domain: tuple[float, float] = _default("domain")
    population: int = _default("population")
    restarts: Literal["none", "ipop", "bipop"] = _default("restarts")
    seed: int = _default("seed")
    test_fraction: float = _default("test_fraction")
    key_point_weight: float = 1.0
    sketch_weight: float = 1.0
    final_weight: float = 1.0
    grasp_weight: float = 1.0
    elbow_weight: float = _default("elbow_weight")
    path_length_weight: float = 0.0
    failure_penalty: float = _default("failure_penalty")
    temporary_weight: float = _default("temporary_weight")
    temporary_half_life: float = _default("temporary_half_life")
    temporary_half_life_unit: str = _default("temporary_half_life_unit")
    advice_sigma: float = _default("advice_sigma")
    advice_max_regression: float = _default("advice_max_regression")
    validation_share: float = _default("validation_share")
    validation_min_demos: int = _default("validation_min_demos")
    validation_margin: float = _default("validation_margin")
    prior_weight: float = _default("prior_weight")
    outlier_policy: str = _default("outlier_policy")
    outlier_threshold: float = _default("outlier_threshold")
    timing: str = _default("timing")

    def __post_init__(self) -> None:
        try:
            check_all(TRAINING_OPTIONS, {f.name: getattr(self, f.name) for f in fields(self)})
        except OptionError as err:
            raise LearningError(f"TrainingConfig.{err}") from err
        low, high = (float(v) for v in self.domain)
        if not low < high:
            raise LearningError(f"TrainingConfig.domain must have low < high, got {self.domain!r}")
        if self.population != 0 and self.population < 2:
            raise LearningError(
                f"TrainingConfig.population must be 0 (default) or >= 2, got {self.population!r}"
            )
        for name in (
            "key_point_weight",
            "sketch_weight",
            "final_weight",
            "grasp_weight",
            "path_length_weight",
        ):
            value = float(getattr(self, name))
            if not (math.isfinite(value) and value >= 0):
                raise LearningError(f"TrainingConfig.{name} must be finite and >= 0, got {value!r}")

    def tuner_options(self) -> TunerOptions:
        return TunerOptions(
            domain=self.domain,
            population_size=self.population or None,
            restarts=self.restarts,
            advice_sigma=self.advice_sigma,
            advice_max_regression=self.advice_max_regression,
            validation_share=self.validation_share,
            validation_min_demos=self.validation_min_demos,
            validation_margin=self.validation_margin,
            prior_weight=self.prior_weight,
            timing="fixed" if self.timing == "fixed" else "learned",
        )


def default_bag_path() -> Path:
    """The bundled sample demonstrations (``bags/sample``: the source tree's, else the installed
    ``share/dlmioc_ros/bags/sample``; ``dlmioc_ros.resources``)."""
    try:
        return sample_bags_path()
    except ResourceError as err:
        raise LearningError(f"{err}; pass bag paths explicitly") from err


def build_loss(config: TrainingConfig, model: ArmModel) -> CompositeLoss:
    """Imitation terms for every demo kind plus the configured extra objectives."""
    extra = []
    if config.elbow_weight > 0:
        elbow = next((k for k in model.key_point_names if "elbow" in k), model.key_point_names[0])
        extra.append(WeightedTerm(ElbowHeight(key_point=elbow), config.elbow_weight))
    if config.path_length_weight > 0:
        extra.append(WeightedTerm(PathLength(), config.path_length_weight))
    return imitation_loss(
        key_points=config.key_point_weight,
        sketch=config.sketch_weight,
        final_configuration=config.final_weight,
        grasp_point=config.grasp_weight,
        failure_penalty=config.failure_penalty,
        extra=extra,
    )


def open_tuner(
    config: TrainingConfig,
    *,
    model: ArmModel,
    space: ParameterSpace,
    evaluator: Evaluator,
    demos: Mapping[str, Demonstration],
    checkpoint: Path | None,
    log: Callable[[str], None] = _log.info,
) -> Tuner:
    """Resume from ``checkpoint`` if it exists (adding demos it does not know), else start fresh."""
    if checkpoint is not None and checkpoint.is_file():
        tuner = Tuner.resume(checkpoint, model=model, evaluator=evaluator)
        if tuple(tuner.space.names) != tuple(space.names):
            raise LearningError(
                f"checkpoint {checkpoint} searches {list(tuner.space.names)}, not {list(space.names)}"
            )
        added = [key for key in demos if key not in tuner.demos]
        for key in added:
            tuner.add_demo(demos[key], key=key)
        log(
            f"resumed {checkpoint} at generation {tuner.generation} with {len(tuner.demos)} demos "
            f"({len(added)} new)"
        )
        return tuner
    rng = np.random.default_rng(config.seed)
    tuner = Tuner(
        space,
        build_loss(config, model),
        evaluator,
        model=model,
        rng=rng,
        options=config.tuner_options(),
        demos=dict(demos),
        checkpoint=checkpoint,
    )
    log(f"new tuner: d = {space.dim}, λ = {tuner.es.popsize}, {len(tuner.demos)} demos")
    return tuner


def outlier_report(tuner: Tuner, threshold: float) -> OutlierReport:
    """The outliers among the permanent demos under the published θ (``Tuner.best.per_demo``)."""
    best = tuner.best
    per_demo = {} if best is None else dict(getattr(best, "per_demo", {}) or {})
    losses = {k: v for k, v in per_demo.items() if k in tuner.demos and k not in tuner.temporary_demos}
    return find_outliers(losses, threshold=threshold)


def _write_outliers(tuner: Tuner, config: TrainingConfig, output_dir: Path) -> None:
    """The outliers under the published θ (``learning.outliers``), flagged in result.yaml."""
    result_yaml = output_dir / "result.yaml"
    if result_yaml.is_file():
        document = yaml.safe_load(result_yaml.read_text()) or {}
        document["outliers"] = {
            "policy": config.outlier_policy,
            **outlier_report(tuner, config.outlier_threshold).to_dict(),
        }
        atomic_write_text(result_yaml, yaml.safe_dump(document, sort_keys=False, allow_unicode=True))


def write_current_results(tuner: Tuner, *, config: TrainingConfig, output_dir: Path) -> dict[str, Path]:
    """What needs no planning (cheap enough for every few generations of a live tuner): result.yaml
    with its outliers, history.csv and learning_curve.png."""
    paths = write_results(output_dir, tuner.result(), tuner.space)
    _write_outliers(tuner, config, output_dir)
    return paths


def write_report(
    tuner: Tuner,
    *,
    config: TrainingConfig,
    test_demos: Mapping[str, Demonstration],
    evaluator: Evaluator,
    output_dir: Path,
    sensitivity: bool = True,
) -> tuple[dict[str, Path], CrossValidationTable | None]:
    """Results (YAML, CSV, learning curve) and the held-out table of learned vs random policy."""
    result = tuner.result()
    paths = write_results(output_dir, result, tuner.space)
    if sensitivity and result.theta is not None:
        # over every permanent demo, training and validation: the demos result.yaml's loss is over
        permanent = {k: d for k, d in tuner.demos.items() if k not in tuner.temporary_demos}
        report = sensitivity_report(
            result.theta,
            permanent,
            space=tuner.space,
            loss=tuner.loss,
            model=tuner.model,
            evaluator=evaluator,
            generation=tuner.generation,
            durations=tuner.durations,
        )
        paths.update(write_sensitivity(output_dir, report))
    _write_outliers(tuner, config, output_dir)
    table = None
    if result.theta is not None and test_demos:
        initial = random_policy(tuner.space, np.random.default_rng(config.seed), config.domain)
        eval_loss = build_loss(config, tuner.model)
        table = cross_validate(
            {"learned": result.theta, "initial random": initial},
            # the permanent demos: advice still fading at the end is not what θ was judged on
            {
                "train": {k: d for k, d in tuner.demos.items() if k not in tuner.temporary_demos},
                "test": test_demos,
            },
            space=tuner.space,
            loss=eval_loss,
            model=tuner.model,
            evaluator=evaluator,
            durations=tuner.durations,
        )
        text = format_table(table)
        atomic_write_text(output_dir / "cross_validation.md", text + "\n")
        table.to_csv(output_dir / "cross_validation.csv")  # full precision, for scripts
        plot_cross_validation(
            output_dir / "cross_validation.png", table, title="loss per policy and demo set"
        )
        paths["cross_validation"] = output_dir / "cross_validation.md"
        paths["cross_validation_csv"] = output_dir / "cross_validation.csv"
        paths["cross_validation_plot"] = output_dir / "cross_validation.png"
    return paths, table


def split_for_session(
    config: TrainingConfig, demos: Mapping[str, Demonstration]
) -> tuple[dict[str, Demonstration], dict[str, Demonstration]]:
    """Train / held-out demos (no held-out set when the fraction is 0 or there are < 3 demos)."""
    if config.test_fraction == 0 or len(demos) < 3:
        return dict(demos), {}
    return split_demos(demos, test_fraction=config.test_fraction, rng=np.random.default_rng(config.seed + 1))


def format_table(table: CrossValidationTable) -> str:
    """Markdown: mean loss per demo of each policy on each set, with per-term contributions."""
    terms = table.term_names
    lines = [
        "| policy | demo set | demos | mean loss | "
        + " | ".join(terms)
        + " | key points, cm (path) | key points, cm (timed) | failed plans |",
        "|---|---|---|---|" + "---|" * len(terms) + "---|---|---|",
    ]
    for row in table.rows:
        cells = " | ".join(f"{row.terms.get(t, 0.0):.4g}" for t in terms)
        lines.append(
            f"| {row.policy} | {row.demo_set} | {row.demos} | {row.total:.4g} | {cells} | "
            f"{row.timing_free_cm:.3g} | {row.time_aligned_cm:.3g} | {row.failures} |"
        )
    return "\n".join(lines)
