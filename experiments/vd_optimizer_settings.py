"""V-D of the paper: effects of the optimizer settings (search-domain size, BIPOP restarts).

    python -m experiments.vd_optimizer_settings               # V-A "level" task, domains 1/5/10,
                                                              # 4 seeds each + BIPOP
    python -m experiments.vd_optimizer_settings --quick       # 2 domains × 2 seeds, tiny task
    python -m experiments.vd_optimizer_settings --task level sketch-I   # two motion problems in one run
    python -m experiments.vd_optimizer_settings --task forearm --seeds 6 --out /tmp/vd

Setup (paper, Sec. V-D):

* Tasks (``--task``, one or several; each is run and tested on its own):
  - a V-A style (``va_motion_shaping``: scripted teacher, noisy full joint demos, free-space
    reaches from palm-level starts, 11 exposed weights, key-point imitation loss), by default
    ``level``;
  - ``sketch-I`` / ``sketch-II``: a V-B sketch task (``vbc_sketches_elbow``: the type I or type II
    teacher's end-effector sketches around a cylinder, 1 cm noise, 11 exposed weights with the
    cylinder metric, ``SketchImitation`` loss, failed plans 1.0), its planner, space, teacher and
    demos built by that script's own functions.
  Each with 4 training and 4 held-out demos.  The demos are fixed by ``--seed``; only the
  optimizer's seed varies between runs (independent seeds per setting; ``--common-seeds`` gives
  every setting the same draws, which are then equal up to the domain's scale).  Every task gets
  the same optimizer seeds, so adding a task does not change another task's numbers.
* Domains [0, 1], [0, 5], [0, 10]: x0 ~ U(domain), σ0 = range / 5, identity covariance, Hansen's
  λ, anchored warm starts (``TunerOptions``); 4 optimizer seeds per domain.  Beside them BIPOP
  restarts on [0, 10].  Every run has the same budget of plans (60 generations of Hansen's λ plus
  the anchor plans).
* CMA's own stop: ``tolfunrel`` (the loss range of a generation below ``tolfunrel`` × the drop of
  the median loss since the first generation; 0.05).  It is scale-free — the same for every
  domain.  A plain run ends there (or at the budget); a BIPOP run restarts there and goes on
  until the budget is spent.
* Convergence: plans until the best training loss first comes within 10 % of the best final
  training loss over all runs (``--threshold``); a run that never does is censored at its total
  plans (counted in the table).  Also: plans at CMA's first stop, final training loss (the
  tuner's best: the CMA mean with the lowest cold-start loss), held-out loss of that θ (cold
  plans) and the RMS distance between the learned θ and the teacher's θ*, both normalized so that
  the joint-velocity weights average 5 (the plan is nearly invariant to a common scale of θ, see
  ``va_motion_shaping``).
* Test of "no significant effect of the domain size": Kruskal–Wallis over the three domains and
  Welch's t-test for each pair, for plans to convergence, final training loss, held-out loss and
  θ̃ error; Welch's t-test for BIPOP vs plain CMA on [0, 10].  With 4 runs per group these tests
  only detect large effects, and the pairwise tests are not corrected for multiple comparisons.
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
from scipy import stats

from dlmioc_ros.learning import PlannerSpec, Tuner, TunerOptions, evaluate_policies, imitation_loss
from dlmioc_ros.planning import ParameterSpace
from experiments import va_motion_shaping as va
from experiments import vbc_sketches_elbow as vbc
from experiments import common

DEFAULT_OUT = Path("results/experiments/vd")
SEED_HELP = "task seed (contexts and demo noise)"
PNG_NAME = "vd_optimizer_settings.png"
TABLE_MD = "vd_table.md"
TABLE_CSV = "vd_table.csv"
RUNS_CSV = "vd_runs.csv"
TESTS_CSV = "vd_tests.csv"
CURVES_CSV = "vd_curves.csv"
# V-B sketch tasks: task name -> teacher type of ``vbc_sketches_elbow``
SKETCH_TASKS = {"sketch-I": "I", "sketch-II": "II"}
TASK_NAMES = tuple(va.STYLE_NAMES) + tuple(SKETCH_TASKS)


@dataclass(frozen=True)
class VDConfig:
    tasks: tuple[str, ...] = common.flag(
        ("level",),
        f"motion problems, each run on its own, of {', '.join(TASK_NAMES)} (V-A styles, V-B sketch types)",
        names=("--task", "--tasks"),
    )
    domains: tuple[float, ...] = common.flag((1.0, 5.0, 10.0), "upper bounds b of the domains [0, b]")
    seeds: int = common.flag(4, "optimizer seeds per domain (and for BIPOP)")
    bipop: bool = common.flag(True, "also BIPOP restarts on [0, bipop_domain], seeds times")
    bipop_domain: float = 10.0
    train: int = common.flag(4, "training demos per task")
    test: int = common.flag(4, "held-out demos per task")
    horizon: int = common.flag(16, "planner T")
    noise: float = 0.015
    """RMS key-point displacement of the V-A demo noise in metres."""
    generations: int = common.flag(
        60, "budget: this many generations of Hansen's λ (plus anchor plans) per run, in plans"
    )
    tolfunrel: float = common.flag(0.05, "CMA stop criterion")
    threshold: float = common.flag(1.1, "convergence = within this × the best final training loss")
    common_seeds: bool = common.flag(
        False, "ablation: the same optimizer seeds in every setting (paired runs) instead of independent ones"
    )
    workers: int = common.flag(2, "planner processes, 0 = serial")

    def __post_init__(self) -> None:
        unknown = [t for t in self.tasks if t not in TASK_NAMES]
        if not self.tasks or unknown or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"need distinct known tasks, got {list(self.tasks)}; known: {list(TASK_NAMES)}")
        if self.seeds < 1 or not self.domains or any(b <= 0 for b in self.domains):
            raise ValueError("need seeds >= 1 and positive domain bounds")
        if self.threshold < 1:
            raise ValueError(f"threshold must be >= 1, got {self.threshold}")


QUICK = VDConfig(domains=(1.0, 10.0), seeds=2, train=3, test=2, horizon=10, generations=5)


@dataclass(frozen=True)
class Run:
    setting: str
    domain: float
    restarts: str
    seed: int
    final_loss: float
    test_loss: float
    theta_error: float
    evaluations: int
    first_stop: int | None
    """Plans at CMA's first stop (None: it never stopped within the budget)."""
    restarts_done: int
    stop: str
    curve: tuple[tuple[int, float], ...]
    """(plans, best training loss so far) per generation."""
    seconds: float

    def evaluations_to(self, target: float) -> int | None:
        return next((e for e, loss in self.curve if loss <= target), None)


@dataclass(frozen=True)
class VDResult:
    config: VDConfig
    seed: int
    runs: tuple[Run, ...]
    oracle_train: float
    oracle_test: float
    budget: int
    elapsed: float
    task: str = "level"
    description: str = ""
    dim: int = len(va.EXPOSED)

    @property
    def target(self) -> float:
        return self.config.threshold * min(r.final_loss for r in self.runs)

    def settings(self) -> list[str]:
        return list(dict.fromkeys(r.setting for r in self.runs))

    def group(self, setting: str) -> list[Run]:
        return [r for r in self.runs if r.setting == setting]

    def to_convergence(self, run: Run) -> int:
        """Plans to the target, censored at the run's total."""
        hit = run.evaluations_to(self.target)
        return run.evaluations if hit is None else hit


def setting_name(domain: float, restarts: str) -> str:
    label = f"[0, {domain:g}]"
    return label if restarts == "none" else f"{label} {restarts.upper()}"


@dataclass(frozen=True)
class Task:
    """One motion problem: its planner, θ space, loss, the teacher's θ* and the demos."""

    name: str
    description: str
    spec: PlannerSpec
    space: ParameterSpace
    loss: object
    theta_star: np.ndarray
    train: dict
    test: dict


def task_planner(name: str, config: VDConfig) -> tuple[PlannerSpec, ParameterSpace, object, str]:
    """(planner spec, θ space, loss, description) of a task, before any demos."""
    if name in SKETCH_TASKS:
        spec = vbc.planner_spec(config.horizon)
        space = vbc.make_space(spec.build_model())
        loss = vbc.training_loss(vbc.VBCConfig(horizon=config.horizon), with_elbow=False)
        description = f"V-B type {SKETCH_TASKS[name]} sketches around a cylinder (sketch distance, m)"
        return spec, space, loss, description
    spec = PlannerSpec.bundled_lwr(va.planner_options(config.horizon))
    return (
        spec,
        va.make_space(spec.build_model()),
        imitation_loss(),
        f"V-A '{name}' noisy joint demos (key-point loss, m²)",
    )


def make_task(name: str, config: VDConfig, seed: int, evaluator) -> Task:
    """The task's demos (fixed by ``seed``), planned through ``evaluator`` (built from
    ``task_planner``'s spec)."""
    spec, space, loss, description = task_planner(name, config)
    model = spec.build_model()
    if name in SKETCH_TASKS:
        kind = SKETCH_TASKS[name]
        vbc_config = vbc.VBCConfig(horizon=config.horizon, workers=config.workers)
        demos, _ = vbc.make_demos(
            kind,
            config.train + config.test,
            np.random.default_rng([seed, 20, list(SKETCH_TASKS).index(name)]),
            space=space,
            model=model,
            optimizer=spec.build_optimizer(),
            evaluator=evaluator,
            config=vbc_config,
        )
        keys = list(demos)  # contexts are drawn at random, so the first ones are as good a split as any
        return Task(
            name,
            description,
            spec,
            space,
            loss,
            vbc.teacher_theta(space, kind),
            {k: demos[k] for k in keys[: config.train]},
            {k: demos[k] for k in keys[config.train :]},
        )
    va_config = va.VAConfig(
        styles=(name,),
        train=config.train,
        test=config.test,
        horizon=config.horizon,
        noise=config.noise,
        workers=config.workers,
    )
    _, data = va.make_task_data(va_config, model, space, evaluator, seed)
    style = data[name]
    return Task(name, description, spec, space, loss, style.theta_star, style.train, style.test)


def run(config: VDConfig, seed: int) -> tuple[VDResult, ...]:
    """Every task of ``config.tasks``, one after another."""
    return tuple(run_task(name, config, seed) for name in config.tasks)


def run_task(name: str, config: VDConfig, seed: int) -> VDResult:
    started = time.perf_counter()
    spec, _, _, _ = task_planner(name, config)
    model = spec.build_model()
    evaluator = common.make_evaluator(spec, config.workers)
    settings = [(b, "none") for b in config.domains] + (
        [(config.bipop_domain, "bipop")] if config.bipop else []
    )
    runs = []
    try:
        task = make_task(name, config, seed, evaluator)
        space, loss = task.space, task.loss
        (oracle_train,), _ = evaluate_policies(
            [task.theta_star], task.train, space=space, loss=loss, model=model, evaluator=evaluator
        )
        (oracle_test,), _ = evaluate_policies(
            [task.theta_star], task.test, space=space, loss=loss, model=model, evaluator=evaluator
        )
        star, _ = common.normalize_theta(task.theta_star, space.names, va.JOINT_VELOCITY)
        popsize = 4 + int(3 * math.log(space.dim))
        budget = config.generations * (popsize + 1) * config.train
        for (domain, restarts), k in itertools.product(settings, range(config.seeds)):
            t0 = time.perf_counter()
            options = TunerOptions(
                domain=(0.0, domain), restarts=restarts, cma_options={"tolfunrel": config.tolfunrel}
            )
            # Independent runs per setting; with common_seeds every setting gets the same draws
            # (x0 and CMA samples identical up to the domain's scale).  The same seeds for every task.
            rng = np.random.default_rng(
                [seed, 10, k] if config.common_seeds else [seed, 10, settings.index((domain, restarts)), k]
            )
            tuner = Tuner(space, loss, evaluator, model=model, rng=rng, options=options, demos=task.train)
            result = tuner.run(max_evaluations=budget)
            (test,), _ = evaluate_policies(
                [result.theta], task.test, space=space, loss=loss, model=model, evaluator=evaluator
            )
            learned, _ = common.normalize_theta(result.theta, space.names, va.JOINT_VELOCITY)
            # plans when the first CMA run stopped: its last generation (before a restart, or at the end)
            first_run = [r.evaluations for r in result.history if r.restart == 0]
            restarted = any(r.restart > 0 for r in result.history)
            stopped = restarted or any(key.startswith("cma_") for key in result.stop)
            first_stop = first_run[-1] if stopped and first_run else None
            runs.append(
                Run(
                    setting=setting_name(domain, restarts),
                    domain=domain,
                    restarts=restarts,
                    seed=k,
                    final_loss=result.loss,
                    test_loss=test.total,
                    theta_error=float(np.sqrt(np.mean((learned - star) ** 2))),
                    evaluations=result.evaluations,
                    first_stop=first_stop,
                    restarts_done=result.history[-1].restart if result.history else 0,
                    stop=",".join(sorted(result.stop)),
                    curve=tuple((r.evaluations, r.best_so_far) for r in result.history),
                    seconds=time.perf_counter() - t0,
                )
            )
    finally:
        evaluator.close()
    return VDResult(
        config=config,
        seed=seed,
        runs=tuple(runs),
        oracle_train=oracle_train.total,
        oracle_test=oracle_test.total,
        budget=budget,
        elapsed=time.perf_counter() - started,
        task=name,
        description=task.description,
        dim=space.dim,
    )


# ----------------------------------------------------------------------------- statistics
def _identical(groups: list[list[float]]) -> bool:
    values = [v for g in groups for v in g]
    return bool(values) and max(values) - min(values) <= 1e-12 * max(1.0, abs(values[0]))


def _kruskal(groups: list[list[float]]) -> tuple[float, float]:
    """Kruskal–Wallis H and p; (nan, 1) when every value is the same (no evidence of a difference)."""
    if _identical(groups):
        return math.nan, 1.0
    h, p = stats.kruskal(*groups)
    return float(h), float(p)


def _welch(a: list[float], b: list[float]) -> tuple[float, float]:
    """Welch's t and two-sided p; (nan, 1) for identical samples, (nan, nan) with < 2 values."""
    if len(a) < 2 or len(b) < 2:
        return math.nan, math.nan
    if _identical([a, b]):
        return math.nan, 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t, p = stats.ttest_ind(a, b, equal_var=False)
    return float(t), float(p)


METRICS = {
    "plans to convergence": "convergence",
    "final training loss": "final",
    "held-out loss": "test",
    "θ̃ error": "theta",
}


def metric_values(result: VDResult, setting: str, metric: str) -> list[float]:
    runs = result.group(setting)
    if metric == "convergence":
        return [float(result.to_convergence(r)) for r in runs]
    if metric == "final":
        return [r.final_loss for r in runs]
    if metric == "theta":
        return [r.theta_error for r in runs]
    return [r.test_loss for r in runs]


def tests(result: VDResult) -> list[dict[str, object]]:
    """Kruskal–Wallis over the plain domains and Welch's t-tests (pairs, BIPOP vs plain), for one task."""
    plain = [setting_name(b, "none") for b in result.config.domains]
    rows = []

    def add(metric: str, test: str, groups: str, statistic: float, p: float) -> None:
        rows.append(
            {
                "task": result.task,
                "metric": metric,
                "test": test,
                "groups": groups,
                "statistic": statistic,
                "p": p,
            }
        )

    for label, metric in METRICS.items():
        if len(plain) >= 2:
            h, p = _kruskal([metric_values(result, s, metric) for s in plain])
            add(label, "Kruskal–Wallis", " / ".join(plain), h, p)
        for a, b in itertools.combinations(plain, 2):
            t, p = _welch(metric_values(result, a, metric), metric_values(result, b, metric))
            add(label, "Welch t", f"{a} vs {b}", t, p)
        if result.config.bipop:
            a, b = (
                setting_name(result.config.bipop_domain, "none"),
                setting_name(result.config.bipop_domain, "bipop"),
            )
            if a in result.settings():
                t, p = _welch(metric_values(result, a, metric), metric_values(result, b, metric))
                add(label, "Welch t", f"{a} vs {b}", t, p)
    return rows


# ----------------------------------------------------------------------------- reporting
def summary_rows(result: VDResult) -> list[dict[str, object]]:
    """One row per setting of one task."""
    rows = []
    for setting in result.settings():
        runs = result.group(setting)
        conv = metric_values(result, setting, "convergence")
        stops = [r.first_stop for r in runs if r.first_stop is not None]
        rows.append(
            {
                "task": result.task,
                "setting": setting,
                "runs": len(runs),
                "reached": sum(r.evaluations_to(result.target) is not None for r in runs),
                "convergence_mean": float(np.mean(conv)),
                "convergence_std": float(np.std(conv)),
                "first_stop_mean": float(np.mean(stops)) if stops else math.nan,
                "first_stop_std": float(np.std(stops)) if stops else math.nan,
                "stopped": len(stops),
                "final_mean": float(np.mean([r.final_loss for r in runs])),
                "final_std": float(np.std([r.final_loss for r in runs])),
                "test_mean": float(np.mean([r.test_loss for r in runs])),
                "test_std": float(np.std([r.test_loss for r in runs])),
                "theta_error_mean": float(np.mean([r.theta_error for r in runs])),
                "restarts_mean": float(np.mean([r.restarts_done for r in runs])),
                "seconds_mean": float(np.mean([r.seconds for r in runs])),
                "oracle_train": result.oracle_train,
                "oracle_test": result.oracle_test,
                "target": result.target,
            }
        )
    return rows


def _as_results(results: VDResult | Sequence[VDResult]) -> tuple[VDResult, ...]:
    return (results,) if isinstance(results, VDResult) else tuple(results)


def format_tables(results: VDResult | Sequence[VDResult]) -> str:
    results = _as_results(results)
    cfg = results[0].config
    lines = [
        f"V-D — optimizer settings on {len(results)} task(s) "
        f"({cfg.train} training + {cfg.test} held-out demos each, T = {cfg.horizon}), "
        f"{cfg.seeds} optimizer seeds per setting, CMA stop tolfunrel = {cfg.tolfunrel:g}, "
        f"task seed {results[0].seed}",
        "",
    ]
    for r in results:
        lines.append(
            f"- {r.task}: {r.description}, d = {r.dim}, budget {r.budget} plans per run; "
            f"the teacher's θ* has {common.fmt(r.oracle_train, 4)} on the training demos, "
            f"{common.fmt(r.oracle_test, 4)} held out; convergence "
            f"target {common.fmt(r.target, 4)}; {r.elapsed:.0f} s wall"
        )
    lines += [
        "",
        f"Convergence = plans until the best training loss ≤ {cfg.threshold:g} × the best final loss of "
        "all runs of the task (the target above); "
        "runs that never get there count with their total plans. Mean ± std over seeds; "
        "θ̃ error = RMS distance of the learned θ from θ*, both normalized to a joint-velocity mean of 5.",
        "",
    ]
    header = [
        "task",
        "setting",
        "plans to convergence",
        "reached",
        "plans at CMA stop",
        "final training loss",
        "held-out loss",
        "θ̃ error",
        "restarts",
        "s / run",
    ]
    rows = [
        [
            r["task"],
            r["setting"],
            f"{common.fmt(r['convergence_mean'])} ± {common.fmt(r['convergence_std'])}",
            f"{r['reached']}/{r['runs']}",
            (
                f"{common.fmt(r['first_stop_mean'])} ± {common.fmt(r['first_stop_std'])} "
                f"({r['stopped']}/{r['runs']})"
                if r["stopped"]
                else f"never (0/{r['runs']})"
            ),
            f"{common.fmt(r['final_mean'], 4)} ± {common.fmt(r['final_std'], 2)}",
            f"{common.fmt(r['test_mean'], 4)} ± {common.fmt(r['test_std'], 2)}",
            r["theta_error_mean"],
            r["restarts_mean"],
            r["seconds_mean"],
        ]
        for result in results
        for r in summary_rows(result)
    ]
    lines += [
        common.markdown_table(header, rows, align="ll" + "r" * (len(header) - 2)),
        "",
        "Significance tests per task (p < 0.05 would indicate an effect):",
        "",
    ]
    rows = [
        [t["task"], t["metric"], t["test"], t["groups"], t["statistic"], t["p"]]
        for result in results
        for t in tests(result)
    ]
    lines += [
        common.markdown_table(["task", "metric", "test", "groups", "statistic", "p"], rows, align="llllrr"),
        "",
    ]
    lines += [f"run {sum(r.elapsed for r in results):.0f} s wall"]
    return "\n".join(lines) + "\n"


def run_rows(result: VDResult) -> list[dict[str, object]]:
    return [
        {
            "task": result.task,
            "setting": r.setting,
            "domain": r.domain,
            "restarts": r.restarts,
            "seed": r.seed,
            "final_loss": r.final_loss,
            "test_loss": r.test_loss,
            "theta_error": r.theta_error,
            "plans_to_convergence": result.to_convergence(r),
            "reached": r.evaluations_to(result.target) is not None,
            "plans_at_first_stop": "" if r.first_stop is None else r.first_stop,
            "plans": r.evaluations,
            "restarts_done": r.restarts_done,
            "stop": r.stop,
            "seconds": r.seconds,
        }
        for r in result.runs
    ]


def plot(path: Path, results: VDResult | Sequence[VDResult]) -> None:
    """Fig. 7 layout, one row of panels per task: plans to convergence and final loss per setting
    (mean ± std), plus every run's learning curve."""
    results = _as_results(results)
    fig = common.new_figure((13, 4.6 * len(results)))
    axes = fig.subplots(len(results), 2, squeeze=False)
    for (ax_bar, ax_curve), result in zip(axes, results):
        rows = summary_rows(result)
        x = np.arange(len(rows))
        ax_loss = ax_bar.twinx()
        for ax, offset, key, color, label in (
            (ax_bar, -0.2, "convergence", "tab:green", "plans to convergence"),
            (ax_loss, 0.2, "final", "tab:blue", "final training loss"),
        ):
            means, stds = [r[f"{key}_mean"] for r in rows], [r[f"{key}_std"] for r in rows]
            ax.bar(x + offset, means, 0.4, yerr=stds, color=color, capsize=3, label=label)
        ax_bar.set_ylabel("plans (function evaluations)", color="tab:green")
        ax_bar.set_xticks(x)
        ax_bar.set_xticklabels([r["setting"] for r in rows])
        ax_loss.axhline(
            result.oracle_train, color="tab:blue", ls="--", lw=0.8, label="teacher θ* (noise floor)"
        )
        ax_loss.set_ylabel("final training loss", color="tab:blue")
        ax_loss.set_ylim(0, 1.6 * max(r["final_mean"] + r["final_std"] for r in rows))
        handles = ax_bar.get_legend_handles_labels()[0] + ax_loss.get_legend_handles_labels()[0]
        ax_bar.legend(handles, [h.get_label() for h in handles], fontsize=8, loc="upper left")
        ax_bar.set_title(f"{result.task}: mean ± std over {result.config.seeds} seeds")
        for k, setting in enumerate(result.settings()):
            for i, r in enumerate(result.group(setting)):
                ax_curve.plot(
                    *zip(*r.curve), color=f"C{k}", lw=1, alpha=0.8, label=setting if i == 0 else None
                )
        ax_curve.axhline(
            result.target, color="k", lw=0.6, ls=":", label=f"{result.config.threshold:g} × best final"
        )
        ax_curve.axhline(result.oracle_train, color="k", lw=0.6, ls="--", label="teacher θ*")
        ax_curve.set(yscale="log", xlabel="plans evaluated", ylabel="best training loss so far")
        ax_curve.legend(fontsize=8)
        ax_curve.set_title(f"{result.task}: learning curves (every run)")
    common.save_figure(fig, path, dpi=100)


def write_outputs(results: VDResult | Sequence[VDResult], out: Path) -> dict[str, Path]:
    results = _as_results(results)
    curves = [
        {"task": result.task, "setting": r.setting, "seed": r.seed, "plans": e, "best_so_far": v}
        for result in results
        for r in result.runs
        for e, v in r.curve
    ]
    return common.write_files(
        out,
        {
            "table_md": (TABLE_MD, format_tables(results)),
            "table_csv": (TABLE_CSV, [row for result in results for row in summary_rows(result)]),
            "runs_csv": (RUNS_CSV, [row for result in results for row in run_rows(result)]),
            "tests_csv": (TESTS_CSV, [row for result in results for row in tests(result)]),
            "curves_csv": (CURVES_CSV, curves),
            "png": (PNG_NAME, lambda path: plot(path, results)),
        },
    )


CLI = common.ExperimentCLI(
    __doc__, VDConfig(), QUICK, DEFAULT_OUT, run, write_outputs, format_tables, SEED_HELP
)
main = CLI.main


if __name__ == "__main__":
    sys.exit(main())
