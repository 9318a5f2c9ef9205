"""train_from_bags: learn θ offline from rosbag2 demonstrations, no ROS graph or planner node needed.

    train_from_bags [BAG_OR_DIR ...] [--robot robot.yaml] [--output DIR] [--generations N] [--workers W]

Reads every demo in the bags (mcap or sqlite3; default: the bundled ``bags/sample``), holds out a
test share, runs the CMA-ES tuner with an in-process evaluator (a process pool over the cores),
checkpoints every generation (re-running with the same --output resumes), and writes result.yaml,
history.csv, learning_curve.png, cross_validation.{md,png} into --output.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Sequence

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.cli.robot_file import add_robot_argument, robot_spec
from dlmioc_ros.learning import ProcessPoolEvaluator, SerialEvaluator
from dlmioc_ros.planning import ParameterSpace
from msg_adapters.bag_demos import load_bag_demos
from dlmioc_ros.options import add_arguments, values_from_arguments
from dlmioc_ros.training import (
    TRAINING_OPTIONS,
    TrainingConfig,
    default_bag_path,
    format_table,
    open_tuner,
    split_for_session,
    write_report,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="train_from_bags", description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "bags", nargs="*", type=Path, help="bag directories or folders of bags (default: bundled sample)"
    )
    parser.add_argument(
        "--output", type=Path, default=Path("results/train_from_bags"), help="results and checkpoint folder"
    )
    parser.add_argument(
        "--generations", type=int, default=30, help="generations to run in total (resume counts)"
    )
    parser.add_argument(
        "--workers", type=int, default=os.cpu_count() or 1, help="planner processes (1 = in this process)"
    )
    parser.add_argument("--horizon", type=int, help="optimized steps T (default: the robot file's, or 20)")
    parser.add_argument("--duration", type=float, help="duration in s (default: the robot file's, or 2)")
    add_robot_argument(parser)
    parser.add_argument(
        "--world-frame",
        default="world",
        help="frame of sketches, grasp points and scenes in the bags ('' also passes)",
    )
    parser.add_argument(
        "--exposed",
        nargs="+",
        help="θ entries to search (default: the robot file's exposed_parameters, else the planned "
        "joints' velocity weights + task/cylinder/posture)",
    )
    add_arguments(parser, TRAINING_OPTIONS)  # the tuner node's session parameters, as flags
    return parser


def main(args: Sequence[str] | None = None) -> int:
    opts = build_parser().parse_args(args)
    try:
        values = values_from_arguments(opts, TRAINING_OPTIONS)
        config = TrainingConfig(**{**values, "domain": tuple(values["domain"])})
        spec, robot = robot_spec(opts.robot, horizon=opts.horizon, duration=opts.duration)
        model = spec.build_model()
        space = ParameterSpace(model.joint_names, opts.exposed or robot.exposed)
    except DlmiocError as err:
        print(f"train_from_bags: {err}", file=sys.stderr)
        return 2
    try:
        bags = opts.bags or [default_bag_path()]
    except DlmiocError as err:
        print(f"train_from_bags: {err}", file=sys.stderr)
        return 2
    demos, errors = load_bag_demos(bags, model, world_frame=opts.world_frame)
    for error in errors:
        print(f"skipped: {error}", file=sys.stderr)
    if len(demos) < 1:
        print(f"train_from_bags: no usable demonstrations in {[str(b) for b in bags]}", file=sys.stderr)
        return 2
    train, test = split_for_session(config, demos)
    print(f"{len(demos)} demos from {len(bags)} path(s): {len(train)} train, {len(test)} held out")
    evaluator = (
        ProcessPoolEvaluator(spec, workers=opts.workers)
        if opts.workers > 1
        else SerialEvaluator(spec.build_optimizer())
    )
    opts.output.mkdir(parents=True, exist_ok=True)
    with evaluator:
        tuner = open_tuner(
            config,
            model=model,
            space=space,
            evaluator=evaluator,
            demos=train,
            checkpoint=opts.output / "checkpoint.pkl",
            log=print,
        )
        print(
            f"{'gen':>4} {'best':>10} {'median':>10} {'best so far':>12} {'evals':>7} {'failed':>6} "
            f"{'sigma':>7} {'s':>6}"
        )

        def show(record) -> None:
            print(
                f"{record.generation:>4} {record.best_loss:>10.4g} {record.median_loss:>10.4g} "
                f"{record.best_so_far:>12.4g} {record.evaluations:>7} {record.failed_plans:>6} "
                f"{record.sigma:>7.3f} {record.wall_time:>6.2f}"
            )

        tuner.run(max_generations=opts.generations, callback=show)
        paths, table = write_report(
            tuner, config=config, test_demos=test, evaluator=evaluator, output_dir=opts.output
        )
    result = tuner.result()
    print("\nlearned θ (|θ|, raw weight = |θ| × factor):")
    for name, value in zip(result.names, result.theta):
        print(f"  {name:<32} {value:8.3f}  {result.raw_weights[name]:10.4g}")
    if table is not None:
        print("\n" + format_table(table))
    for label, path in paths.items():
        print(f"{label}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
