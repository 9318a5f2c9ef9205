"""Advice that works: the whole life-long loop around one temporary demo, generation by generation.

    python benchmarks/advice.py [--bags DIR] [--seed 1 2 3] [--converge 15] [--after 8]
                                [--mode inprocess planners] [--json FILE]

1. A tuner converges on the bags (default: the bundled ``bags/sample``; the session's split and
   settings) for ``--converge`` generations; its published θ₀ plans the advice context (a fresh
   reach with a sphere obstacle) — the *original plan*.
2. The advice: that plan with its elbow raised in mid-motion (a joint-space bump, zero at both
   ends, within the joint limits), as a person would show "go higher here".
3. The reachable gap: L_adv(original plan) − L_adv*, where L_adv* is the lowest advice loss a direct
   CMA search over θ on the advice alone finds (``--search-plans`` cold plans, started at θ₀).
4. The advice enters with the session defaults (``temporary_weight``, ``temporary_half_life``); per
   generation the benchmark plans the context with the published θ (cold, as the live planner
   does) and reports the advice's own loss, the share of the gap closed, the key-point distance
   (cm) to the advice and to the original plan, and the published θ's permanent loss / before.
5. What the bound allows: the same CMA search for the lowest advice loss among θ whose permanent
   loss stays ≤ 3 × the pre-advice loss (``--bounded-generations``); its share of the gap is the
   most that the first two targets allow together ("reachable within 3×").

Modes: ``inprocess`` (one process plans) and ``planners`` (the tuner's evaluator sends every
plan to 2 planner node processes over ROS; needs the ROS wheels).  Both use the same seed, so their
tables must agree exactly (the evaluation contract).  Targets (issue 10): within 5 generations of
entering, ≥ 60 % of the gap closed; permanent loss ≤ 3 × the pre-advice loss while active; within 5
generations of the fade, the live plan back within 0.5 cm of the original plan.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import statistics
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import cma
import numpy as np

from dlmioc_ros.learning.timing import timed_context
from dlmioc_ros.learning import (
    Evaluator,
    JointTrajectoryDemo,
    PlanFeatures,
    PlanJob,
    PlannerSpec,
    SerialEvaluator,
    Tuner,
    evaluate_policies,
)
from dlmioc_ros.learning.losses import plan_distance
from dlmioc_ros.learning.synthetic import random_reach_contexts
from dlmioc_ros.planning import ParameterSpace, PlannerOptions, PlanningContext
from dlmioc_ros.training import TrainingConfig, build_loss, default_bag_path, open_tuner, split_for_session
from msg_adapters.bag_demos import load_bag_demos

TARGET_GAP, TARGET_REGRESSION, TARGET_RETURN_CM, WITHIN = 0.60, 3.0, 0.5, 5
# The "raise the elbow" bump: radians added at mid-motion (sin profile), LWR joint order.
BUMP = np.array([0.0, -0.15, 0.0, 0.22, 0.0, -0.10, 0.0])


@dataclass
class Setup:
    spec: PlannerSpec
    config: TrainingConfig
    train: dict
    context: PlanningContext
    seed: int
    bump: float = 1.0


def advice_trajectory(model, plan: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """The plan with a mid-motion bump (zero at both ends), clipped 0.02 rad inside the limits."""
    s = np.linspace(0.0, 1.0, plan.shape[0])[:, None]
    bumped = plan + scale * np.sin(np.pi * s) * BUMP[None, : plan.shape[1]]
    return np.clip(bumped, model.lower + 0.02, model.upper - 0.02)


def key_point_distance(model, a: np.ndarray, b: np.ndarray) -> float:
    """Mean time-aligned key-point distance (m) between two (T + 1, n) trajectories."""
    return float(
        np.mean(np.linalg.norm(model.key_point_positions(a) - model.key_point_positions(b), axis=-1))
    )


def cold_plan(evaluator: Evaluator, space: ParameterSpace, context: PlanningContext, theta: np.ndarray):
    res = evaluator.evaluate([PlanJob("live", 0, context, theta, space.decode(theta))])[0]
    if not res.success:
        raise RuntimeError("the live plan of the advice context failed")
    return np.asarray(res.trajectory, dtype=float), float(res.dt)


def cold_reports(tuner: Tuner, thetas: Sequence[np.ndarray], demos: dict, loss: Any) -> list:
    """Loss reports of |θ| for each θ on ``demos``, cold plans timed as the tuner times them."""
    reports, _ = evaluate_policies(
        [np.abs(t) for t in thetas],
        demos,
        space=tuner.space,
        loss=loss,
        model=tuner.model,
        evaluator=tuner.evaluator,
        cold=[True] * len(thetas),
        durations=tuner.durations,
    )
    return reports


def best_advice_loss(
    tuner: Tuner, demo: JointTrajectoryDemo, theta0: np.ndarray, plans: int, rng: np.random.Generator
) -> tuple[float, np.ndarray]:
    """L_adv*: a direct CMA search over θ on the advice alone, cold plans, started at θ₀."""
    loss = build_loss(TrainingConfig(), tuner.model)
    low, high = tuner.options.domain

    def losses(thetas: Sequence[np.ndarray]) -> list[float]:
        return [r.total for r in cold_reports(tuner, thetas, {"advice": demo}, loss)]

    best = (losses([theta0])[0], theta0.copy())
    # The tuner's own search setup: σ0 = range / 5, |θ|, samples from our Generator (no global seed).
    opts = {"randn": lambda *shape: rng.standard_normal(shape), "seed": np.nan, "verbose": -9}
    es = cma.CMAEvolutionStrategy(theta0, (high - low) / 5.0, opts)
    spent = 1
    while spent < plans:
        xs = es.ask()
        values = losses(xs)
        es.tell(xs, values)
        spent += len(xs)
        i = int(np.argmin(values))
        if values[i] < best[0]:
            best = (values[i], np.abs(np.asarray(xs[i], dtype=float)))
    return best


def best_bounded_closure(
    tuner: Tuner,
    demo: JointTrajectoryDemo,
    theta0: np.ndarray,
    bound: float,
    generations: int,
    rng: np.random.Generator,
) -> float:
    """The advice loss reachable *within the regression bound*: a CMA search (the tuner's setup,
    σ = advice_sigma × σ0 from θ₀, cold plans on the permanent demos and the advice) for the lowest
    advice loss among θ whose mean permanent loss stays ≤ ``bound``.  Where the bound binds, this
    is below what the unconstrained L_adv* promises: no θ closes more of the gap within 3×."""
    loss = build_loss(TrainingConfig(), tuner.model)
    demos = {**{k: d for k, d in tuner.demos.items() if k not in tuner.temporary_demos}, "advice": demo}
    low, high = tuner.options.domain

    def scored(thetas: Sequence[np.ndarray]) -> list[tuple[float, float]]:
        reports = cold_reports(tuner, thetas, demos, loss)
        return [
            (
                r.per_demo["advice"].permanent,
                float(np.mean([r.per_demo[k].permanent for k in demos if k != "advice"])),
            )
            for r in reports
        ]

    best = scored([theta0])[0][0]
    opts = {"randn": lambda *shape: rng.standard_normal(shape), "seed": np.nan, "verbose": -9}
    es = cma.CMAEvolutionStrategy(theta0, tuner.options.advice_sigma * (high - low) / 5.0, opts)
    for _ in range(generations):
        xs = es.ask()
        values = scored(xs)
        # infeasible candidates rank after every feasible one, by how far they are over the bound
        es.tell(xs, [a if p <= bound else 1e6 * (1.0 + p / bound) for a, p in values])
        best = min([best, *(a for a, p in values if p <= bound)])
    return best


def run_loop(setup: Setup, tuner: Tuner, evaluator: Evaluator, args: argparse.Namespace) -> dict[str, Any]:
    """Converge (``args.converge``), give advice, follow it until ``args.after`` generations past
    the fade (at most ``args.max_generations`` in all); L_adv* from ``args.search_plans`` plans."""
    converge, after, search_plans, max_generations = (
        args.converge,
        args.after,
        args.search_plans,
        args.max_generations,
    )
    model, space = tuner.model, tuner.space
    started = time.perf_counter()
    tuner.run(max_generations=converge)
    assert tuner.best is not None
    theta0 = tuner.best.theta.copy()
    loss0 = tuner.best.loss
    # The live plan of the advice context, timed as the planner node times it (the learned model).
    live_context = timed_context(setup.context, model, tuner.durations)
    original, dt = cold_plan(evaluator, space, live_context, theta0)
    demo = JointTrajectoryDemo(
        setup.context, advice_trajectory(model, original, setup.bump), model.joint_names
    )
    rows = int(evaluator.horizon) + 1
    reference = demo.conform(model).reference(model, rows)
    loss = build_loss(setup.config, model)

    def advice_loss(trajectory: np.ndarray, step: float) -> float:
        return loss.evaluate(reference, model=model, trajectory=trajectory, dt=step, success=True).total

    l_orig = advice_loss(original, dt)
    l_star, _ = best_advice_loss(tuner, demo, theta0, search_plans, np.random.default_rng(setup.seed + 7))
    l_bounded = math.nan
    if args.bounded_generations > 0:
        l_bounded = best_bounded_closure(
            tuner,
            demo,
            theta0,
            TARGET_REGRESSION * loss0,
            args.bounded_generations,
            np.random.default_rng(setup.seed + 11),
        )
    # the best advice loss either direct search found (the bounded one may find a lower one too)
    l_star = min(l_star, l_orig, l_bounded) if not math.isnan(l_bounded) else min(l_star, l_orig)
    gap = l_orig - l_star
    tuner.add_temporary_demo(
        demo,
        key="advice/bench",
        weight=setup.config.temporary_weight,
        half_life=setup.config.temporary_half_life,
        unit="generations",
    )
    rows_out: list[dict[str, Any]] = []
    faded_at: int | None = None
    while tuner.generation < max_generations:
        share = tuner.advice_shares().get("advice/bench", 0.0)  # what this generation weighs it with
        record = tuner.run_generation()
        theta = tuner.best.theta
        plan, step = cold_plan(evaluator, space, timed_context(setup.context, model, tuner.durations), theta)
        l_live = advice_loss(plan, step)
        rows_out.append(
            {
                "generation": record.generation,
                "advice_active": record.advice > 0,
                "advice_weight": share,
                "advice_loss": l_live,
                "gap_closed": (l_orig - l_live) / gap if gap > 0 else math.nan,
                "to_advice_cm": 100.0 * plan_distance(reference, PlanFeatures(model, plan, step)),
                "to_original_cm": 100.0 * key_point_distance(model, plan, original),
                "permanent_loss": tuner.best.loss,
                "permanent_ratio": tuner.best.loss / loss0,
                "theta_changed": record.best_changed,
            }
        )
        if record.advice_ended and faded_at is None:
            faded_at = record.generation
        if faded_at is not None and record.generation >= faded_at + after:
            break
    active = [r for r in rows_out if r["advice_active"]]
    first = active[:WITHIN]
    # The row of the fade generation already shows the θ published after the fade (0 = at once).
    back = [r for r in rows_out if faded_at is not None and faded_at <= r["generation"] <= faded_at + WITHIN]
    returned = next(
        (r["generation"] - faded_at for r in back if r["to_original_cm"] <= TARGET_RETURN_CM), None
    )
    summary = {
        "pre_advice_loss": loss0,
        "advice_loss_original": l_orig,
        "advice_loss_best": l_star,
        "reachable_gap": gap,
        # the share of the gap any θ closes within 3× the pre-advice permanent loss (a search of
        # --bounded-generations): the most the first two targets allow together
        "bounded_closure": (l_orig - l_bounded) / gap if gap > 0 else math.nan,
        "original_to_advice_cm": 100.0 * plan_distance(reference, PlanFeatures(model, original, dt)),
        "entered_generation": active[0]["generation"] if active else None,
        "faded_after_generation": faded_at,
        "gap_closed_within_5": max((r["gap_closed"] for r in first), default=math.nan),
        "max_permanent_ratio_active": max((r["permanent_ratio"] for r in active), default=math.nan),
        "generations_to_return": returned,
        # the θ published at the fade: the pre-advice one, so 1.0 (advice leaves no trace)
        "permanent_ratio_at_fade": next(
            (r["permanent_ratio"] for r in rows_out if r["generation"] == faded_at), math.nan
        ),
        "seconds": time.perf_counter() - started,
    }
    summary["targets"] = {
        "gap_closed_within_5 >= 0.6": summary["gap_closed_within_5"] >= TARGET_GAP,
        "max_permanent_ratio_active <= 3": summary["max_permanent_ratio_active"] <= TARGET_REGRESSION,
        "back within 0.5 cm in <= 5 generations": returned is not None,
    }
    return {"summary": summary, "generations": rows_out}


def make_setup(args: argparse.Namespace) -> tuple[Setup, Any, ParameterSpace, dict]:
    bags, seed, horizon = args.bags, args.seed, args.horizon
    overrides = {
        "temporary_weight": args.weight,
        "temporary_half_life": args.half_life,
        "advice_sigma": args.advice_sigma,
        "advice_max_regression": args.max_regression,
    }
    config = TrainingConfig(seed=seed, **{k: v for k, v in overrides.items() if v is not None})
    spec = PlannerSpec.bundled_lwr(PlannerOptions(horizon=horizon))
    model = spec.build_model()
    space = ParameterSpace(model.joint_names)
    demos, errors = load_bag_demos([bags], model)
    if errors or not demos:
        raise SystemExit(f"advice benchmark: bad bags {bags}: {errors}")
    train, _ = split_for_session(config, demos)
    (context,) = random_reach_contexts(model, np.random.default_rng(seed + 100), 1, obstacle=True)
    return Setup(spec, config, train, context, seed, args.bump), model, space, demos


def run_mode(mode: str, args: argparse.Namespace) -> dict[str, Any]:
    setup, model, space, _ = make_setup(args)
    with ExitStack() as stack:
        if mode == "inprocess":
            evaluator: Evaluator = SerialEvaluator(setup.spec.build_optimizer())
        else:
            # ROS only in this mode; the sibling module, run as a script or imported as benchmarks.*
            try:
                from benchmarks.advice_planners import remote_evaluator
            except ModuleNotFoundError:
                from advice_planners import remote_evaluator  # type: ignore[no-redef]

            evaluator = stack.enter_context(remote_evaluator(setup.spec, model, planners=2))
        tuner = open_tuner(
            setup.config,
            model=model,
            space=space,
            evaluator=evaluator,
            demos=setup.train,
            checkpoint=None,
            log=lambda _line: None,
        )
        return run_loop(setup, tuner, evaluator, args)


def _cell(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value, spec)


def print_tables(results: dict[str, dict[str, Any]], out: Callable[[str], None] = print) -> None:
    for mode, res in results.items():
        s = res["summary"]
        out(
            f"\n## {mode}: gap {s['reachable_gap']:.4g} (advice loss {s['advice_loss_original']:.4g} → best "
            f"{s['advice_loss_best']:.4g}; original plan {s['original_to_advice_cm']:.2f} cm from the "
            "advice); "
            f"pre-advice permanent loss {s['pre_advice_loss']:.4g}"
        )
        out(
            "| gen | advice | weight | advice loss | gap closed | to advice cm | to original cm "
            "| perm / before |"
        )
        out("|---|---|---|---|---|---|---|---|")
        for r in res["generations"]:
            out(
                f"| {r['generation']} | {'on' if r['advice_active'] else '-'} | {r['advice_weight']:.3g} | "
                f"{r['advice_loss']:.4g} | {_cell(100 * r['gap_closed'], '.0f')} % | "
                f"{r['to_advice_cm']:.2f} | "
                f"{r['to_original_cm']:.2f} | {r['permanent_ratio']:.2f} |"
            )
    out(
        "\n| mode | gap closed ≤ 5 gens (≥ 60 %) | reachable within 3× | max perm ratio active (≤ 3) "
        "| gens back ≤ 0.5 cm (≤ 5) | perm / before at the fade | s |"
    )
    out("|---|---|---|---|---|---|---|")
    for mode, res in results.items():
        s = res["summary"]
        out(
            f"| {mode} | {_cell(100 * s['gap_closed_within_5'], '.0f')} % | "
            f"{_cell(100 * s.get('bounded_closure', math.nan), '.0f')} % | "
            f"{s['max_permanent_ratio_active']:.2f} | {_cell(s['generations_to_return'], 'd')} | "
            f"{s['permanent_ratio_at_fade']:.2f} | {s['seconds']:.0f} |"
        )
    modes = sorted({name.split("/")[0] for name in results})
    for mode in modes:
        runs = [res["summary"] for name, res in results.items() if name.split("/")[0] == mode]
        if len(runs) > 1:
            gap = statistics.median(r["gap_closed_within_5"] for r in runs)
            ratio = statistics.median(r["max_permanent_ratio_active"] for r in runs)
            back = sum(r["generations_to_return"] is not None for r in runs)
            out(
                f"| {mode}, median of {len(runs)} seeds | {100 * gap:.0f} % | - | {ratio:.2f} | "
                f"{back} of {len(runs)} back | - | - |"
            )
    for seed in sorted({name.split("/")[1] for name in results}):
        same_seed = [res for name, res in results.items() if name.endswith("/" + seed)]
        if len(same_seed) > 1:
            histories = [
                [(r["advice_loss"], r["permanent_loss"]) for r in res["generations"]] for res in same_seed
            ]
            same = all(h == histories[0] for h in histories[1:])
            out(f"\n{seed}: identical per-generation losses in every mode: {'yes' if same else 'NO'}")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bags", type=Path, default=None, help="bag folder (default: bundled sample)")
    parser.add_argument("--seed", type=int, nargs="+", default=[1], help="one run per seed and mode")
    parser.add_argument("--horizon", type=int, default=20)
    parser.add_argument("--converge", type=int, default=15, help="generations before the advice")
    parser.add_argument("--after", type=int, default=8, help="generations to follow after the fade")
    parser.add_argument("--max-generations", type=int, default=80)
    parser.add_argument("--search-plans", type=int, default=200, help="plans of the L_adv* search")
    parser.add_argument(
        "--bounded-generations",
        type=int,
        default=15,
        help="generations of the search for the closure reachable within 3x (0 = skip)",
    )
    parser.add_argument("--bump", type=float, default=1.0, help="scale of the advice's elbow bump")
    parser.add_argument("--weight", type=float, default=None, help="advice share (default: the session's)")
    parser.add_argument("--half-life", type=float, default=None, help="generations (default: the session's)")
    parser.add_argument("--advice-sigma", type=float, default=None, help="× σ0 (default: the tuner's)")
    parser.add_argument("--max-regression", type=float, default=None, help="(default: the tuner's)")
    parser.add_argument("--mode", nargs="+", default=["inprocess"], choices=("inprocess", "planners"))
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    args.bags = args.bags or default_bag_path()
    results = {
        f"{mode}/seed{seed}": run_mode(mode, argparse.Namespace(**{**vars(args), "seed": seed}))
        for seed in args.seed
        for mode in args.mode
    }
    print_tables(results)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        payload = {"machine": platform.node(), "args": {k: str(v) for k, v in vars(args).items()}, **results}
        args.json.write_text(json.dumps(payload, indent=1, default=float))
    ok = all(all(res["summary"]["targets"].values()) for res in results.values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
