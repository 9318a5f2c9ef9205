"""``--robot robot.yaml`` for the command-line tools: the robot file the nodes read with
``--ros-args --params-file robot.yaml`` (README "Your robot")."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from dlmioc_ros.learning import PlannerSpec
from dlmioc_ros.planning import PlannerOptions
from dlmioc_ros.robot.config import RobotConfig, load_robot_file

__all__ = ["add_robot_argument", "robot_from_file", "robot_spec"]


def add_robot_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--robot",
        type=Path,
        help="robot file (a ROS params file, '/**: ros__parameters:'; e.g. "
        "dlmioc_ros/robots/arm6_gripper.yaml); default: the bundled KUKA LWR 4+",
    )


def robot_from_file(path: Path | None) -> tuple[RobotConfig, dict[str, Any]]:
    """The robot of ``path`` (``None``: the bundled LWR) and the file's values by name."""
    values = load_robot_file(path) if path is not None else {}
    return RobotConfig.from_values(values, source=str(path) if path else "bundled LWR"), values


def robot_spec(
    path: Path | None, *, horizon: int | None = None, duration: float | None = None
) -> tuple[PlannerSpec, RobotConfig]:
    """The planner spec of a robot file; ``horizon`` / ``duration`` win over the file's (default 20, 2 s)."""
    robot, values = robot_from_file(path)
    options = PlannerOptions(
        horizon=int(horizon if horizon is not None else values.get("horizon", 20)),
        duration=float(duration if duration is not None else values.get("duration", 2.0)),
    )
    return PlannerSpec.from_robot(robot, options), robot
