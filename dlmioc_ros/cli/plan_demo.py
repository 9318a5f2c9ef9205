"""plan_demo: plan one reach with the bundled (or any) arm and print what the optimizer did.

    plan_demo [--robot robot.yaml | --urdf PATH --end-effector FRAME --key-points F1,F2,...] [--horizon T]

Without arguments: the bundled KUKA LWR 4+ reaches around a sphere with every exposed weight at
θ = 5, then re-plans warm-started after a 5 % change of θ (what the tuner does thousands of times).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

from dlmioc_ros import planning
from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.cli.robot_file import add_robot_argument, robot_spec
from dlmioc_ros.learning import PlannerSpec
from dlmioc_ros.planning import PlannerOptions
from dlmioc_ros.robot import ArmModel, RobotModelError, default_lwr_model
from dlmioc_ros.robot.config import RobotConfig

__all__ = ["arm_model", "build_parser", "cold_and_warm", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="plan_demo", description=__doc__.split("\n\n")[0])
    add_robot_argument(parser)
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
    *,
    robot: Path | None = None,
) -> ArmModel:
    """The arm of a robot file (``--robot``, README "Your robot"), of ``--urdf`` /
    ``--end-effector`` / ``--key-points`` (comma-separated frames, 5 cm spheres; default: the end
    effector; posture default mid-range), or the bundled KUKA LWR 4+.  Either way only the planned
    joints move (the chain to the end effector; fingers and other joints are held).  Shared with
    ``benchmarks/plan_speed.py``; RobotModelError for a bad description."""
    if robot is not None:
        if urdf is not None or end_effector or key_points or default_posture:
            raise RobotModelError("--robot replaces --urdf, --end-effector, --key-points, --default-posture")
        return robot_spec(robot)[0].build_model()
    if urdf is None:
        return default_lwr_model()
    if not end_effector:
        raise RobotModelError("--end-effector is required with --urdf")
    frames = key_points.split(",") if key_points else [end_effector]
    values = {
        "urdf_path": urdf,
        "end_effector": end_effector,
        "key_points": frames,
        "key_point_radii": [0.05] * len(frames),
        "default_posture": list(default_posture or []),
    }
    return PlannerSpec.from_robot(
        RobotConfig.from_values(values, source=urdf), PlannerOptions()
    ).build_model()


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
        model = arm_model(opts.urdf, opts.end_effector, opts.key_points, robot=opts.robot)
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
    bundled = opts.urdf is None and opts.robot is None
    obstacles = (planning.Sphere(center=[0.6, 0.25, 0.45], radius=0.08),) if bundled else ()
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
