"""plan_demo: plan one reach with the bundled (or any) arm and print what the optimizer did.

    plan_demo [--urdf PATH --end-effector FRAME --key-points F1,F2,...] [--horizon T] [--theta 5]

Without arguments: the bundled KUKA LWR 4+ reaches around a sphere with every exposed weight at
θ = 5, then re-plans warm-started after a 5 % change of θ (what the tuner does thousands of times).
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

import numpy as np

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.planning import (
    MotionOptimizer,
    ParameterSpace,
    PlannerOptions,
    PlanningContext,
    PositionGoal,
    Sphere,
)
from dlmioc_ros.robot import ArmModel, KeyPoint, RobotModelError, default_lwr_model


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="plan_demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--urdf", help="URDF file (default: the bundled KUKA LWR 4+)")
    parser.add_argument("--end-effector", help="end-effector frame of --urdf")
    parser.add_argument(
        "--key-points", help="comma-separated key-point frames of --urdf (default: end effector)"
    )
    parser.add_argument("--horizon", type=int, default=20, help="number of optimized steps T (default 20)")
    parser.add_argument("--duration", type=float, default=2.0, help="motion duration in s (default 2)")
    parser.add_argument("--theta", type=float, default=5.0, help="value of every exposed θ entry (default 5)")
    parser.add_argument("--goal", type=float, nargs=3, default=(0.45, 0.45, 0.35), metavar=("X", "Y", "Z"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the 5 %% θ perturbation")
    return parser


def load_model(args: argparse.Namespace) -> ArmModel:
    if args.urdf is None:
        return default_lwr_model()
    if not args.end_effector:
        raise RobotModelError("--end-effector is required with --urdf")
    frames = args.key_points.split(",") if args.key_points else [args.end_effector]
    return ArmModel.from_urdf_file(
        args.urdf, key_points=[KeyPoint(f, 0.05) for f in frames], end_effector=args.end_effector
    )


def main(args: Sequence[str] | None = None) -> int:
    opts = build_parser().parse_args(args)
    try:
        model = load_model(opts)
    except DlmiocError as err:  # RobotModelError, PlanningError, …
        print(f"plan_demo: {err}", file=sys.stderr)
        return 2
    try:
        optimizer = MotionOptimizer(model, PlannerOptions(horizon=opts.horizon, duration=opts.duration))
        space = ParameterSpace(model.joint_names)
        theta = np.full(space.dim, opts.theta)
        space.decode(theta)  # rejects NaN / inf before any solve
        goal = PositionGoal(position=opts.goal)
    except DlmiocError as err:
        print(f"plan_demo: {err}", file=sys.stderr)
        return 2
    start = np.clip(model.default_posture, model.lower, model.upper)
    obstacles = (Sphere(center=[0.6, 0.25, 0.45], radius=0.08),) if opts.urdf is None else ()
    context = PlanningContext(q_start=start, goal=goal, obstacles=obstacles)
    cold = optimizer.solve(context, space.decode(theta))
    rng = np.random.default_rng(opts.seed)
    theta_near = theta * (1.0 + 0.05 * rng.standard_normal(space.dim))
    warm = optimizer.solve(context, space.decode(theta_near), warm_start=cold.warm_start)
    print(f"robot: {model.model.name}, {model.n_joints} joints, T = {opts.horizon}, dt = {cold.dt:.3f} s")
    print(
        f"{'solve':<6} {'status':<16} {'success':<8} {'goal err [mm]':>13} {'violation':>10} "
        f"{'clearance [m]':>13} {'GN steps':>8} {'time [ms]':>9}"
    )
    for label, res in (("cold", cold), ("warm", warm)):
        print(
            f"{label:<6} {res.status:<16} {str(res.success):<8} {1e3 * res.goal_error:>13.3f} "
            f"{res.max_violation:>10.2e} "
            f"{res.min_clearance:>13.3f} {res.iterations:>8d} {1e3 * res.solve_time:>9.1f}"
        )
    print("term costs (cold): " + ", ".join(f"{k}={v:.4f}" for k, v in cold.term_costs.items() if v))
    return 0 if cold.success and warm.success else 1


if __name__ == "__main__":
    sys.exit(main())
