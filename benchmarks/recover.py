"""Ground-truth recovery: learn a hidden θ* back from demonstrations made with it.

    python benchmarks/recover.py                 # full, sketch and final-configuration variants
    python benchmarks/recover.py --quick         # a small, fast run (full demos only)
    python benchmarks/recover.py --variant full --json results/recover.json

Protocol (per variant):

1. θ* ~ U(1, 9)^d over the default 12 parameters (7 joint velocities, task velocity, radial and
   angular cylindrical-metric velocities, posture, terminal posture).  Weights near 0 are left
   out of θ* because a term that is off cannot be told apart from one that is nearly off.
2. Random reach contexts (start, position goal, one sphere beside the straight path), N for
   training and M held out; oracle plans with θ* (cold start).
3. Demos from the oracle plans:
   * ``full``: joint trajectories with 3× the plan's rows (equidistant along its joint path),
     white joint-angle noise on every sample scaled so that key points move 2 cm RMS
     (``--noise``; ``--correlation`` makes it temporally correlated), columns shuffled (they are
     mapped back by joint name);
   * ``sketch``: 12 end-effector points along the oracle trace, 1 cm isotropic noise;
   * ``final``: the oracle's final configuration, key points moved 2 cm RMS by joint noise.
4. Learn from a random start (x0 ~ U(0, 10)^d; ``--start oracle``: from θ* itself, a diagnostic of
   where the noisy demos pull the truth; σ0 = 2, Hansen's λ) on a process pool over the
   cores, with anchored warm starts (``TunerOptions.warm_start``), for ``--max-time`` tuner seconds.
5. Report the held-out loss of the learned θ (the tuner's best: the CMA mean with the lowest
   cold-start training loss) and of the final CMA mean, as ratios to the oracle θ*'s held-out loss
   (its plans are the noise-free oracle plans, so its loss is the demos' noise floor); the same for
   the random initial policy; plans and tuner seconds until the training loss first came within
   1.1× the oracle's; the RMS key-point distance of the learned plans from the oracle plans on the
   held-out contexts; the per-parameter error; and the ratio per held-out context (one context
   whose oracle plan lies next to a switch between local optima, e.g. the side the arm passes
   the sphere on, can dominate the mean).  ``--trace-means`` also scores every generation's CMA
   mean on the held-out contexts: the best any choice among the run's policies (selection by a
   criterion, early stopping) could have published.  Every held-out plan is cold-started.

Scale: the goal and obstacles are hard constraints, so scaling every weight together leaves the
plan unchanged (exactly, up to the fixed non-exposed weights: accelerations and the joint-limit
penalty).  θ is therefore compared after normalizing its scale: θ̂ is multiplied by the
least-squares factor s = ⟨θ̂, θ*⟩ / ⟨θ̂, θ̂⟩ before taking errors.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from dlmioc_ros.learning import (  # noqa: E402
    PlanJob,
    PlannerSpec,
    ProcessPoolEvaluator,
    SerialEvaluator,
    Tuner,
    evaluate_policies,
    imitation_loss,
)
from dlmioc_ros.learning.synthetic import (  # noqa: E402
    noisy_final_configuration_demo,
    noisy_joint_demo,
    random_reach_contexts,
    sketch_demo,
)
from dlmioc_ros.planning import ParameterSpace, PlannerOptions  # noqa: E402
from dlmioc_ros.training import TrainingConfig  # noqa: E402

VARIANTS = ("full", "sketch", "final")


@dataclass(frozen=True)
class Setup:
    train: int
    test: int
    horizon: int
    noise: float
    max_time: float
    max_generations: int | None
    workers: int
    seed: int
    warm_start: str = "anchored"
    correlation: float = 0.0
    restarts: str = "none"
    validation_share: float = 0.25
    validation_patience: int | None = None
    prior_weight: float = 0.0
    validation_min_demos: int = 16
    trace_means: bool = False
    start: str = "random"


def _make_demo(variant, model, context, trajectory, rng, noise, correlation):
    if variant == "full":
        return noisy_joint_demo(
            model, context, trajectory, rng, key_point_noise=noise, correlation=correlation
        )
    if variant == "sketch":
        return sketch_demo(model, context, trajectory, rng, points=12, noise=noise / 2)
    return noisy_final_configuration_demo(model, context, trajectory, rng, key_point_noise=noise)


def _oracle(model, space, evaluator, theta, rng, count):
    """``count`` contexts whose θ* plan succeeds, with those plans."""
    contexts, plans = [], []
    while len(contexts) < count:
        batch = random_reach_contexts(model, rng, count - len(contexts))
        jobs = [PlanJob(f"c{i}", 0, c, theta, space.decode(theta)) for i, c in enumerate(batch)]
        for context, result in zip(batch, evaluator.evaluate(jobs)):
            if result.success:
                contexts.append(context)
                plans.append(result.trajectory)
    return contexts, plans


def run_variant(variant: str, setup: Setup, evaluator, model) -> dict:
    rng = np.random.default_rng([setup.seed, VARIANTS.index(variant)])
    space = ParameterSpace(model.joint_names)
    theta_star = rng.uniform(1.0, 9.0, space.dim)
    contexts, plans = _oracle(model, space, evaluator, theta_star, rng, setup.train + setup.test)
    demos = {
        f"d{i:02d}": _make_demo(variant, model, c, p, rng, setup.noise, setup.correlation)
        for i, (c, p) in enumerate(zip(contexts, plans))
    }
    keys = list(demos)
    train = {k: demos[k] for k in keys[: setup.train]}
    test = {k: demos[k] for k in keys[setup.train :]}
    oracle_test_plans = plans[setup.train :]
    loss = imitation_loss()

    def losses(thetas, demo_set):
        reports, results = evaluate_policies(
            thetas, demo_set, space=space, loss=loss, model=model, evaluator=evaluator
        )
        return reports, results

    (oracle_train,), _ = losses([theta_star], train)
    (oracle_test,), _ = losses([theta_star], test)

    tuner = Tuner(
        space,
        loss,
        evaluator,
        model=model,
        rng=np.random.default_rng([setup.seed, 100 + VARIANTS.index(variant)]),
        # the session's option mapping (TrainingConfig.tuner_options) plus the benchmark's warm start
        options=replace(
            TrainingConfig(
                restarts=setup.restarts,
                validation_share=setup.validation_share,
                validation_min_demos=setup.validation_min_demos,
                prior_weight=setup.prior_weight,
            ).tuner_options(),
            warm_start=setup.warm_start,
        ),
        demos=train,
    )
    if setup.start == "oracle":
        # Diagnostic: the search starts at the truth (σ0 as usual); where the training demos pull
        # it is what their noise lets any training-loss search reach.
        tuner._start_cma(None, tuner.options.sigma0, theta_star.copy())
    x0 = np.abs(np.asarray(tuner.es.mean, dtype=float))  # the initial policy (random, or θ*)
    threshold = 1.1 * oracle_train.total
    reached: dict = {}
    means = [x0]  # the CMA mean each generation was sampled around (--trace-means)

    def watch(record):
        if not reached and record.best_so_far <= threshold:
            reached.update(
                generation=record.generation, evaluations=record.evaluations, elapsed=record.elapsed
            )
        if setup.trace_means:
            means.append(np.abs(np.asarray(tuner.es.mean, dtype=float)))
        return None

    started = time.perf_counter()
    result = tuner.run(
        max_time=setup.max_time,
        max_generations=setup.max_generations,
        validation_patience=setup.validation_patience,
        callback=watch,
    )
    wall = time.perf_counter() - started

    (learned_test, random_test, mean_test), results = losses([result.theta, x0, result.mean], test)
    (learned_train,), _ = losses([result.theta], train)
    trace: dict = {}
    if setup.trace_means:
        # Every generation's CMA mean on the held-out contexts: the best any choice among the
        # run's policies (selection, early stopping) could have published.
        mean_reports, _ = losses(means[: result.generations], test)
        ratios = [r.total / oracle_test.total for r in mean_reports]
        trace = {
            "heldout_ratio_of_means": ratios,
            "heldout_ratio_best_mean": min(ratios),
            "best_mean_generation": int(np.argmin(ratios)),
        }
    # Noise-free check: distance of the learned plans' key points from the oracle plans'.
    kp_err = []
    for res, oracle_plan in zip(results[0], oracle_test_plans):
        if res.success:
            d = model.key_point_positions(res.trajectory) - model.key_point_positions(oracle_plan)
            kp_err.append(float(np.sqrt(np.mean(np.sum(d**2, axis=2)))))
    theta_hat = result.theta
    scale = float(theta_hat @ theta_star / (theta_hat @ theta_hat))
    error = scale * theta_hat - theta_star
    return {
        "variant": variant,
        "seed": setup.seed,
        "train_demos": setup.train,
        "test_demos": setup.test,
        "dim": space.dim,
        "horizon": setup.horizon,
        "oracle_train_loss": oracle_train.total,
        "oracle_test_loss": oracle_test.total,
        "learned_train_loss": learned_train.total,
        "learned_test_loss": learned_test.total,
        "random_test_loss": random_test.total,
        "heldout_ratio": learned_test.total / oracle_test.total,
        "heldout_ratio_cma_mean": mean_test.total / oracle_test.total,
        # per held-out context: one context near a bifurcation of the plan can dominate the ratio
        "heldout_ratio_per_demo": {
            k: learned_test.per_demo[k].total / oracle_test.per_demo[k].total
            if oracle_test.per_demo[k].total > 0
            else math.nan
            for k in test
        },
        "random_heldout_ratio": random_test.total / oracle_test.total,
        "train_ratio": learned_train.total / oracle_train.total,
        "reached_1.1x": bool(reached),
        "evaluations_to_1.1x": reached.get("evaluations"),
        "seconds_to_1.1x": reached.get("elapsed"),
        "generations": result.generations,
        "validation_demos": len(result.validation_demos),
        "evaluations": result.evaluations,
        "failed_plans": result.failed_plans,
        "tuner_seconds": result.elapsed,
        "wall_seconds": wall,
        "heldout_failed_plans": learned_test.failures,
        "heldout_keypoint_rms_to_oracle_m": float(np.mean(kp_err)) if kp_err else math.nan,
        "scale": scale,
        "theta_star": dict(zip(space.names, theta_star.tolist())),
        "theta_learned_normalized": dict(zip(space.names, (scale * theta_hat).tolist())),
        "parameter_abs_error": dict(zip(space.names, np.abs(error).tolist())),
        "parameter_rms_error": float(np.sqrt(np.mean(error**2))),
        "random_start_rms_error": float(
            np.sqrt(np.mean((float(x0 @ theta_star / (x0 @ x0)) * x0 - theta_star) ** 2))
        ),
        **trace,
    }


def _fmt(value, spec):
    return "-" if value is None else format(value, spec)


def print_table(rows: list[dict]) -> None:
    header = (
        f"{'variant':<8}{'seed':>5}{'train':>6}{'test':>5}{'d':>4}{'oracle':>9}{'learned':>9}{'ratio':>7}{'r(mean)':>8}{'random':>8}"
        f"{'evals@1.1x':>11}{'s@1.1x':>8}{'gens':>6}{'evals':>7}{'fail':>6}"
        f"{'kp cm':>7}{'θ rms':>7}{'θ0 rms':>7}"
    )
    print(header)
    print("-" * len(header))
    for r in rows:
        print(
            f"{r['variant']:<8}{r['seed']:>5}{r['train_demos']:>6}{r['test_demos']:>5}{r['dim']:>4}{r['oracle_test_loss']:>9.4f}"
            f"{r['learned_test_loss']:>9.4f}{r['heldout_ratio']:>7.3f}{r['heldout_ratio_cma_mean']:>8.3f}"
            f"{r['random_heldout_ratio']:>8.2f}"
            f"{_fmt(r['evaluations_to_1.1x'], 'd'):>11}{_fmt(r['seconds_to_1.1x'], '.1f'):>8}"
            f"{r['generations']:>6}"
            f"{r['evaluations']:>7}{r['failed_plans']:>6}{100 * r['heldout_keypoint_rms_to_oracle_m']:>7.2f}"
            f"{r['parameter_rms_error']:>7.2f}{r['random_start_rms_error']:>7.2f}"
        )
    for variant in dict.fromkeys(r["variant"] for r in rows):
        ratios = [r["heldout_ratio"] for r in rows if r["variant"] == variant]
        if len(ratios) > 1:
            print(
                f"{variant}: held-out ratio over {len(ratios)} seeds: median {np.median(ratios):.3f}, "
                f"min {min(ratios):.3f}, max {max(ratios):.3f}"
            )
    print(
        "\nloss columns: held-out mean loss per demo (oracle = θ*, learned = best θ); "
        "ratio = learned / oracle;"
    )
    print("r(mean) = the same for the final CMA mean; random = initial random policy / oracle;")
    print(
        "evals@1.1x, s@1.1x = plans and tuner seconds until the training loss was within 1.1x the oracle's;"
    )
    print("kp cm = RMS key-point distance of learned plans to the noise-free")
    print(
        "oracle plans on held-out contexts; θ rms = RMS error of the scale-normalized θ "
        "(θ0: the random start)."
    )
    for r in rows:
        per_demo = " ".join(f"{v:.2f}" for v in r["heldout_ratio_per_demo"].values())
        print(f"\n{r['variant']} (seed {r['seed']}): held-out ratio per context: {per_demo}")
        if "heldout_ratio_best_mean" in r:
            print(
                f"  best CMA mean of the run on the held-out contexts: {r['heldout_ratio_best_mean']:.3f} "
                f"(generation {r['best_mean_generation']})"
            )
        print(f"  per-parameter |s·θ̂ − θ*| (s = {r['scale']:.3f})")
        for name in r["theta_star"]:
            print(
                f"  {name:<28} θ* {r['theta_star'][name]:6.2f}   s·θ̂ "
                f"{r['theta_learned_normalized'][name]:6.2f}   err {r['parameter_abs_error'][name]:5.2f}"
            )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variant", choices=(*VARIANTS, "all"), default="all")
    parser.add_argument(
        "--quick", action="store_true", help="small run: 6 + 4 demos, T = 12, 20 s, full demos only"
    )
    parser.add_argument("--train", type=int, default=8)
    parser.add_argument("--test", type=int, default=8)
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--noise", type=float, default=0.02, help="key-point noise of the demos in metres")
    parser.add_argument("--max-time", type=float, default=60.0, help="tuner seconds per variant")
    parser.add_argument("--max-generations", type=int, default=None)
    parser.add_argument(
        "--workers", type=int, default=None, help="process-pool size (default: all cores; 0 = serial)"
    )
    parser.add_argument("--seed", type=int, nargs="+", default=[1], help="one run per seed and variant")
    parser.add_argument("--warm-start", choices=("anchored", "chained", "none"), default="anchored")
    parser.add_argument("--restarts", choices=("none", "ipop", "bipop"), default="none")
    parser.add_argument(
        "--validation-share",
        type=float,
        default=0.25,
        help="share of the training demos that validate θ before it is published (0 = none)",
    )
    parser.add_argument(
        "--validation-min-demos", type=int, default=16, help="validation starts at this many demos"
    )
    parser.add_argument(
        "--prior-weight", type=float, default=0.0, help="weak prior toward the default θ (0 = none)"
    )
    parser.add_argument(
        "--validation-patience",
        type=int,
        default=None,
        help="stop once the validated θ has not changed for this many generations",
    )
    parser.add_argument(
        "--trace-means",
        action="store_true",
        help="also score every generation's CMA mean on the held-out contexts (the best any "
        "selection among the run's policies could do; ~1 extra plan per held-out context and generation)",
    )
    parser.add_argument(
        "--correlation",
        type=float,
        default=0.0,
        help="noise correlation length of full demos as a fraction of the motion (0: white)",
    )
    parser.add_argument(
        "--start",
        choices=("random", "oracle"),
        default="random",
        help="where the search starts: x0 ~ U(0, 10) or, as a diagnostic, θ* itself",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the results to this file")
    args = parser.parse_args(argv)
    for name, low in (("train", 1), ("test", 1), ("horizon", 3), ("max_generations", 1), ("workers", 0)):
        value = getattr(args, name)
        if value is not None and value < low:
            parser.error(f"--{name.replace('_', '-')} must be >= {low}, got {value}")
    if not args.max_time > 0:
        parser.error(f"--max-time must be > 0, got {args.max_time}")
    if args.quick:
        args.train, args.test, args.horizon, args.max_time = 6, 4, 12, 20.0
        if args.variant == "all":
            args.variant = "full"
    workers = args.workers if args.workers is not None else len(os.sched_getaffinity(0))
    # every Setup field but workers and seed is a flag of the same name
    from_flags = {f.name: getattr(args, f.name) for f in fields(Setup) if f.name not in ("workers", "seed")}
    setups = [Setup(**from_flags, workers=workers, seed=seed) for seed in args.seed]
    options = PlannerOptions(horizon=args.horizon, duration=2.0)
    spec = PlannerSpec.bundled_lwr(options)
    model = spec.build_model()
    evaluator = (
        ProcessPoolEvaluator(spec, workers=workers)
        if workers > 0
        else SerialEvaluator(spec.build_optimizer())
    )
    variants = VARIANTS if args.variant == "all" else (args.variant,)
    rows = []
    try:
        for setup in setups:
            for variant in variants:
                rows.append(run_variant(variant, setup, evaluator, model))
    finally:
        evaluator.close()
    print_table(rows)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        setup = {k: v for k, v in vars(setups[0]).items() if k != "seed"} | {"seeds": args.seed}
        args.json.write_text(
            json.dumps({"benchmark": "recover", "setup": setup, "results": rows}, indent=2) + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
