"""Motion-optimizer speed: cold and warm-started solves of a 7-DoF reach around an obstacle.

    python benchmarks/plan_speed.py [--horizons 20 50] [--contexts 12] [--repeats 3] [--json FILE]
                                    [--urdf PATH --end-effector FRAME --key-points F1,F2,...]

Each context: start near the default posture, a position goal in front of the arm, one sphere
obstacle near the straight line between start and goal, joint limits.  Cold = solve from scratch;
warm = re-plan after a ~5 % change of θ from the cold solution (what the tuner does every
generation).  Reported: median solve time and Gauss-Newton steps, success rate and worst final
constraint violation; the warm/cold ratio is measured in the same process.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions, PlanningContext, PositionGoal, Sphere
from dlmioc_ros.robot import ArmModel, KeyPoint, default_lwr_model


def make_contexts(model: ArmModel, count: int, rng: np.random.Generator) -> list[PlanningContext]:
    """Reach problems with one relevant obstacle each (goal clear of it)."""
    contexts: list[PlanningContext] = []
    ee = model.end_effector_frame_id
    while len(contexts) < count:
        q0 = np.clip(model.default_posture + rng.normal(0.0, 0.15, model.n_joints), model.lower, model.upper)
        start = model.kinematics(q0, [ee], jacobians=False)[0][0, 0]
        goal = start + rng.uniform([-0.35, 0.25, -0.25], [0.0, 0.55, 0.05])
        mid = 0.5 * (start + goal)
        lateral = np.cross(goal - start, [0.0, 0.0, 1.0])
        lateral /= max(np.linalg.norm(lateral), 1e-9)
        center = mid + rng.uniform(-0.05, 0.05) * lateral + [0.0, 0.0, rng.uniform(-0.05, 0.05)]
        sphere = Sphere(center=center, radius=float(rng.uniform(0.05, 0.09)))
        if np.linalg.norm(goal - center) < sphere.radius + 0.12 or np.linalg.norm(start - center) < sphere.radius + 0.12:
            continue
        contexts.append(PlanningContext(q_start=q0, goal=PositionGoal(position=goal), obstacles=(sphere,)))
    return contexts


def run(model: ArmModel, horizon: int, contexts: list[PlanningContext], repeats: int, rng: np.random.Generator) -> dict:
    optimizer = MotionOptimizer(model, PlannerOptions(horizon=horizon))
    space = ParameterSpace(model.joint_names)
    theta = np.full(space.dim, 5.0)
    weights = space.decode(theta)
    rows = {"cold": [], "warm": []}
    for context in contexts:
        optimizer.solve(context, weights)  # first touch: caches, allocations
        for _ in range(repeats):
            cold = optimizer.solve(context, weights)
            near = space.decode(theta * (1.0 + 0.05 * rng.standard_normal(space.dim)))
            warm = optimizer.solve(context, near, warm_start=cold.warm_start)
            rows["cold"].append(cold)
            rows["warm"].append(warm)
    figures = {}
    for label, results in rows.items():
        figures[label] = {
            "median_ms": 1e3 * statistics.median(r.solve_time for r in results),
            "p90_ms": 1e3 * float(np.percentile([r.solve_time for r in results], 90)),
            "median_gn_steps": statistics.median(r.iterations for r in results),
            "success_rate": sum(r.success for r in results) / len(results),
            "max_violation": max(r.max_violation for r in results),
            "max_goal_error_mm": 1e3 * max(r.goal_error for r in results),
            "min_clearance_m": min(r.min_clearance for r in results),
            "solves": len(results),
        }
    figures["warm_speedup"] = figures["cold"]["median_ms"] / figures["warm"]["median_ms"]
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--horizons", type=int, nargs="+", default=[20, 50])
    parser.add_argument("--contexts", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--urdf", help="any URDF (default: bundled KUKA LWR 4+)")
    parser.add_argument("--end-effector", help="end-effector frame of --urdf")
    parser.add_argument("--key-points", help="comma-separated key-point frames of --urdf (radius 0.05 m)")
    parser.add_argument("--json", type=Path, help="write the figures to this file")
    args = parser.parse_args(argv)
    if args.urdf:
        if not args.end_effector:
            parser.error("--end-effector is required with --urdf")
        frames = args.key_points.split(",") if args.key_points else [args.end_effector]
        model = ArmModel.from_urdf_file(args.urdf, key_points=[KeyPoint(f, 0.05) for f in frames], end_effector=args.end_effector)
    else:
        model = default_lwr_model()
    rng = np.random.default_rng(args.seed)
    contexts = make_contexts(model, args.contexts, rng)
    results = {}
    print(f"robot {model.model.name}: {model.n_joints} joints, {len(model.key_points)} key points, {args.contexts} contexts x {args.repeats} repeats")
    header = f"{'T':>4} {'start':<5} {'median ms':>10} {'p90 ms':>8} {'GN steps':>9} {'success':>8} {'max viol':>9} {'goal err mm':>11} {'min clear m':>11}"
    print(header)
    for horizon in args.horizons:
        started = time.perf_counter()
        figures = run(model, horizon, contexts, args.repeats, rng)
        figures["wall_s"] = time.perf_counter() - started
        results[f"T{horizon}"] = figures
        for label in ("cold", "warm"):
            f = figures[label]
            print(
                f"{horizon:>4} {label:<5} {f['median_ms']:>10.2f} {f['p90_ms']:>8.2f} {f['median_gn_steps']:>9.1f} "
                f"{f['success_rate']:>8.0%} {f['max_violation']:>9.1e} {f['max_goal_error_mm']:>11.3f} {f['min_clearance_m']:>11.3f}"
            )
        print(f"{horizon:>4} warm speed-up (cold / warm median): {figures['warm_speedup']:.2f}x")
    if args.json:
        payload = {"benchmark": "plan_speed", "robot": model.model.name, "python": platform.python_version(), "results": results}
        args.json.write_text(json.dumps(payload, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
