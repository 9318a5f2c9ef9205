"""V-B / V-C of the paper: sketched end-effector demos around a cylinder, plus an elbow-height objective.

    python -m experiments.vbc_sketches_elbow              # 2 x 24 sketches, 4 policies, 25 generations each
                                                          # (~10 min, 2 cores)
    python -m experiments.vbc_sketches_elbow --quick      # 2 x 9 sketches, few generations (~1 min)
    python -m experiments.vbc_sketches_elbow --seed 3 --generations 30 --elbow-weight 0.5 --out /tmp/vbc

Setup (paper V-B, V-C; choices the paper leaves open are ours):

* Scene: a vertical capped cylinder (radius 4-6 cm, 55 cm tall, standing on the base plane) in
  front of the bundled KUKA LWR 4+; start and goal end-effector positions on opposite sides of it
  (22-32 cm from its axis, 95-135° either side of the direction to the robot, 20-35 cm high), so
  the straight line runs close past it on the robot's side.  The start configuration is the end
  of a free-space plan from the default posture to the start position (a natural posture).
  Every key point keeps the obstacle margin from the cylinder (hard constraint).
* Two teachers (hidden θ*, planner at horizon T): both with joint velocity weights 1, task
  velocity 1, posture at its default; type I ("high obstacle avoidance") with cylinder_radial 10,
  cylinder_angular 0.5 — radial motion near the obstacle is expensive, so the hand circles it at a
  nearly constant, wider radius; type II ("low avoidance") with radial 0.5, angular 10 — angular
  motion is expensive, so the hand heads past on the shortest way, hugging the margin.
* Sketches: the teacher plan's end-effector trace resampled to a random number of points
  (8-30, equidistant in arc length), 1 cm isotropic noise; no timing.  24 per type (each type on
  its own random contexts), split 16 train / 8 test.
* θ: the 7 joint velocity weights, task_velocity, cylinder_radial, cylinder_angular, posture
  (d = 11; everything else at its default).  Tuner defaults (domain [0, 10], x0 ~ U, σ0 = 2,
  Hansen's λ = 11, anchored warm starts), a fixed number of generations.
* Losses: imitation = ``SketchImitation`` (mean symmetric distance, metres); the elbow objective
  = ``ElbowHeight`` (mean elbow key-point height over the plan, measured above 0.6 m so that the
  bars show the part that varies) with weight ``--elbow-weight`` (default 0.5: a 2 cm lower elbow
  is worth 1 cm of sketch distance).  Failed plans cost 1.0 (more than any real sketch distance).
* Policies: A = imitation on type I, B = imitation + elbow on type I, C / D the same on type II,
  and the tuner-style initial random policy θ ~ U(0, 10)^d.  Every policy is evaluated on all four
  sets (type I train / test, type II train / test) with the combined loss, split per term; every
  evaluation plan is cold-started.  The two teachers' own θ* are evaluated too, as reference rows
  (their sketch distance is the floor the 1 cm sketch noise leaves).

Outputs in ``--out`` (default ``results/experiments/vbc``): ``vbc_table.md`` (also printed),
``vbc_table.csv`` (long form: policy, set, terms), ``vbc_per_demo.csv``, ``vbc_theta.csv``
(learned θ), ``vbc_history.csv`` (learning curves), ``vbc_fig6.png`` (Fig. 6 layout) and
``vbc_sketches.png`` (Fig. 5-like top views).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dlmioc_ros.learning import (
    CompositeLoss,
    CrossValidationTable,
    ElbowHeight,
    PlannerSpec,
    SketchDemo,
    SketchImitation,
    Tuner,
    TunerOptions,
    WeightedTerm,
    CrossValidationRow,
    evaluate_policies,
    random_policy,
    split_demos,
    symmetric_path_distance,
)
from dlmioc_ros.learning.synthetic import sketch_demo
from dlmioc_ros.planning import Cylinder, ParameterSpace, PlannerOptions, PlanningContext, PositionGoal
from experiments import common
from experiments.sketch_helpers import fig6_bars, reach_start, theta_from

DEFAULT_OUT = Path("results/experiments/vbc")
SETS = ("I-train", "I-test", "II-train", "II-test")
POLICIES = ("random", "A", "B", "C", "D")
# Reference rows (not in Fig. 6 or the claims): each teacher's own θ*, i.e. the sketch noise floor.
REFERENCES = ("teacher I", "teacher II")
# policy -> (motion type it learns, trained with the elbow term)
LEARNED = {"A": ("I", False), "B": ("I", True), "C": ("II", False), "D": ("II", True)}
EXPOSED_EXTRA = ("task_velocity", "cylinder_radial", "cylinder_angular", "posture")
# Hidden teacher θ* by name; every joint velocity weight is 1 (``teacher_theta``).
_COMMON_TEACHER = {"task_velocity": 1.0, "posture": 5.0}
TEACHERS: dict[str, dict[str, float]] = {
    "I": {**_COMMON_TEACHER, "cylinder_radial": 10.0, "cylinder_angular": 0.5},
    "II": {**_COMMON_TEACHER, "cylinder_radial": 0.5, "cylinder_angular": 10.0},
}
TEACHER_JOINT_VELOCITY = 1.0
FAILURE_PENALTY = 1.0


@dataclass(frozen=True)
class VBCConfig:
    """Settings of one run (defaults: the full experiment)."""

    demos_per_type: int = common.flag(24, "sketches per motion type")
    test_per_type: int = common.flag(8, "held-out sketches per type")
    horizon: int = common.flag(15, "planner horizon T")
    duration: float = 2.0
    sketch_noise: float = 0.01
    sketch_points: tuple[int, int] = (8, 30)
    elbow_weight: float = common.flag(0.5, "weight of the elbow term")
    elbow_reference: float = 0.6
    generations: int = common.flag(25, "CMA generations per policy")
    population: int | None = None
    workers: int = common.flag(2, "planner processes, 1 = in-process")


QUICK = VBCConfig(demos_per_type=9, test_per_type=3, horizon=12, generations=6)


@dataclass
class VBCResult:
    config: VBCConfig
    space: ParameterSpace
    thetas: dict[str, np.ndarray]
    table: CrossValidationTable
    histories: dict[str, tuple]
    demo_sets: dict[str, dict[str, SketchDemo]]
    teacher_distance: float
    learn_seconds: dict[str, float]
    elapsed: float
    sketch_plans: dict[str, list] | None = None
    per_demo: dict[tuple[str, str], dict[str, object]] | None = None
    """(policy, set) -> demo key -> ``PlanLoss`` of every evaluated plan."""

    def median_sketch(self, policy: str, demo_set: str) -> float:
        return float(
            np.median([loss.raw.get("sketch", np.nan) for loss in self.per_demo[(policy, demo_set)].values()])
        )

    def sketch(self, policy: str, demo_set: str) -> float:
        return self.table.row(policy, demo_set).terms.get("sketch", 0.0)

    def elbow(self, policy: str, demo_set: str) -> float:
        """Weighted elbow contribution."""
        return self.table.row(policy, demo_set).terms.get("elbow_height", 0.0)

    def elbow_height(self, policy: str, demo_set: str) -> float:
        """Mean elbow height above the reference, metres."""
        return self.elbow(policy, demo_set) / self.config.elbow_weight

    def claims(self) -> dict[str, bool]:
        """The paper's claims, checked on the sketch (imitation) term and on the elbow term."""
        out: dict[str, bool] = {}
        for policy, (kind, _) in LEARNED.items():
            others = [p for p, (k, _) in LEARNED.items() if k != kind]
            for part in ("train", "test"):
                s = f"{kind}-{part}"
                out[f"{policy} beats random on {s}"] = self.sketch(policy, s) < self.sketch("random", s)
                out[f"{policy} beats {'/'.join(others)} on {s}"] = all(
                    self.sketch(policy, s) < self.sketch(o, s) for o in others
                )
        for with_elbow, without in (("B", "A"), ("D", "C")):
            kind = LEARNED[with_elbow][0]
            for part in ("train", "test"):
                s = f"{kind}-{part}"
                out[f"{with_elbow} lower elbow than {without} on {s}"] = self.elbow(
                    with_elbow, s
                ) < self.elbow(without, s)
        return out


# ---------------------------------------------------------------------- scene and demos
# ``planner_spec``, ``make_space``, ``teacher_theta``, ``make_demos`` and ``training_loss`` are the
# sketch task's pieces; ``vd_optimizer_settings`` reuses them for its sketch tasks.
def planner_spec(horizon: int, duration: float = 2.0) -> PlannerSpec:
    """The bundled LWR planner at horizon T with default options (V-B/V-C sketches around a cylinder)."""
    return PlannerSpec.bundled_lwr(PlannerOptions(horizon=horizon, duration=duration))


def make_space(model) -> ParameterSpace:
    """θ of the sketch task: the 7 joint velocity weights, task_velocity, the cylinder metric, posture."""
    return ParameterSpace(
        model.joint_names, tuple(f"joint_velocity/{j}" for j in model.joint_names) + EXPOSED_EXTRA
    )


def draw_context(rng: np.random.Generator, start_optimizer, start_weights) -> PlanningContext | None:
    """One context: a vertical cylinder, a start configuration and a goal on its other side."""
    xc, yc = rng.uniform(0.5, 0.62), rng.uniform(-0.08, 0.08)
    radius, top = rng.uniform(0.04, 0.06), 0.55
    pole = Cylinder(center=[xc, yc, top / 2], axis=[0.0, 0.0, 1.0], radius=radius, half_length=top / 2)
    r1, r2 = rng.uniform(0.22, 0.32, 2)
    a1, a2 = np.radians(rng.uniform(95.0, 135.0)), -np.radians(rng.uniform(95.0, 135.0))
    h1, h2 = rng.uniform(0.2, 0.35, 2)
    start = np.array([xc + r1 * np.cos(a1), yc + r1 * np.sin(a1), h1])
    goal = np.array([xc + r2 * np.cos(a2), yc + r2 * np.sin(a2), h2])
    if rng.uniform() < 0.5:
        start, goal = goal, start
    q_start = reach_start(start_optimizer, start_weights, start)
    if q_start is None:
        return None
    return PlanningContext(q_start=q_start, goal=PositionGoal(goal), obstacles=(pole,))


def teacher_theta(space: ParameterSpace, kind: str) -> np.ndarray:
    joints = {n: TEACHER_JOINT_VELOCITY for n in space.names if n.startswith("joint_velocity/")}
    return theta_from(space, {**joints, **TEACHERS[kind]})


def make_demos(
    kind: str,
    count: int,
    rng: np.random.Generator,
    *,
    space: ParameterSpace,
    model,
    optimizer,
    evaluator,
    config: VBCConfig,
) -> tuple[dict[str, SketchDemo], list]:
    """``count`` sketches of teacher ``kind`` on fresh contexts whose teacher plan succeeds."""
    theta = teacher_theta(space, kind)
    free = space.decode(space.default_theta())
    demos: dict[str, SketchDemo] = {}
    plans = []
    while len(demos) < count:
        context = draw_context(rng, optimizer, free)
        if context is None:
            continue
        (result,) = common.plan_all(evaluator, space, theta, [context])
        if not result.success:
            continue
        points = int(rng.integers(config.sketch_points[0], config.sketch_points[1] + 1))
        demo = sketch_demo(model, context, result.trajectory, rng, points=points, noise=config.sketch_noise)
        key = f"{kind}{len(demos):02d}"
        demos[key] = replace(demo, label=f"type {kind} sketch {len(demos)}")
        plans.append(result)
    return demos, plans


def evaluation_loss(config: VBCConfig) -> CompositeLoss:
    return CompositeLoss(
        (
            WeightedTerm(SketchImitation()),
            WeightedTerm(ElbowHeight(reference_height=config.elbow_reference), config.elbow_weight),
        ),
        failure_penalty=FAILURE_PENALTY,
    )


def training_loss(config: VBCConfig, with_elbow: bool) -> CompositeLoss:
    if with_elbow:
        return evaluation_loss(config)
    return CompositeLoss((WeightedTerm(SketchImitation()),), failure_penalty=FAILURE_PENALTY)


# ---------------------------------------------------------------------- the experiment
def run(config: VBCConfig, seed: int, *, log=print) -> VBCResult:
    start = time.perf_counter()
    spec = planner_spec(config.horizon, config.duration)
    model = spec.build_model()
    optimizer = spec.build_optimizer()
    space = make_space(model)
    evaluator = common.make_evaluator(spec, config.workers, in_process_up_to=1)
    root = np.random.default_rng(seed)
    try:
        demo_sets: dict[str, dict[str, SketchDemo]] = {}
        teacher_distance = 0.0
        for kind in TEACHERS:
            demos, plans = make_demos(
                kind,
                config.demos_per_type,
                np.random.default_rng(root.integers(2**63)),
                space=space,
                model=model,
                optimizer=optimizer,
                evaluator=evaluator,
                config=config,
            )
            if kind == "I":
                # How different the styles are: the type II teacher's traces on the type I contexts
                # vs the type I teacher's (what a perfect type II policy scores there, noise-free).
                other = common.plan_all(
                    evaluator, space, teacher_theta(space, "II"), [d.context for d in demos.values()]
                )
                teacher_distance = float(
                    np.mean(
                        [
                            symmetric_path_distance(
                                model.end_effector_positions(a.trajectory),
                                model.end_effector_positions(b.trajectory),
                            )
                            for a, b in zip(plans, other)
                        ]
                    )
                )
            train, test = split_demos(
                demos,
                test_fraction=config.test_per_type / config.demos_per_type,
                rng=np.random.default_rng(root.integers(2**63)),
            )
            demo_sets[f"{kind}-train"], demo_sets[f"{kind}-test"] = train, test
        log(
            f"demos ready ({time.perf_counter() - start:.1f} s); teacher I vs II traces differ by "
            f"{100 * teacher_distance:.1f} cm on average"
        )

        thetas: dict[str, np.ndarray] = {
            "random": random_policy(space, np.random.default_rng(root.integers(2**63)))
        }
        histories: dict[str, tuple] = {}
        learn_seconds: dict[str, float] = {}
        for policy, (kind, with_elbow) in LEARNED.items():
            t0 = time.perf_counter()
            tuner = Tuner(
                space,
                training_loss(config, with_elbow),
                evaluator,
                model=model,
                rng=np.random.default_rng(root.integers(2**63)),
                options=TunerOptions(population_size=config.population),
                demos=demo_sets[f"{kind}-train"],
            )
            result = tuner.run(max_generations=config.generations)
            thetas[policy] = result.theta
            histories[policy] = result.history
            learn_seconds[policy] = time.perf_counter() - t0
            log(
                f"policy {policy} (type {kind}{', + elbow' if with_elbow else ''}): "
                f"train loss {result.loss:.4f} after {result.generations} generations, "
                f"{result.evaluations} plans, {learn_seconds[policy]:.0f} s"
            )
        for kind in TEACHERS:
            thetas[f"teacher {kind}"] = teacher_theta(space, kind)
        table, per_demo = cross_validation(
            thetas, demo_sets, space=space, loss=evaluation_loss(config), model=model, evaluator=evaluator
        )
        sketch_plans = _example_plans(demo_sets, thetas, space, evaluator)
    finally:
        evaluator.close()
    return VBCResult(
        config,
        space,
        thetas,
        table,
        histories,
        demo_sets,
        teacher_distance,
        learn_seconds,
        time.perf_counter() - start,
        sketch_plans,
        per_demo,
    )


def cross_validation(thetas, demo_sets, *, space, loss, model, evaluator):
    """``learning.cross_validate`` (every policy on every set, cold-started plans), keeping the
    per-demo losses too (for medians and the per-demo CSV)."""
    rows, per_demo = [], {}
    names = [p for p in (*POLICIES, *REFERENCES) if p in thetas]
    for set_name in SETS:
        demos = demo_sets[set_name]
        reports, _ = evaluate_policies(
            [thetas[p] for p in names], demos, space=space, loss=loss, model=model, evaluator=evaluator
        )
        for name, report in zip(names, reports):
            rows.append(
                CrossValidationRow(
                    name, set_name, report.total, dict(report.terms), report.failures, len(demos)
                )
            )
            per_demo[(name, set_name)] = dict(report.per_demo)
    return CrossValidationTable(tuple(rows)), per_demo


def _example_plans(demo_sets, thetas, space, evaluator) -> dict[str, list]:
    """For the figure: two training and one test sketch per type, planned with A and C."""
    out = {}
    for kind in ("I", "II"):
        chosen = list(demo_sets[f"{kind}-train"].values())[:2] + list(demo_sets[f"{kind}-test"].values())[:1]
        contexts = [d.context for d in chosen]
        out[kind] = [
            chosen,
            [True, True, False],
            common.plan_all(evaluator, space, thetas["A"], contexts),
            common.plan_all(evaluator, space, thetas["C"], contexts),
        ]
    return out


# ---------------------------------------------------------------------- reporting
def format_table(result: VBCResult) -> str:
    cfg = result.config
    lines = [
        f"V-B / V-C — {cfg.demos_per_type} sketches per type "
        f"({cfg.demos_per_type - cfg.test_per_type} train / {cfg.test_per_type} test), T = {cfg.horizon}, "
        f"{cfg.generations} generations per policy, elbow weight {cfg.elbow_weight:g} "
        f"(height above {cfg.elbow_reference:g} m), run {result.elapsed:.0f} s",
        "",
        "Sketch distance in mm; elbow = mean elbow height above the reference in mm "
        f"(its loss contribution is {cfg.elbow_weight:g} × that in m); "
        "total = sketch + weighted elbow (+ 1.0 per failed plan) in loss units.",
        "",
    ]
    header = ["policy"] + [f"{s} sketch / elbow / total" for s in SETS]
    rows = []
    for p in (*POLICIES, *REFERENCES):
        cells = [p]
        for s in SETS:
            row = result.table.row(p, s)
            fail = f", {row.failures} failed" if row.failures else ""
            cells.append(
                f"{1000 * result.sketch(p, s):.1f} / {1000 * result.elbow_height(p, s):.1f} / "
                f"{row.total:.4f}{fail}"
            )
        rows.append(cells)
    lines += [
        common.markdown_table(header, rows),
        "",
        "Median sketch distance over the set's demos, mm (robust to a plan that passes the cylinder on the "
        "other side):",
        "",
    ]
    medians = [
        [p, *(f"{1000 * result.median_sketch(p, s):.1f}" for s in SETS)] for p in (*POLICIES, *REFERENCES)
    ]
    lines += [common.markdown_table(["policy", *SETS], medians), ""]
    names = result.space.names
    ratio_rows = []
    for p in (*REFERENCES, *POLICIES):
        th = np.abs(result.thetas[p])
        rad, ang = th[names.index("cylinder_radial")], th[names.index("cylinder_angular")]
        ratio_rows.append(
            [
                p,
                f"{rad:.2f}",
                f"{ang:.2f}",
                f"{rad / max(ang, 1e-9):.2f}",
                f"{th[names.index('task_velocity')]:.2f}",
                f"{th[names.index('posture')]:.2f}",
            ]
        )
    lines += [
        "Learned obstacle metric (θ; teachers: type I radial 10 / angular 0.5, type II 0.5 / 10):",
        "",
        common.markdown_table(
            ["policy", "cylinder_radial", "cylinder_angular", "radial / angular", "task_velocity", "posture"],
            ratio_rows,
        ),
        "",
        "Claims:",
        "",
    ]
    lines += [f"- {name}: {'yes' if ok else 'NO'}" for name, ok in result.claims().items()]
    lines += [
        "",
        f"Teacher I vs teacher II traces on the type I contexts: {100 * result.teacher_distance:.1f} cm "
        "apart (mean symmetric distance).",
        "Learning time per policy: " + ", ".join(f"{p} {s:.0f} s" for p, s in result.learn_seconds.items()),
    ]
    return "\n".join(lines) + "\n"


def theta_rows(result: VBCResult) -> list[dict[str, object]]:
    names = result.space.names
    return [
        {"policy": p, **dict(zip(names, np.abs(result.thetas[p]).tolist()))} for p in (*REFERENCES, *POLICIES)
    ]


def per_demo_rows(result: VBCResult) -> list[dict[str, object]]:
    return [
        {
            "policy": policy,
            "set": set_name,
            "demo": key,
            "sketch_m": loss.raw.get("sketch", ""),
            "elbow_above_reference_m": loss.raw.get("elbow_height", ""),
            "failed": int(loss.failed),
        }
        for (policy, set_name), losses in result.per_demo.items()
        for key, loss in losses.items()
    ]


def plot_fig6(path: Path, result: VBCResult) -> None:
    fig6_bars(
        path,
        result.table,
        sets=SETS,
        policies=POLICIES,
        trained_on_elbow=("B", "D"),
        set_labels={
            "I-train": "type I train",
            "I-test": "type I test",
            "II-train": "type II train",
            "II-test": "type II test",
        },
        title=(
            f"V-B/V-C (Fig. 6): loss of each policy on each set (elbow weight {result.config.elbow_weight:g})"
        ),
    )


def plot_sketches(path: Path, result: VBCResult) -> None:
    """Fig. 5-like top views: sketches (train red, test blue), A's plan (green), C's plan (grey);
    nothing without ``result.sketch_plans``."""
    if not result.sketch_plans:
        return
    from matplotlib.patches import Circle

    from dlmioc_ros.robot import default_lwr_model

    model = default_lwr_model()
    fig = common.new_figure((12, 7.5), dpi=100)
    for row, kind in enumerate(("I", "II")):
        demos, in_train, plans_a, plans_c = result.sketch_plans[kind]
        for col, (demo, is_train, pa, pc) in enumerate(zip(demos, in_train, plans_a, plans_c)):
            ax = fig.add_subplot(2, 3, 3 * row + col + 1)
            pole = demo.context.obstacles[0]
            ax.add_patch(Circle(tuple(pole.center[:2]), pole.radius, color="0.4", alpha=0.6))
            for ell in (0.05, 0.1, 0.15, 0.2):
                ax.add_patch(
                    Circle(tuple(pole.center[:2]), pole.radius + ell, fill=False, color="0.8", lw=0.6)
                )
            ax.plot(
                *demo.points[:, :2].T,
                "o-",
                ms=3,
                lw=0.8,
                color="red" if is_train else "blue",
                label="sketch (train)" if is_train else "sketch (test)",
            )
            for res, color, label in ((pa, "green", "policy A (type I)"), (pc, "0.35", "policy C (type II)")):
                ee = model.end_effector_positions(res.trajectory)
                ax.plot(
                    *ee[:, :2].T,
                    color=color,
                    lw=1.6 if color == "green" else 1.0,
                    ls="-" if color == "green" else "--",
                    label=label,
                )
            goal = demo.context.goal.position
            ax.plot(goal[0], goal[1], "k*", ms=8)
            ax.set_aspect("equal")
            ax.set_title(f"type {kind} sketch ({'train' if is_train else 'test'})", fontsize=9)
            ax.tick_params(labelsize=7)
            if row == 0 and col == 0:
                ax.legend(fontsize=7, loc="best")
    fig.suptitle(
        "Top view (x, y in m): the cylinder (grey), rings every 5 cm from its surface (the metric's weight "
        "is exp(−s²/2ℓ²), ℓ = 15 cm), the goal (star)",
        fontsize=10,
    )
    common.save_figure(fig, path)


def write_outputs(result: VBCResult, out: Path) -> dict[str, Path]:
    histories = (({"policy": p}, history) for p, history in result.histories.items())
    return common.write_files(
        out,
        {
            "table_md": ("vbc_table.md", format_table(result)),
            "table_csv": ("vbc_table.csv", result.table.to_csv),
            "per_demo_csv": ("vbc_per_demo.csv", per_demo_rows(result)),
            "theta_csv": ("vbc_theta.csv", theta_rows(result)),
            "history_csv": ("vbc_history.csv", common.history_rows(histories, ("failed_plans", "wall_time"))),
            "fig6_png": ("vbc_fig6.png", lambda path: plot_fig6(path, result)),
            "sketches_png": ("vbc_sketches.png", lambda path: plot_sketches(path, result)),
        },
    )


main = common.ExperimentCLI(__doc__, VBCConfig(), QUICK, DEFAULT_OUT, run, write_outputs, format_table).main


if __name__ == "__main__":
    sys.exit(main())
