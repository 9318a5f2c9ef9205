"""V-A of the paper: motion shaping learned from noisy full joint-state demonstrations.

    python -m experiments.va_motion_shaping                # 4 styles, 8 + 4 contexts, T = 16, 60 generations
    python -m experiments.va_motion_shaping --quick        # 2 styles, 4 + 2 contexts, T = 10, 6 generations
    python -m experiments.va_motion_shaping --seed 3 --styles shoulder forearm --out /tmp/va

Setup (paper, Sec. V-A; the scripted teacher replaces kinesthetic teaching):

* Four demo styles, each made by a scripted teacher that plans with its own hidden θ* (search
  units, θ = 5 is the hand-tuned default) and adds noise:
  ``shoulder`` (a1, a2 velocity weights 0.5, a3–a7 8), ``forearm`` (a1–a3 8, a4–a7 0.5),
  ``straight`` (task-space velocity 10 against joint velocities 1.5) and ``level`` (orientation
  10 against joint velocities 1: the palm normal — body y of ``lwr_palm``, the thin axis of the
  hand plate — pulled towards world −z, i.e. palm level, facing down).  θ* is in ``STYLES``.
* Contexts (shared by all styles): free-space reaches (no obstacles: the cylindrical-metric
  weights are not exposed) from starts within ±0.15 rad of a "palm level" posture, each start
  projected back to palm level, to end-effector goals of that posture ± 0.7 rad, in front of the
  robot.  Every context is one that all four θ* plan successfully.
* Demos: the teacher's cold-started plan (T = 16, 2 s), resampled to 3× its rows, white joint
  noise scaled to 1.5 cm RMS key-point displacement (``learning.synthetic.noisy_joint_demo``).
* Learning: θ over 11 entries (7 joint velocities, task velocity, posture, terminal posture,
  orientation), key-point imitation loss (Eq. 8), the tuner's defaults (domain [0, 10], x0
  uniform, σ0 = 2, Hansen's λ = 11, anchored warm starts), 8 training contexts, 60 generations,
  a process pool of 2 workers.
* Evaluation on 4 held-out contexts, every plan cold-started: the learned θ (the tuner's best),
  the tuner's random initial θ (x0) and the teacher's θ* (oracle: its plans are the noise-free
  demos, so its loss is the noise floor).  Also every style's learned θ on every style's held-out
  demos, and behaviour measures of the held-out plans (share of joint travel in a1 + a2,
  largest end-effector distance from the start-goal line, mean palm tilt).

Normalization of θ: the goal is a hard constraint, so scaling every weight by the same factor
leaves the plan unchanged — but only the exposed weights scale, the joint-acceleration and
joint-limit weights stay fixed, so the invariance is approximate (the fixed terms are small next to
the velocity terms at θ ≈ 1–10).  θ is therefore shown as θ̃ = θ · 5 / mean(θ of the 7 joint
velocities): the joint-velocity block averages 5 in every row, and every other entry reads as a
multiple of the typical joint-velocity weight.  The claim metrics are scale-free ratios.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from dlmioc_ros.learning import (
    CompositeLoss,
    Evaluator,
    GenerationRecord,
    JointTrajectoryDemo,
    PlannerSpec,
    Tuner,
    TunerOptions,
    evaluate_policies,
    imitation_loss,
)
from dlmioc_ros.learning.synthetic import random_reach_contexts
from dlmioc_ros.planning import ParameterSpace, PlannerOptions, PlanningContext
from dlmioc_ros.robot import ArmModel
from experiments import common

DEFAULT_OUT = Path("results/experiments/va")
PNG_NAME = "va_motion_shaping.png"
TABLE_MD = "va_table.md"
WEIGHTS_CSV = "va_weights.csv"
LOSSES_CSV = "va_losses.csv"
CROSS_CSV = "va_cross.csv"
BEHAVIOUR_CSV = "va_behaviour.csv"
HISTORY_CSV = "va_history.csv"

JOINTS = tuple(f"lwr_a{i}_joint" for i in range(1, 8))
JOINT_VELOCITY = tuple(f"joint_velocity/{j}" for j in JOINTS)
SHOULDER = JOINT_VELOCITY[:2]
# a4-a6 in the ratio: every key point (palm, fingertip) lies on the a7 axis, so a7 moves no key point
# and the key-point loss cannot see its weight (it acts only through the orientation potential).
FOREARM = JOINT_VELOCITY[3:6]
EXPOSED = JOINT_VELOCITY + ("task_velocity", "posture", "terminal_posture", "orientation")
SHORT_NAMES = {
    **{f"joint_velocity/{j}": f"a{i}" for i, j in enumerate(JOINTS, 1)},
    "task_velocity": "task",
    "posture": "post",
    "terminal_posture": "term",
    "orientation": "orient",
}
PALM_FRAME = "lwr_palm"
PALM_NORMAL = (0.0, 1.0, 0.0)  # body y of lwr_palm: normal of the hand plate (box 0.10 × 0.03 × 0.10)
LEVEL_DIRECTION = (0.0, 0.0, -1.0)  # palm facing down


def _jv(values: Sequence[float]) -> dict[str, float]:
    return dict(zip(JOINT_VELOCITY, values))


# name -> (description, θ* in search units); every exposed entry is set.
STYLES: dict[str, tuple[str, dict[str, float]]] = {
    "shoulder": (
        "favour the shoulder: low velocity weights on a1, a2",
        _jv([0.5, 0.5, 8, 8, 8, 8, 8])
        | {"task_velocity": 2.0, "posture": 3.0, "terminal_posture": 3.0, "orientation": 0.0},
    ),
    "forearm": (
        "favour the forearm: low velocity weights on a4-a7",
        _jv([8, 8, 8, 0.5, 0.5, 0.5, 0.5])
        | {"task_velocity": 2.0, "posture": 3.0, "terminal_posture": 3.0, "orientation": 0.0},
    ),
    "straight": (
        "straight key-point paths: task velocity high against joint velocities",
        _jv([1.5] * 7) | {"task_velocity": 10.0, "posture": 1.0, "terminal_posture": 1.0, "orientation": 0.0},
    ),
    "level": (
        "palm kept level: orientation weight high",
        _jv([1.0] * 7) | {"task_velocity": 1.0, "posture": 1.0, "terminal_posture": 1.0, "orientation": 10.0},
    ),
}
STYLE_NAMES = tuple(STYLES)


@dataclass(frozen=True)
class VAConfig:
    """One V-A run (all styles share the contexts; each style has its own demos and tuner)."""

    styles: tuple[str, ...] = common.flag(STYLE_NAMES, f"styles to learn, of {', '.join(STYLES)}")
    train: int = common.flag(8, "training contexts")
    test: int = common.flag(4, "held-out contexts")
    horizon: int = common.flag(16, "planner T")
    duration: float = 2.0
    noise: float = common.flag(0.015, "RMS key-point displacement of the demo noise in metres")
    correlation: float = common.flag(0.0, "noise correlation length as a fraction of the demo (0: white)")
    generations: int = common.flag(60, "CMA generations per style")
    population: int | None = common.flag(None, "CMA λ (default: Hansen's, 11 for d = 11)")
    workers: int = common.flag(2, "planner processes, 0 = serial")

    def __post_init__(self) -> None:
        unknown = [s for s in self.styles if s not in STYLES]
        if unknown or not self.styles:
            raise ValueError(f"unknown styles {unknown}; known: {list(STYLES)}")
        if self.train < 1 or self.test < 1 or self.generations < 1 or self.workers < 0:
            raise ValueError("need train, test, generations >= 1 and workers >= 0")


QUICK = VAConfig(styles=("shoulder", "forearm"), train=4, test=2, horizon=10, generations=6)


def planner_options(horizon: int, duration: float = 2.0) -> PlannerOptions:
    """The V-A planner: the palm-level orientation potential is available to every style."""
    return PlannerOptions(
        horizon=horizon,
        duration=duration,
        orientation_axis=PALM_NORMAL,
        orientation_direction=LEVEL_DIRECTION,
    )


def make_space(model: ArmModel) -> ParameterSpace:
    return ParameterSpace(model.joint_names, EXPOSED)


def teachers(config: VAConfig) -> dict[str, common.ScriptedTeacher]:
    return {
        name: common.ScriptedTeacher(
            name,
            STYLES[name][1],
            STYLES[name][0],
            key_point_noise=config.noise,
            correlation=config.correlation,
        )
        for name in config.styles
    }


def level_posture(model: ArmModel) -> np.ndarray:
    """q_default moved until the palm is level (the start posture of every context)."""
    q, _ = common.align_frame_axis(
        model,
        np.asarray(model.default_posture, dtype=float),
        frame=PALM_FRAME,
        axis=PALM_NORMAL,
        direction=LEVEL_DIRECTION,
        iterations=60,
    )
    return q


def draw_contexts(model: ArmModel, rng: np.random.Generator, count: int) -> list[PlanningContext]:
    """Free-space reaches from palm-level starts (see the module docstring)."""
    base = level_posture(model)

    def project(q: np.ndarray) -> np.ndarray:
        return common.align_frame_axis(
            model, q, frame=PALM_FRAME, axis=PALM_NORMAL, direction=LEVEL_DIRECTION
        )[0]

    return random_reach_contexts(
        model,
        rng,
        count,
        start_posture=base,
        start_spread=0.15,
        goal_spread=0.7,
        project_start=project,
        min_distance=0.25,
        min_goal_x=0.35,
        check_start_key_points=True,
        obstacle=False,
    )


# ----------------------------------------------------------------------------- task data
@dataclass(frozen=True)
class StyleData:
    """One style's demos and its teacher's noise-free plans."""

    teacher: common.ScriptedTeacher
    theta_star: np.ndarray
    train: dict[str, JointTrajectoryDemo]
    test: dict[str, JointTrajectoryDemo]
    oracle_test_plans: tuple[np.ndarray, ...]


def make_task_data(
    config: VAConfig, model: ArmModel, space: ParameterSpace, evaluator: Evaluator, seed: int
) -> tuple[list[PlanningContext], dict[str, StyleData]]:
    """Shared contexts and every style's noisy demos (deterministic given ``seed``)."""
    rng = np.random.default_rng([seed, 0])
    tutors = teachers(config)
    thetas = [t.theta_vector(space) for t in tutors.values()]
    count = config.train + config.test
    contexts, plans = common.feasible_contexts(
        lambda k: draw_contexts(model, rng, k), count, evaluator=evaluator, space=space, thetas=thetas
    )
    data = {}
    for i, (name, teacher) in enumerate(tutors.items()):
        noise_rng = np.random.default_rng([seed, 1, STYLE_NAMES.index(name)])
        trajectories = [p.trajectory for p in plans[i]]
        demos = teacher.demonstrate(model, contexts, trajectories, noise_rng)
        keys = list(demos)
        data[name] = StyleData(
            teacher=teacher,
            theta_star=thetas[i],
            train={k: demos[k] for k in keys[: config.train]},
            test={k: demos[k] for k in keys[config.train :]},
            oracle_test_plans=tuple(trajectories[config.train :]),
        )
    return contexts, data


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class StyleResult:
    """Learning one style.

    Attributes:
        theta_learned / theta_random / theta_star: |θ| of the tuner's best, its random x0, the teacher.
        losses: {set: {policy: mean loss per demo}} for sets train/test, policies learned/random/oracle.
        failures: {set: {policy: failed plans}}.
        behaviour: {policy: {measure: value}} on the held-out contexts (noise-free teacher = oracle).
        history: the tuner's generation records.
    """

    name: str
    theta_star: np.ndarray
    theta_learned: np.ndarray
    theta_random: np.ndarray
    losses: dict[str, dict[str, float]]
    failures: dict[str, dict[str, int]]
    behaviour: dict[str, dict[str, float]]
    history: tuple[GenerationRecord, ...]
    evaluations: int
    tuner_seconds: float
    wall_seconds: float


@dataclass(frozen=True)
class VAResult:
    config: VAConfig
    seed: int
    names: tuple[str, ...]
    styles: dict[str, StyleResult]
    cross: dict[str, dict[str, float]]
    """cross[policy style][demo style]: held-out loss of a style's learned θ on another style's test demos."""
    elapsed: float


def behaviour(model: ArmModel, trajectories: Sequence[np.ndarray | None]) -> dict[str, float]:
    """Shoulder share of joint travel, largest end-effector distance from the start-goal segment (cm),
    mean palm tilt (deg); means over the plans."""
    share, straight, tilt = [], [], []
    for q in trajectories:
        if q is None:
            continue
        travel = np.abs(np.diff(q, axis=0)).sum(axis=0)
        share.append(float(travel[:2].sum() / max(travel.sum(), 1e-12)))
        ee = model.end_effector_positions(q)
        chord = ee[-1] - ee[0]
        s = np.clip((ee - ee[0]) @ chord / max(float(chord @ chord), 1e-12), 0.0, 1.0)
        straight.append(float(np.max(np.linalg.norm(ee - ee[0] - s[:, None] * chord, axis=1))))
        tilt.append(
            float(
                common.frame_axis_tilt(
                    model, q, frame=PALM_FRAME, axis=PALM_NORMAL, direction=LEVEL_DIRECTION
                ).mean()
            )
        )
    nan = math.nan
    return {
        "shoulder_share": float(np.mean(share)) if share else nan,
        "path_deviation_cm": 100 * float(np.mean(straight)) if straight else nan,
        "palm_tilt_deg": float(np.mean(tilt)) if tilt else nan,
    }


def learn_style(
    name: str,
    data: StyleData,
    *,
    config: VAConfig,
    model: ArmModel,
    space: ParameterSpace,
    evaluator: Evaluator,
    loss: CompositeLoss,
    seed: int,
    options: TunerOptions | None = None,
) -> StyleResult:
    """Learn one style's θ from its training demos and evaluate it (cold plans) on both sets."""
    rng = np.random.default_rng([seed, 2, STYLE_NAMES.index(name)])
    options = options or TunerOptions(population_size=config.population)
    started = time.perf_counter()
    tuner = Tuner(space, loss, evaluator, model=model, rng=rng, options=options, demos=data.train)
    theta_random = np.abs(np.asarray(tuner.es.mean, dtype=float))  # the initial random policy x0
    result = tuner.run(max_generations=config.generations)
    policies = {"learned": result.theta, "random": theta_random, "oracle": data.theta_star}
    losses: dict[str, dict[str, float]] = {}
    failures: dict[str, dict[str, int]] = {}
    plans = {}
    for set_name, demos in (("train", data.train), ("test", data.test)):
        reports, results = evaluate_policies(
            list(policies.values()), demos, space=space, loss=loss, model=model, evaluator=evaluator
        )
        losses[set_name] = {p: r.total for p, r in zip(policies, reports)}
        failures[set_name] = {p: r.failures for p, r in zip(policies, reports)}
        if set_name == "test":
            plans = {
                p: [res.trajectory if res.success else None for res in row]
                for p, row in zip(policies, results)
            }
    plans["oracle"] = list(data.oracle_test_plans)
    return StyleResult(
        name=name,
        theta_star=data.theta_star,
        theta_learned=np.asarray(result.theta),
        theta_random=theta_random,
        losses=losses,
        failures=failures,
        behaviour={p: behaviour(model, plans[p]) for p in policies},
        history=result.history,
        evaluations=result.evaluations,
        tuner_seconds=result.elapsed,
        wall_seconds=time.perf_counter() - started,
    )


def run(config: VAConfig, seed: int, *, evaluator: Evaluator | None = None) -> VAResult:
    """All styles of one V-A run; ``evaluator`` defaults to a pool of ``config.workers``."""
    started = time.perf_counter()
    spec = PlannerSpec.bundled_lwr(planner_options(config.horizon, config.duration))
    model = spec.build_model()
    space = make_space(model)
    loss = imitation_loss()
    own = evaluator is None
    evaluator = common.make_evaluator(spec, config.workers) if evaluator is None else evaluator
    try:
        _, data = make_task_data(config, model, space, evaluator, seed)
        styles = {
            name: learn_style(
                name,
                data[name],
                config=config,
                model=model,
                space=space,
                evaluator=evaluator,
                loss=loss,
                seed=seed,
            )
            for name in config.styles
        }
        names = list(styles)
        cross: dict[str, dict[str, float]] = {}
        for demo_style in names:
            reports, _ = evaluate_policies(
                [styles[p].theta_learned for p in names],
                data[demo_style].test,
                space=space,
                loss=loss,
                model=model,
                evaluator=evaluator,
            )
            for p, report in zip(names, reports):
                cross.setdefault(p, {})[demo_style] = report.total
    finally:
        if own:
            evaluator.close()
    return VAResult(
        config=config,
        seed=seed,
        names=space.names,
        styles=styles,
        cross=cross,
        elapsed=time.perf_counter() - started,
    )


# ----------------------------------------------------------------------------- claim metrics
def ratios(theta: np.ndarray, names: Sequence[str]) -> dict[str, float]:
    """Scale-free claim metrics of one θ."""
    jv = common.mean_of(theta, names, JOINT_VELOCITY)
    forearm = common.mean_of(theta, names, FOREARM)
    return {
        "shoulder_over_forearm": common.mean_of(theta, names, SHOULDER) / forearm
        if forearm > 0
        else math.inf,
        "task_over_joint": common.mean_of(theta, names, ("task_velocity",)) / jv if jv > 0 else math.inf,
        "orientation_over_joint": common.mean_of(theta, names, ("orientation",)) / jv if jv > 0 else math.inf,
    }


def claim_checks(result: VAResult) -> list[tuple[str, bool | None, str]]:
    """(claim, holds?, evidence) for the three V-A claims; None when the styles are not all run."""
    s = result.styles
    r = {name: ratios(st.theta_learned, result.names) for name, st in s.items()}
    checks: list[tuple[str, bool | None, str]] = []
    if "shoulder" in s and "forearm" in s:
        a, b = r["shoulder"]["shoulder_over_forearm"], r["forearm"]["shoulder_over_forearm"]
        checks.append(
            (
                "favoured joints get lower velocity weights (shoulder/forearm weight ratio: "
                "shoulder style < 1 < forearm style)",
                a < 1.0 < b,
                f"{common.fmt(a)} vs {common.fmt(b)}",
            )
        )
    for style, ratio, claim in (
        ("straight", "task_over_joint", "straight style has the highest task/joint velocity ratio"),
        ("level", "orientation_over_joint", "level-palm style has the highest orientation/joint ratio"),
    ):
        if style not in s:
            continue
        others = {n: v[ratio] for n, v in r.items() if n != style}
        value = r[style][ratio]
        holds = all(value > o for o in others.values()) if others else None
        evidence = f"{common.fmt(value)} vs " + ", ".join(f"{n} {common.fmt(v)}" for n, v in others.items())
        checks.append((claim, holds, evidence))
    return checks


# ----------------------------------------------------------------------------- reporting
def weights_rows(result: VAResult) -> list[dict[str, object]]:
    rows = []
    for name, st in result.styles.items():
        for policy, theta in (("teacher θ*", st.theta_star), ("learned", st.theta_learned)):
            normalized, scale = common.normalize_theta(theta, result.names, JOINT_VELOCITY)
            row: dict[str, object] = {"style": name, "policy": policy, "scale": scale}
            row.update({SHORT_NAMES[n]: float(v) for n, v in zip(result.names, normalized)})
            row.update(ratios(theta, result.names))
            rows.append(row)
    return rows


def loss_rows(result: VAResult) -> list[dict[str, object]]:
    rows = []
    for name, st in result.styles.items():
        te, tr = st.losses["test"], st.losses["train"]
        rows.append(
            {
                "style": name,
                "test_learned": te["learned"],
                "test_random": te["random"],
                "test_oracle": te["oracle"],
                "test_learned_over_oracle": te["learned"] / te["oracle"],
                "test_random_over_oracle": te["random"] / te["oracle"],
                "train_learned": tr["learned"],
                "train_oracle": tr["oracle"],
                "test_failed_learned": st.failures["test"]["learned"],
                "test_failed_random": st.failures["test"]["random"],
                "generations": len(st.history),
                "evaluations": st.evaluations,
                "tuner_seconds": st.tuner_seconds,
                "wall_seconds": st.wall_seconds,
            }
        )
    return rows


def behaviour_rows(result: VAResult) -> list[dict[str, object]]:
    rows = []
    for name, st in result.styles.items():
        for policy in ("oracle", "learned", "random"):
            rows.append({"style": name, "policy": policy, **st.behaviour[policy]})
    return rows


def format_tables(result: VAResult) -> str:
    cfg = result.config
    short = [SHORT_NAMES[n] for n in result.names]
    lines = [
        f"V-A — motion shaping from noisy joint demos: {len(cfg.styles)} styles, {cfg.train} training + "
        f"{cfg.test} held-out contexts, T = {cfg.horizon}, noise {100 * cfg.noise:g} cm RMS key points"
        f"{'' if cfg.correlation == 0 else f' (correlation {cfg.correlation:g})'}, {cfg.generations} "
        f"generations, seed {result.seed}",
        "",
        "Learned weights θ̃ = |θ| · 5 / mean(|θ| of the 7 joint velocities) "
        "(the joint-velocity block averages 5; scale = that factor); "
        "ratios are scale-free: sh/fa = mean(a1, a2) / mean(a4, a5, a6) "
        "(a7 moves no key point, so its weight is not identifiable), "
        "task/jv and orient/jv = that weight / mean joint-velocity weight.",
        "",
    ]
    header = ["style", "policy", *short, "sh/fa", "task/jv", "orient/jv"]
    rows = [
        [
            r["style"],
            r["policy"],
            *(r[s] for s in short),
            r["shoulder_over_forearm"],
            r["task_over_joint"],
            r["orientation_over_joint"],
        ]
        for r in weights_rows(result)
    ]
    lines += [common.markdown_table(header, rows, align="ll" + "r" * (len(header) - 2), digits=2), ""]
    lines += [
        "Mean loss per demo (Eq. 8, m²) with cold-started plans; oracle = the teacher's θ* (noise floor).",
        "",
    ]
    header = [
        "style",
        "held-out learned",
        "held-out random x0",
        "held-out oracle",
        "learned / oracle",
        "random / oracle",
        "train learned",
        "train oracle",
        "failed (l/r)",
        "plans",
        "tuner s",
    ]
    rows = [
        [
            r["style"],
            r["test_learned"],
            r["test_random"],
            r["test_oracle"],
            r["test_learned_over_oracle"],
            r["test_random_over_oracle"],
            r["train_learned"],
            r["train_oracle"],
            f"{r['test_failed_learned']}/{r['test_failed_random']}",
            r["evaluations"],
            r["tuner_seconds"],
        ]
        for r in loss_rows(result)
    ]
    lines += [common.markdown_table(header, rows), ""]
    names = list(result.styles)
    lines += ["Held-out loss of each style's learned θ (rows) on each style's held-out demos (columns):", ""]
    rows = [[p, *(result.cross[p][d] for d in names)] for p in names]
    lines += [common.markdown_table(["policy \\ demos", *names], rows), ""]
    lines += [
        "Behaviour of the held-out plans (oracle = teacher's noise-free plans): share of joint travel in "
        "a1 + a2, largest distance (cm) of the end effector from the start-goal line, "
        "mean palm tilt from level.",
        "",
    ]
    rows = [
        [r["style"], r["policy"], r["shoulder_share"], r["path_deviation_cm"], r["palm_tilt_deg"]]
        for r in behaviour_rows(result)
    ]
    lines += [
        common.markdown_table(
            ["style", "policy", "a1+a2 travel share", "EE off line (cm)", "palm tilt °"], rows, align="llrrr"
        ),
        "",
    ]
    lines += ["Claims:", ""]
    for claim, holds, evidence in claim_checks(result):
        verdict = "n/a" if holds is None else ("yes" if holds else "NO")
        lines.append(f"- {claim}: **{verdict}** ({evidence})")
    lines += ["", f"run {result.elapsed:.0f} s wall"]
    return "\n".join(lines) + "\n"


def plot(path: Path, result: VAResult) -> None:
    """Normalized learned vs teacher weights per style, learning curves, held-out losses."""
    names = list(result.styles)
    short = [SHORT_NAMES[n] for n in result.names]
    fig = common.new_figure((16, 8.5))
    grid = fig.add_gridspec(2, max(len(names), 2))
    x = np.arange(len(short))
    for k, name in enumerate(names):
        ax = fig.add_subplot(grid[0, k])
        st = result.styles[name]
        star, _ = common.normalize_theta(st.theta_star, result.names, JOINT_VELOCITY)
        learned, _ = common.normalize_theta(st.theta_learned, result.names, JOINT_VELOCITY)
        ax.bar(x - 0.2, star, 0.4, color="0.6", label="teacher θ*")
        ax.bar(x + 0.2, learned, 0.4, color=f"C{k}", label="learned")
        ax.set_xticks(x)
        ax.set_xticklabels(short, rotation=60, fontsize=8)
        ax.set_title(f"{name}: θ̃ (joint-velocity mean = 5)", fontsize=10)
        ax.set_ylim(0, max(12.0, float(np.nanmax(np.concatenate([star, learned]))) * 1.05))
        ax.legend(fontsize=7)
    ax = fig.add_subplot(grid[1, : max(1, len(names) // 2)])
    for k, name in enumerate(names):
        hist = result.styles[name].history
        oracle = result.styles[name].losses["train"]["oracle"]
        ax.semilogy(
            [r.evaluations for r in hist], [r.best_so_far / oracle for r in hist], color=f"C{k}", label=name
        )
    ax.axhline(1.0, color="k", lw=0.6)
    ax.set(xlabel="plans evaluated", ylabel="best training loss / oracle", title="learning curves")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[1, max(1, len(names) // 2) :])
    xs = np.arange(len(names))
    for j, (policy, color) in enumerate(
        (("random", "tab:orange"), ("learned", "tab:blue"), ("oracle", "0.5"))
    ):
        ax.bar(
            xs + (j - 1) * 0.27,
            [result.styles[n].losses["test"][policy] for n in names],
            0.27,
            color=color,
            label={"random": "random x0", "learned": "learned", "oracle": "teacher θ*"}[policy],
        )
    ax.set(xticks=xs, xticklabels=names, yscale="log", ylabel="held-out loss per demo (m²)")
    ax.set_title("held-out loss (cold plans)")
    ax.legend(fontsize=8)
    fig.suptitle(f"V-A motion shaping (seed {result.seed})")
    common.save_figure(fig, path, dpi=100)


def write_outputs(result: VAResult, out: Path) -> dict[str, Path]:
    histories = (({"style": name}, st.history) for name, st in result.styles.items())
    return common.write_files(
        out,
        {
            "table_md": (TABLE_MD, format_tables(result)),
            "weights_csv": (WEIGHTS_CSV, weights_rows(result)),
            "losses_csv": (LOSSES_CSV, loss_rows(result)),
            "cross_csv": (CROSS_CSV, [{"policy": p, **row} for p, row in result.cross.items()]),
            "behaviour_csv": (BEHAVIOUR_CSV, behaviour_rows(result)),
            "history_csv": (HISTORY_CSV, common.history_rows(histories, ("sigma", "failed_plans"))),
            "png": (PNG_NAME, lambda path: plot(path, result)),
        },
    )


main = common.ExperimentCLI(__doc__, VAConfig(), QUICK, DEFAULT_OUT, run, write_outputs, format_tables).main


if __name__ == "__main__":
    sys.exit(main())
