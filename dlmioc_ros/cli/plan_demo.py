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

from dlmioc_ros import planning
from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.robot import ArmModel, KeyPoint, RobotModelError, default_lwr_model

__all__ = ["arm_model", "build_parser", "cold_and_warm", "main"]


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


def arm_model(
    urdf: str | None,
    end_effector: str | None,
    key_points: str | None,
    default_posture: Sequence[float] | None = None,
) -> ArmModel:
    """The arm of ``--urdf`` / ``--end-effector`` / ``--key-points`` (comma-separated frames, 5 cm
    spheres; default: the end effector), or the bundled KUKA LWR 4+ without ``urdf``.  Shared with
    ``benchmarks/plan_speed.py``; RobotModelError for a bad description."""
    if urdf is None:
        return default_lwr_model()
    if not end_effector:
        raise RobotModelError("--end-effector is required with --urdf")
    frames = key_points.split(",") if key_points else [end_effector]
    return ArmModel.from_urdf_file(
        urdf,
        key_points=[KeyPoint(f, 0.05) for f in frames],
        end_effector=end_effector,
        default_posture=default_posture,
    )


def cold_and_warm(
    optimizer: planning.MotionOptimizer,
    context: planning.PlanningContext,
    space: planning.ParameterSpace,
    theta: np.ndarray,
    rng: np.random.Generator,
    *,
    change: float = 0.05,
) -> tuple[planning.PlanResult, planning.PlanResult]:
    """A cold solve at θ, then the warm re-plan from it after a ~``change`` relative change of θ:
    what the tuner does with every demo each generation (one ``rng`` draw of θ's size)."""
    cold = optimizer.solve(context, space.decode(theta))
    near = theta * (1.0 + change * rng.standard_normal(space.dim))
    return cold, optimizer.solve(context, space.decode(near), warm_start=cold.warm_start)


def main(args: Sequence[str] | None = None) -> int:
    opts = build_parser().parse_args(args)
    try:
        model = arm_model(opts.urdf, opts.end_effector, opts.key_points)
    except DlmiocError as err:  # RobotModelError, PlanningError, …
        print(f"plan_demo: {err}", file=sys.stderr)
        return 2
    try:
        optimizer = planning.MotionOptimizer(
            model, planning.PlannerOptions(horizon=opts.horizon, duration=opts.duration)
        )
        space = planning.ParameterSpace(model.joint_names)
        theta = np.full(space.dim, opts.theta)
        space.decode(theta)  # rejects NaN / inf before any solve
        goal = planning.PositionGoal(position=opts.goal)
    except DlmiocError as err:
        print(f"plan_demo: {err}", file=sys.stderr)
        return 2
    start = np.clip(model.default_posture, model.lower, model.upper)
    obstacles = (planning.Sphere(center=[0.6, 0.25, 0.45], radius=0.08),) if opts.urdf is None else ()
    context = planning.PlanningContext(q_start=start, goal=goal, obstacles=obstacles)
    cold, warm = cold_and_warm(optimizer, context, space, theta, np.random.default_rng(opts.seed))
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
