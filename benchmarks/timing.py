"""Learned timing: held-out time-aligned vs timing-free key-point error, learned vs fixed duration.

    python benchmarks/timing.py [--seed 1 2 3] [--generations 8] [--train 8] [--test 6] [--json FILE]

Protocol (per seed): θ* ~ U(1, 9)^d; random reach contexts with a sphere beside the path; a
synthetic teacher who takes ``0.6 s + 2.5 s/m × d`` (d = end-effector start→goal distance) — the
plan of θ* at that duration, recorded at 100 Hz with 0.5 s rests, a 5 mm RMS hand wobble and
5e-5 rad sensor noise (``learning.synthetic.timed_joint_demo``).  The tuner learns θ from the
training demos for ``--generations`` generations twice, with ``timing="learned"`` and with
``timing="fixed"`` (the planner's 2 s), same seed; the held-out demos are planned with each run's
θ and timing.  Reported per run: the fitted duration model, and on the held-out demos the
timing-free ("path") and time-aligned ("timed") key-point errors in cm and their ratio.
Target (issue 12): learned timing brings the held-out timed error to ≤ 1.5 × the path error.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

from dlmioc_ros.learning import SerialEvaluator, Tuner, TunerOptions, imitation_loss
from dlmioc_ros.learning.report import cross_validate
from dlmioc_ros.learning.synthetic import random_reach_contexts, timed_joint_demo
from dlmioc_ros.learning.timing import context_distance
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions
from dlmioc_ros.robot import default_lwr_model

TEACHER_INTERCEPT, TEACHER_SLOPE = 0.6, 2.5


def run_seed(seed: int, args: argparse.Namespace) -> list[dict[str, Any]]:
    model = default_lwr_model()
    space = ParameterSpace(model.joint_names)
    optimizer = MotionOptimizer(model, PlannerOptions(horizon=20))
    evaluator = SerialEvaluator(optimizer)
    rng = np.random.default_rng(seed)
    theta_star = rng.uniform(1.0, 9.0, space.dim)
    demos = {}
    while len(demos) < args.train + args.test:
        context = random_reach_contexts(model, rng, 1)[0]
        duration = TEACHER_INTERCEPT + TEACHER_SLOPE * context_distance(model, context)
        plan = optimizer.solve(dataclasses.replace(context, duration=duration), space.decode(theta_star))
        if plan.success:
            demos[f"d{len(demos):02d}"] = timed_joint_demo(
                model, context, plan.trajectory, duration, rng, wobble=0.005
            )
    keys = list(demos)
    train = {k: demos[k] for k in keys[: args.train]}
    test = {k: demos[k] for k in keys[args.train :]}
    rows = []
    for timing in ("learned", "fixed"):
        started = time.perf_counter()
        tuner = Tuner(
            space,
            imitation_loss(),
            evaluator,
            model=model,
            rng=np.random.default_rng(seed + 100),
            options=TunerOptions(timing=timing),  # type: ignore[arg-type]
            demos=train,
        )
        tuner.run(max_generations=args.generations)
        assert tuner.best is not None
        table = cross_validate(
            {"learned": tuner.best.theta},
            {"train": train, "test": test},
            space=space,
            loss=imitation_loss(),
            model=model,
            evaluator=evaluator,
            durations=tuner.durations,
        )
        held_out = table.row("learned", "test")
        fit = tuner.durations
        rows.append(
            {
                "seed": seed,
                "timing": timing,
                "intercept_s": None if fit is None else fit.intercept,
                "slope_s_per_m": None if fit is None else fit.slope,
                "train_loss": table.row("learned", "train").total,
                "test_loss": held_out.total,
                "test_path_cm": held_out.timing_free_cm,
                "test_timed_cm": held_out.time_aligned_cm,
                "timed_over_path": held_out.time_aligned_cm / held_out.timing_free_cm,
                "seconds": time.perf_counter() - started,
            }
        )
    return rows


def print_table(rows: list[dict[str, Any]]) -> None:
    header = ("seed", "timing", "fit (s + s/m·d)", "test loss", "path cm", "timed cm", "timed/path")
    print(" | ".join(header))
    print(" | ".join("-" * len(h) for h in header))
    for r in rows:
        fit = "—" if r["intercept_s"] is None else f"{r['intercept_s']:.3f} + {r['slope_s_per_m']:.3f}·d"
        print(
            f"{r['seed']} | {r['timing']} | {fit} | {r['test_loss']:.4g} | {r['test_path_cm']:.3f} | "
            f"{r['test_timed_cm']:.3f} | {r['timed_over_path']:.2f}"
        )
    for timing in ("learned", "fixed"):
        ratios = [r["timed_over_path"] for r in rows if r["timing"] == timing]
        print(f"median timed/path, {timing}: {statistics.median(ratios):.2f} (max {max(ratios):.2f})")
    print(f"teacher: {TEACHER_INTERCEPT} s + {TEACHER_SLOPE} s/m · d; target: learned timed/path <= 1.5")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, nargs="+", default=[1, 2, 3])
    parser.add_argument("--generations", type=int, default=8)
    parser.add_argument("--train", type=int, default=8)
    parser.add_argument("--test", type=int, default=6)
    parser.add_argument("--json", type=Path, default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    for name in ("generations", "train", "test"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1")
    rows = [row for seed in args.seed for row in run_seed(seed, args)]
    print_table(rows)
    if args.json is not None:
        learned = [r["timed_over_path"] for r in rows if r["timing"] == "learned"]
        fixed = [r["timed_over_path"] for r in rows if r["timing"] == "fixed"]
        summary = {"median_timed_over_path_learned": statistics.median(learned)}
        summary["median_timed_over_path_fixed"] = statistics.median(fixed)
        args.json.write_text(json.dumps({"rows": rows, "summary": summary}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
