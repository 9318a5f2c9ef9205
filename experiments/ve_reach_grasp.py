r"""V-E of the paper: learn a combined reach-and-grasp motion from grasp points only, then recalibrate.

    python -m experiments.ve_reach_grasp              # 2 concepts x 4 objects x 5 placements,
                                                      # 2 x 2 x 70 generations
    python -m experiments.ve_reach_grasp --quick      # 2 concepts x 4 objects x 2 placements, few generations
    python -m experiments.ve_reach_grasp --concept bulge   # one grasp concept only
    python -m experiments.ve_reach_grasp --concept bulge --surface-scale-factor 0.1 \
        --out results/experiments/ve_bulge_s01
    python -m experiments.ve_reach_grasp --upward 1 --out results/experiments/ve_upward1   # a milder change

Setup (paper V-E; choices the paper leaves open are ours):

* Objects: four rotationally symmetric objects, 60 cm tall, standing upright on the base plane
  in front of the arm (``GraspObject`` profiles sampled every 2 cm): a bottle (body radius 4.5 cm,
  neck 1.8 cm from 36 cm up, centre of mass at 22 cm), a vase (bulge 4.8 cm at 22 cm, neck 2.4 cm
  at 40 cm, lip; centre of mass 26 cm), a waisted cylinder (5 cm, waist 3 cm at 27 cm; centre of
  mass 31 cm) and a gourd (3 cm, a bulb of 5 cm at 24 cm; centre of mass 30 cm).  Each placement:
  base at x ∈ [0.74, 0.86] m, y ∈ [−0.2, 0.2] m.
* Context: start = a pre-grasp configuration (damped-least-squares IK) with the palm 15 cm in
  front of the object's axis at a random height in [0.30, 0.45] m and the hand horizontal towards
  it; ``goal=None`` with ``grasp_object`` — the terminal grasp potential alone decides where the
  hand ends.  The object is also a capped ``Cylinder`` obstacle of its widest radius for the arm's
  key points (upper arm, elbow, forearm, wrist) but not the hand (palm, fingertip):
  ``PlannerOptions.collision_key_points``.
* Teachers (``TEACHERS``, one learning experiment each on the same placements): a grasp concept is
  a hidden grasp potential of the planner's own family, minimized over the object's height
  *without* the arm (so the demos do not depend on the approach motion or the planner).
  ``narrow``: centre pull 20, end barriers 10, surface scale 0.05, α = (2, 0, 0) on (width, slope,
  curvature) — "the narrow section closest to the centre of mass"; heights bottle 34.7 cm (just
  below the neck), vase 34.8 cm (below the neck), waisted cylinder 27.7 cm (the waist), gourd
  33.2 cm (above the bulb); its other local minima along [0.15, 0.5] m (vase 17.3 cm, gourd
  19.3 cm) lie below every start.  ``bulge`` (the paper's concept): centre pull 2, end barriers 10,
  surface scale 0.1, α = (−1, 0, 0) — a *negative* width α, "the wide section near the centre of
  mass"; heights bottle 23.6 cm (the body), vase 25.7 cm, waisted cylinder 33.1 cm (above the
  waist), gourd 27.0 cm (on the bulb's flank towards the centre of mass), each wider than the
  object at its centre of mass; one minimum per object.  With α_w < 0 the surface term
  (e^{αᵀf} − 1) e^{−β/2 (z − z_c)²} is a well centred on the centre of mass whose depth grows with
  the width, so it pulls the grasp *towards* a bulge but never onto its crest (its window,
  ``PlannerOptions.grasp_surface_length`` = 0.1 m, is wider than the bulges).
  Demo = ``GraspPointDemo`` at the teacher's height on the axis plus 3 mm isotropic noise
  (``--noise``).
* θ (d = 6): ``grasp_center``, ``grasp_ends``, ``grasp_surface_scale``, ``grasp_surface/{width,
  width_slope, width_curvature}``; every other weight at its registry default, except the axis pull
  ``grasp_axis`` fixed at 3000 (the default 100 leaves the palm 3-4 cm short of the axis against
  the arm's posture costs).  ``grasp_surface_scale`` is encoded with factor 0.01 instead of the
  registry's 2 (``ScaledParameterSpace``): with 2, the surface cost at θ = 5 is ~300× the
  centre-of-mass pull and the useful range is θ ≈ 0.01-0.5.  The three α entries are *signed*
  (the paper's α ∈ ℝ³; the registry's |θ| × 0.2 keeps α ≥ 0): α = 0.5 (|θ| − 5), so θ = 5 is
  α = 0 and the domain [0, 10] covers α ∈ [−2.5, 2.5] (α < −2.5 has no θ: the tuner plans |θ|).
  Every other entry is |θ| × factor as in the paper.
* Loss: ``GraspPointImitation`` (palm at t = T to the demonstrated point, metres); failed plans
  cost 1.0.  Tuner defaults (domain [0, 10], x0 ~ U, σ0 = 2, λ = 9, anchored warm starts).
* Split: per object 3 placements train, 2 held out (12 / 8 demos).
* System change: a fixed extra terminal potential ``k (H − z)`` on the palm height along the
  object's axis (``--upward`` k = 3.0 per metre; an upward push, e.g. a mis-calibrated
  gravity compensation), added by ``UpwardPotentialOptimizer`` (``experiments/sketch_helpers.py``).
  The learned θ is evaluated under the changed system, then the tuner is run again on the same
  demos under the changed system (a fresh random start) — the recalibration.

Outputs in ``--out`` (default ``results/experiments/ve``): ``ve_table.md`` (also printed),
``ve_table.csv`` (per concept, phase and set: mean / max grasp-point error, height error, horizontal
error), ``ve_per_demo.csv`` (every plan's final palm height and errors), ``ve_theta.csv`` (θ and raw
weights), ``ve_history.csv`` and ``ve_grasp.png`` (Fig. 8-like grasp potentials + errors, one row per
concept).
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dlmioc_ros.learning import (
    CompositeLoss,
    GraspPointDemo,
    GraspPointImitation,
    PlannerSpec,
    Tuner,
    TunerOptions,
    WeightedTerm,
    random_policy,
)
from dlmioc_ros.planning import Cylinder, CostWeights, GraspObject, PlannerOptions, PlanningContext
from experiments import common
from experiments.sketch_helpers import (
    ScaledParameterSpace,
    UpwardPlannerSpec,
    grasp_height_cost,
    pre_grasp_configuration,
)

DEFAULT_OUT = Path("results/experiments/ve")
HEIGHT = 0.6
ARM_KEY_POINTS = ("lwr_upper_arm_mid", "lwr_elbow", "lwr_forearm_mid", "lwr_wrist")
EXPOSED = (
    "grasp_center",
    "grasp_ends",
    "grasp_surface_scale",
    "grasp_surface/width",
    "grasp_surface/width_slope",
    "grasp_surface/width_curvature",
)
SURFACE = ("grasp_surface/width", "grasp_surface/width_slope", "grasp_surface/width_curvature")
# α = ALPHA_FACTOR (|θ| − 5): θ ∈ [0, 10] covers α ∈ [−2.5, 2.5] (ScaledParameterSpace, signed).
ALPHA_FACTOR = 0.5
FACTORS = {"grasp_surface_scale": 0.01, **{name: ALPHA_FACTOR for name in SURFACE}}
FIXED_RAW = {"grasp_axis": 3000.0}


@dataclass(frozen=True)
class Concept:
    """A grasp concept: the teacher's hidden grasp potential (raw weights)."""

    description: str
    raw: dict


TEACHERS: dict[str, Concept] = {
    "narrow": Concept(
        "the narrow section closest to the centre of mass",
        {
            "grasp_center": 20.0,
            "grasp_ends": 10.0,
            "grasp_surface_scale": 0.05,
            "grasp_surface": (2.0, 0.0, 0.0),
        },
    ),
    # α_w < 0: the surface term is a well around the centre of mass, deeper where the object is wider.
    "bulge": Concept(
        "the wide section (bulge) near the centre of mass",
        {
            "grasp_center": 2.0,
            "grasp_ends": 10.0,
            "grasp_surface_scale": 0.1,
            "grasp_surface": (-1.0, 0.0, 0.0),
        },
    ),
}
TEACHER_RAW = TEACHERS["narrow"].raw  # the original V-E teacher
FAILURE_PENALTY = 1.0
PHASES = ("random", "teacher θ*", "learned", "learned, system changed", "recalibrated")
SETS = ("train", "test")

_Z = np.linspace(0.0, HEIGHT, 31)


def _bump(c: float, s: float) -> np.ndarray:
    return np.exp(-0.5 * ((_Z - c) / s) ** 2)


def _step(c: float, s: float) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-(_Z - c) / s))


# name -> (profile radii at _Z, centre-of-mass height)
OBJECTS: dict[str, tuple[np.ndarray, float]] = {
    "bottle": (0.045 - 0.027 * _step(0.36, 0.02), 0.22),
    "vase": (0.032 + 0.016 * _bump(0.22, 0.07) - 0.008 * _bump(0.40, 0.04) + 0.008 * _bump(0.56, 0.04), 0.26),
    "waisted cylinder": (0.05 - 0.02 * _bump(0.27, 0.05), 0.31),
    # A distinct bulge 6 cm below the centre of mass (for the bulge concept; the others' wide
    # sections are flat or within 4 cm of their centres of mass).
    "gourd": (0.03 + 0.02 * _bump(0.24, 0.035), 0.30),
}


@dataclass(frozen=True)
class VEConfig:
    """Settings of one run (defaults: the full experiment)."""

    train_per_object: int = 3
    test_per_object: int = 2
    horizon: int = common.flag(15, "planner horizon T")
    duration: float = 2.0
    noise: float = common.flag(0.003, "grasp-point demo noise in m")
    upward: float = common.flag(3.0, "slope k of the added upward potential")
    generations: int = common.flag(70, "CMA generations per learning run")
    workers: int = common.flag(2, "planner processes, 1 = in-process")
    concepts: tuple[str, ...] = common.flag(
        tuple(TEACHERS),
        f"grasp concepts to learn, of {', '.join(TEACHERS)}, repeatable",
        names=("--concept",),
    )
    surface_scale_factor: float = common.flag(
        FACTORS["grasp_surface_scale"], "θ factor of grasp_surface_scale (the registry's is 2)"
    )

    def __post_init__(self) -> None:
        unknown = [c for c in self.concepts if c not in TEACHERS]
        if unknown or not self.concepts:
            raise ValueError(f"unknown grasp concepts {unknown}; known: {list(TEACHERS)}")


QUICK = VEConfig(train_per_object=1, test_per_object=1, generations=8)


@dataclass
class VEResult:
    """One grasp concept's experiment (demos, learning, system change, recalibration)."""

    config: VEConfig
    concept: str
    space: ScaledParameterSpace
    thetas: dict[str, np.ndarray]
    teacher_heights: dict[str, float]
    errors: dict[tuple[str, str], dict[str, np.ndarray]]
    histories: dict[str, tuple]
    demos: dict[str, dict[str, GraspPointDemo]]
    truth: dict[str, np.ndarray]
    elapsed: float
    learn_seconds: dict[str, float]

    def mean_error(self, phase: str, demo_set: str, kind: str = "error") -> float:
        """Mean over the set's demos of ``error`` (to the demo point) or ``truth`` (to the
        teacher's noise-free point), metres."""
        return float(np.mean(self.errors[(phase, demo_set)][kind]))

    def noise_floor(self, demo_set: str) -> float:
        """Mean distance of the demo points from the teacher's noise-free points (metres): the
        error to the demo point of a plan that hits the noise-free point exactly."""
        return float(
            np.mean([np.linalg.norm(d.point - self.truth[k]) for k, d in self.demos[demo_set].items()])
        )

    def claims(self) -> dict[str, bool]:
        out = {}
        for s in SETS:
            out[f"learned beats random on {s}"] = self.mean_error("learned", s) < self.mean_error("random", s)
            out[f"system change raises the error on {s}"] = self.mean_error(
                "learned, system changed", s
            ) > self.mean_error("learned", s)
            out[f"recalibration lowers it again on {s}"] = self.mean_error(
                "recalibrated", s
            ) < self.mean_error("learned, system changed", s)
            out[f"learned within 5 mm of the teacher's point on {s}"] = (
                self.mean_error("learned", s, "truth") < 0.005
            )
            out[f"recalibrated within 5 mm of the teacher's point on {s}"] = (
                self.mean_error("recalibrated", s, "truth") < 0.005
            )
        return out


@dataclass
class VERun:
    """Every concept's ``VEResult`` of one run (same seed, so the same placements and noise)."""

    config: VEConfig
    results: dict[str, VEResult]
    elapsed: float

    def __getitem__(self, concept: str) -> VEResult:
        return self.results[concept]


# ---------------------------------------------------------------------- scene, teacher, demos
def make_space(joint_names, surface_scale_factor: float | None = None) -> ScaledParameterSpace:
    factors = dict(FACTORS)
    if surface_scale_factor is not None:
        factors["grasp_surface_scale"] = surface_scale_factor
    return ScaledParameterSpace(joint_names, EXPOSED, defaults=FIXED_RAW, factors=factors, signed=SURFACE)


def teacher_weights(space: ScaledParameterSpace, concept: str = "narrow") -> CostWeights:
    base = space.decode(space.default_theta())
    raw = dict(TEACHERS[concept].raw)
    surface = np.asarray(raw.pop("grasp_surface"), dtype=float)
    return replace(base, grasp_surface=surface, **raw)


def teacher_theta(space: ScaledParameterSpace, concept: str = "narrow") -> np.ndarray:
    """θ of the teacher's potential in this encoding."""
    raw = {k: v for k, v in TEACHERS[concept].raw.items() if k != "grasp_surface"}
    raw.update(zip(SURFACE, TEACHERS[concept].raw["grasp_surface"]))
    return space.encode(raw)


def grasp_object(name: str, base: np.ndarray) -> GraspObject:
    radii, com = OBJECTS[name]
    return GraspObject(
        base=base,
        axis=[0.0, 0.0, 1.0],
        height=HEIGHT,
        profile_heights=_Z,
        profile_radii=radii,
        center_of_mass_height=com,
    )


def teacher_height(
    model, options: PlannerOptions, space: ScaledParameterSpace, name: str, concept: str = "narrow"
) -> float:
    """Where the teacher's potential g*(z) is lowest along the object (5 mm margin at the ends)."""
    obj = grasp_object(name, np.zeros(3))
    context = PlanningContext(q_start=np.asarray(model.default_posture), goal=None, grasp_object=obj)
    heights = np.linspace(0.005, HEIGHT - 0.005, 1181)
    g = grasp_height_cost(model, options, context, teacher_weights(space, concept), heights)
    return float(heights[np.argmin(g)])


def draw_context(name: str, rng: np.random.Generator, model, optimizer, space) -> PlanningContext | None:
    base = np.array([rng.uniform(0.74, 0.86), rng.uniform(-0.2, 0.2), 0.0])
    obj = grasp_object(name, base)
    radii, _ = OBJECTS[name]
    direction = np.array([base[0], base[1], 0.0]) / np.linalg.norm(base[:2])
    start = base - 0.15 * direction + [0.0, 0.0, rng.uniform(0.30, 0.45)]
    q_start = pre_grasp_configuration(model, start, direction)
    if q_start is None:
        return None
    obstacle = Cylinder(
        center=base + [0.0, 0.0, HEIGHT / 2],
        axis=[0.0, 0.0, 1.0],
        radius=float(radii.max()),
        half_length=HEIGHT / 2,
    )
    context = PlanningContext(q_start=q_start, goal=None, obstacles=(obstacle,), grasp_object=obj)
    # Drop placements the planner cannot handle at all (start in collision, solver failure at θ = 5).
    if not optimizer.solve(context, space.decode(np.full(space.dim, 5.0))).success:
        return None
    return context


def make_demos(
    config: VEConfig, rng: np.random.Generator, model, optimizer, space, heights: dict[str, float]
) -> tuple[dict[str, dict[str, GraspPointDemo]], dict[str, np.ndarray]]:
    """Train / test grasp-point demos per object and the noise-free teacher points by demo key."""
    demos: dict[str, dict[str, GraspPointDemo]] = {"train": {}, "test": {}}
    truth: dict[str, np.ndarray] = {}
    for name in OBJECTS:
        for demo_set, count in (("train", config.train_per_object), ("test", config.test_per_object)):
            made = 0
            while made < count:
                context = draw_context(name, rng, model, optimizer, space)
                if context is None:
                    continue
                point = context.grasp_object.base + heights[name] * context.grasp_object.axis
                key = f"{name.split()[0]}-{demo_set}{made}"
                demos[demo_set][key] = GraspPointDemo(
                    context=context,
                    point=point + rng.normal(scale=config.noise, size=3),
                    label=f"{name} placement {made} ({demo_set})",
                )
                truth[key] = point
                made += 1
    return demos, truth


def loss() -> CompositeLoss:
    return CompositeLoss((WeightedTerm(GraspPointImitation()),), failure_penalty=FAILURE_PENALTY)


# ---------------------------------------------------------------------- the experiment
def grasp_errors(
    results, demos: dict[str, GraspPointDemo], truth: dict[str, np.ndarray], model
) -> dict[str, np.ndarray]:
    """Per demo: distance to the demo point, |height error| and horizontal error to the teacher's
    noise-free point (metres), and success."""
    out = {"error": [], "truth": [], "height": [], "horizontal": [], "success": [], "z": []}
    for (key, demo), res in zip(demos.items(), results):
        if res.trajectory is None:
            palm = np.full(3, np.nan)
        else:
            palm = model.end_effector_positions(res.trajectory)[-1]
        obj = demo.context.grasp_object
        rel = palm - truth[key]
        dz = float(rel @ obj.axis)
        out["error"].append(float(np.linalg.norm(palm - demo.point)) if res.success else FAILURE_PENALTY)
        out["truth"].append(float(np.linalg.norm(rel)) if res.success else FAILURE_PENALTY)
        out["height"].append(abs(dz))
        out["horizontal"].append(float(np.linalg.norm(rel - dz * obj.axis)))
        out["success"].append(bool(res.success))
        out["z"].append(float((palm - obj.base) @ obj.axis))
    return {k: np.asarray(v) for k, v in out.items()}


def _learn(space, evaluator, model, demos, rng, generations):
    t0 = time.perf_counter()
    tuner = Tuner(space, loss(), evaluator, model=model, rng=rng, options=TunerOptions(), demos=demos)
    result = tuner.run(max_generations=generations)
    return result, time.perf_counter() - t0


def run(config: VEConfig, seed: int, *, log=print) -> VERun:
    """Every concept of ``config.concepts``, each with the same seed (same placements, noise, random θ)."""
    start = time.perf_counter()
    results = {}
    for concept in config.concepts:
        log(f"concept {concept!r}: {TEACHERS[concept].description}")
        results[concept] = run_concept(config, seed, concept, log=log)
    return VERun(config, results, time.perf_counter() - start)


def run_concept(config: VEConfig, seed: int, concept: str = "narrow", *, log=print) -> VEResult:
    start = time.perf_counter()
    options = PlannerOptions(
        horizon=config.horizon, duration=config.duration, collision_key_points=ARM_KEY_POINTS
    )
    spec = PlannerSpec.bundled_lwr(options)
    model = spec.build_model()
    optimizer = spec.build_optimizer()
    space = make_space(model.joint_names, config.surface_scale_factor)
    root = np.random.default_rng(seed)
    heights = {name: teacher_height(model, options, space, name, concept) for name in OBJECTS}
    demos, truth = make_demos(
        config, np.random.default_rng(root.integers(2**63)), model, optimizer, space, heights
    )
    log(
        "teacher grasp heights: "
        + ", ".join(f"{n} {100 * z:.1f} cm" for n, z in heights.items())
        + f"; {sum(len(d) for d in demos.values())} demos ready ({time.perf_counter() - start:.1f} s)"
    )
    thetas: dict[str, np.ndarray] = {
        "random": random_policy(space, np.random.default_rng(root.integers(2**63))),
        "teacher θ*": teacher_theta(space, concept),
    }
    errors: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    histories: dict[str, tuple] = {}
    learn_seconds: dict[str, float] = {}

    def evaluate(phase: str, theta: np.ndarray, evaluator) -> None:
        for s in SETS:
            results = common.plan_all(evaluator, space, theta, [d.context for d in demos[s].values()])
            errors[(phase, s)] = grasp_errors(results, demos[s], truth, model)

    learn_rng, recal_rng = (np.random.default_rng(root.integers(2**63)) for _ in range(2))
    evaluator = common.make_evaluator(spec, config.workers, in_process_up_to=1)
    try:
        result, learn_seconds["learned"] = _learn(
            space, evaluator, model, demos["train"], learn_rng, config.generations
        )
        thetas["learned"], histories["learned"] = result.theta, result.history
        for phase in ("random", "teacher θ*", "learned"):
            evaluate(phase, thetas[phase], evaluator)
    finally:
        evaluator.close()
    log(
        f"learned: train error {1000 * np.mean(errors[('learned', 'train')]['error']):.1f} mm, test "
        f"{1000 * np.mean(errors[('learned', 'test')]['error']):.1f} mm ({learn_seconds['learned']:.0f} s)"
    )
    changed = common.make_evaluator(
        UpwardPlannerSpec.from_spec(spec, config.upward), config.workers, in_process_up_to=1
    )
    try:
        evaluate("learned, system changed", thetas["learned"], changed)
        result, learn_seconds["recalibrated"] = _learn(
            space, changed, model, demos["train"], recal_rng, config.generations
        )
        thetas["recalibrated"], histories["recalibrated"] = result.theta, result.history
        evaluate("recalibrated", thetas["recalibrated"], changed)
    finally:
        changed.close()
    log(
        f"recalibrated: train error {1000 * np.mean(errors[('recalibrated', 'train')]['error']):.1f} mm, "
        f"test {1000 * np.mean(errors[('recalibrated', 'test')]['error']):.1f} mm "
        f"({learn_seconds['recalibrated']:.0f} s)"
    )
    return VEResult(
        config,
        concept,
        space,
        thetas,
        heights,
        errors,
        histories,
        demos,
        truth,
        time.perf_counter() - start,
        learn_seconds,
    )


# ---------------------------------------------------------------------- reporting
def table_rows(result: VEResult) -> list[dict[str, object]]:
    rows = []
    for phase in PHASES:
        for s in SETS:
            e = result.errors[(phase, s)]
            rows.append(
                {
                    "concept": result.concept,
                    "phase": phase,
                    "set": s,
                    "demos": len(e["error"]),
                    "failed": int(np.sum(~e["success"])),
                    "error_mm": 1000 * float(np.mean(e["error"])),
                    "max_error_mm": 1000 * float(np.max(e["error"])),
                    "teacher_point_error_mm": 1000 * float(np.mean(e["truth"])),
                    "height_error_mm": 1000 * float(np.mean(e["height"])),
                    "horizontal_error_mm": 1000 * float(np.mean(e["horizontal"])),
                }
            )
    return rows


def format_concept(result: VEResult) -> str:
    concept = TEACHERS[result.concept]
    lines = [
        f"## Concept {result.concept!r}: {concept.description} (run {result.elapsed:.0f} s)",
        "",
        "error = distance of the palm at t = T to the demonstrated grasp point "
        "(what the loss measures; it includes the demo noise: a plan ending exactly at the teacher's point "
        f"scores {1000 * result.noise_floor('train'):.1f} (train) / {1000 * result.noise_floor('test'):.1f} "
        "(test)); to teacher = distance to the teacher's noise-free point, "
        "split into height and horizontal parts. Means over demos, mm.",
        "",
    ]
    body = [
        [
            r["phase"],
            r["set"],
            f"{r['error_mm']:.1f}",
            f"{r['max_error_mm']:.1f}",
            f"{r['teacher_point_error_mm']:.1f}",
            f"{r['height_error_mm']:.1f}",
            f"{r['horizontal_error_mm']:.1f}",
            str(r["failed"]),
        ]
        for r in table_rows(result)
    ]
    header = ["policy / system", "set", "error", "max error", "to teacher", "height", "horizontal", "failed"]
    lines += [
        common.markdown_table(header, body, align="llrrrrrr"),
        "",
        "Teacher grasp heights: "
        + ", ".join(
            f"{n} {100 * z:.1f} cm (centre of mass {100 * OBJECTS[n][1]:.0f} cm)"
            for n, z in result.teacher_heights.items()
        ),
        "",
    ]
    theta_rows = [
        [p, *(f"{v:.4g}" for v in result.space.exposed_raw(result.thetas[p]))]
        for p in ("random", "teacher θ*", "learned", "recalibrated")
    ]
    lines += [
        f"Raw grasp weights (|θ| × factor; α = {ALPHA_FACTOR:g} (|θ| − 5)):",
        "",
        common.markdown_table(["policy", *result.space.names], theta_rows),
        "",
        "Claims:",
        "",
    ]
    lines += [f"- {name}: {'yes' if ok else 'NO'}" for name, ok in result.claims().items()]
    lines += ["", "Learning time: " + ", ".join(f"{p} {s:.0f} s" for p, s in result.learn_seconds.items())]
    return "\n".join(lines) + "\n"


def format_table(run_: VERun) -> str:
    cfg = run_.config
    header = (
        f"V-E — {len(OBJECTS)} objects × {cfg.train_per_object + cfg.test_per_object} placements "
        f"({cfg.train_per_object} train / {cfg.test_per_object} test per object), T = {cfg.horizon}, "
        f"{cfg.generations} generations per learning run, demo noise {1000 * cfg.noise:g} mm, upward "
        f"potential k = {cfg.upward:g}, concepts {', '.join(run_.results)}, grasp_surface_scale factor "
        f"{cfg.surface_scale_factor:g}, run {run_.elapsed:.0f} s\n"
    )
    return "\n".join([header, *(format_concept(r) for r in run_.results.values())])


def per_demo_rows(run_: VERun) -> list[dict[str, object]]:
    rows = []
    for result in run_.results.values():
        for (phase, demo_set), e in result.errors.items():
            for i, (key, demo) in enumerate(result.demos[demo_set].items()):
                obj = demo.context.grasp_object
                rows.append(
                    {
                        "concept": result.concept,
                        "phase": phase,
                        "set": demo_set,
                        "demo": key,
                        "palm_height_m": e["z"][i],
                        "teacher_height_m": float((result.truth[key] - obj.base) @ obj.axis),
                        "error_m": e["error"][i],
                        "teacher_point_error_m": e["truth"][i],
                        "success": int(e["success"][i]),
                    }
                )
    return rows


def theta_rows(run_: VERun) -> list[dict[str, object]]:
    rows = []
    for result in run_.results.values():
        names = result.space.names
        for p, theta in result.thetas.items():
            raw = result.space.exposed_raw(theta).tolist()
            rows.append(
                {
                    "concept": result.concept,
                    "policy": p,
                    **{f"theta:{n}": v for n, v in zip(names, np.abs(theta).tolist())},
                    **{f"raw:{n}": v for n, v in zip(names, raw)},
                }
            )
    return rows


def plot(path: Path, run_: VERun) -> None:
    """Per concept a row; per object (Fig. 8-like): half profile, teacher / learned / recalibrated
    potentials g(z) (each scaled to [0, 1] over 12-48 cm), centre of mass, teacher height and
    planned heights; last column: error bars."""
    from dlmioc_ros.robot import default_lwr_model

    model = default_lwr_model()
    options = PlannerOptions(horizon=run_.config.horizon, collision_key_points=ARM_KEY_POINTS)
    rows, cols = len(run_.results), len(OBJECTS) + 1
    fig = common.new_figure((3.6 * cols, 4.4 * rows), dpi=90)
    heights = np.linspace(0.005, HEIGHT - 0.005, 400)
    for row, result in enumerate(run_.results.values()):
        space = result.space
        for i, name in enumerate(OBJECTS):
            ax = fig.add_subplot(rows, cols, row * cols + i + 1)
            radii, com = OBJECTS[name]
            ax.fill_betweenx(
                _Z,
                0,
                radii / max(r.max() for r, _ in OBJECTS.values()),
                color="0.85",
                label="profile r(z) / max r",
            )
            obj = grasp_object(name, np.zeros(3))
            context = PlanningContext(q_start=np.asarray(model.default_posture), goal=None, grasp_object=obj)
            for label, weights, color in (
                ("teacher g*", teacher_weights(space, result.concept), "k"),
                ("learned g", space.decode(result.thetas["learned"]), "tab:red"),
                ("recalibrated g (+ k(H−z))", space.decode(result.thetas["recalibrated"]), "tab:green"),
            ):
                g = grasp_height_cost(model, options, context, weights, heights)
                if color == "tab:green":
                    g = g + result.config.upward * (HEIGHT - heights)
                inner = (heights > 0.12) & (heights < HEIGHT - 0.12)  # the end barriers would swamp the scale
                g = np.clip((g - g[inner].min()) / max(g[inner].max() - g[inner].min(), 1e-12), 0.0, 1.0)
                ax.plot(g, heights, color=color, lw=1.3, label=label)
            ax.axhline(com, color="tab:blue", ls=":", label="centre of mass")
            ax.axhline(result.teacher_heights[name], color="k", ls="--", lw=0.8, label="teacher height")
            prefix = name.split()[0]
            for phase, color, marker in (
                ("learned", "tab:red", "o"),
                ("learned, system changed", "tab:orange", "x"),
                ("recalibrated", "tab:green", "s"),
            ):
                zs = [
                    z
                    for s in SETS
                    for key, z in zip(result.demos[s], result.errors[(phase, s)]["z"])
                    if key.startswith(prefix + "-")
                ]
                ax.scatter(
                    np.full(len(zs), 1.05),
                    zs,
                    color=color,
                    marker=marker,
                    s=18,
                    label=f"planned palm height: {phase}",
                )
            ax.set_xlim(0, 1.12)
            ax.set_ylim(0.12, 0.48)
            ax.set_xlabel("normalized")
            if i == 0:
                ax.set_ylabel(f"{result.concept!r}: height along the axis (m)")
            ax.set_title(f"{name} — {result.concept}", fontsize=10)
            if i == 0 and row == 0:
                ax.legend(fontsize=6, loc="upper right")
        ax = fig.add_subplot(rows, cols, row * cols + cols)
        width = 0.38
        for k, s in enumerate(SETS):
            values = [1000 * result.mean_error(p, s) for p in PHASES]
            ax.bar(np.arange(len(PHASES)) + (k - 0.5) * width, values, width, label=f"{s}: to the demo point")
            truth = [1000 * result.mean_error(p, s, "truth") for p in PHASES]
            ax.scatter(
                np.arange(len(PHASES)) + (k - 0.5) * width,
                truth,
                color="k",
                marker="_",
                s=120,
                zorder=3,
                label="to the teacher's point" if k == 0 else None,
            )
        ax.axhline(
            1000 * result.noise_floor("train"), color="0.4", ls=":", lw=1, label="demo noise (mean distance)"
        )
        ax.set_xticks(np.arange(len(PHASES)))
        ax.set_xticklabels(
            ["random", "teacher θ*", "learned", "learned,\nchanged", "recali-\nbrated"], fontsize=8
        )
        ax.set_yscale("log")
        ax.set_ylabel("grasp-point error (mm, log)")
        ax.set_title(f"mean grasp-point error — {result.concept}", fontsize=10)
        ax.legend(fontsize=7)
        ax.grid(True, axis="y", alpha=0.3)
    common.save_figure(fig, path)


def write_outputs(run_: VERun, out: Path) -> dict[str, Path]:
    histories = (
        ({"concept": result.concept, "run": run_name}, history)
        for result in run_.results.values()
        for run_name, history in result.histories.items()
    )
    return common.write_files(
        out,
        {
            "table_md": ("ve_table.md", format_table(run_)),
            "table_csv": ("ve_table.csv", [row for r in run_.results.values() for row in table_rows(r)]),
            "per_demo_csv": ("ve_per_demo.csv", per_demo_rows(run_)),
            "theta_csv": ("ve_theta.csv", theta_rows(run_)),
            "history_csv": ("ve_history.csv", common.history_rows(histories, ("failed_plans", "wall_time"))),
            "png": ("ve_grasp.png", lambda path: plot(path, run_)),
        },
    )


main = common.ExperimentCLI(__doc__, VEConfig(), QUICK, DEFAULT_OUT, run, write_outputs, format_table).main


if __name__ == "__main__":
    sys.exit(main())
