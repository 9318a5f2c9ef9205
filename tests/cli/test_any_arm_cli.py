"""A robot that is not bundled through the command-line tools, with ``--robot`` only.

Bags recorded from the 6-DoF gripper arm (joint trajectories that also carry both finger joints)
train offline with ``train_from_bags --robot`` and go through the main job, ``dlmioc_session
--bags --robot`` (planner and tuner processes, then a live plan of the six arm joints);
``plan_demo`` and ``benchmarks/plan_speed.py`` plan its six arm joints.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from dlmioc_ros.cli import plan_demo, train
from dlmioc_ros.learning import PlannerSpec
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions, PlanningContext, PositionGoal
from dlmioc_ros.recording import RecordedDemo
from dlmioc_ros.robot.config import RobotConfig
from msg_adapters.bags import DemoBagWriter

ROOT = Path(__file__).resolve().parents[2]
ROBOT_FILE = ROOT / "dlmioc_ros" / "robots" / "arm6_gripper.yaml"
ARM6 = tuple(f"arm6_j{i}" for i in range(1, 7))


def write_gripper_bags(folder: Path, count: int) -> None:
    """``count`` teacher plans of the gripper arm as bags whose trajectories carry the fingers too."""
    spec = PlannerSpec.from_robot(RobotConfig.from_file(ROBOT_FILE), PlannerOptions(horizon=10))
    model = spec.build_model()
    optimizer = MotionOptimizer(model, spec.options)
    space = ParameterSpace(model.joint_names)
    weights = space.decode(space.default_theta() * 1.5)
    rng = np.random.default_rng(3)
    writer = DemoBagWriter(folder)
    q0 = np.asarray(model.default_posture)
    for k in range(count):
        start = np.clip(q0 + rng.normal(0.0, 0.15, 6), model.lower, model.upper)
        goal = model.end_effector_positions(start[None])[0] + rng.uniform([-0.2, -0.2, -0.1], [0.0, 0.2, 0.1])
        result = optimizer.solve(PlanningContext(q_start=start, goal=PositionGoal(position=goal)), weights)
        assert result.success
        q = result.trajectory
        fingers = np.full((len(q), 2), 0.02)
        writer.write(
            RecordedDemo(
                start_ns=(1_700_000_000 + 10 * k) * 10**9,
                times=np.arange(len(q)) * result.dt,
                positions=np.hstack([fingers[:, :1], q, fingers[:, 1:]]),
                joint_names=("finger_left_joint", *ARM6, "finger_right_joint"),
                raw_samples=len(q),
            ),
            obstacles=(),
        )


def test_train_from_bags_learns_on_bags_of_the_gripper_robot(tmp_path, capsys):
    write_gripper_bags(tmp_path / "bags", 4)
    out = tmp_path / "out"
    argv = [str(tmp_path / "bags"), "--robot", str(ROBOT_FILE), "--output", str(out)]
    argv += ["--generations", "2", "--workers", "1", "--horizon", "10", "--test-fraction", "0.25"]
    assert train.main(argv) == 0
    printed = capsys.readouterr()
    assert "4 demos from 1 path(s): 3 train, 1 held out" in printed.out
    assert "skipped" not in printed.err
    theta = yaml.safe_load((out / "result.yaml").read_text())["theta"]
    assert [n for n in theta if n.startswith("joint_velocity/")] == [f"joint_velocity/{n}" for n in ARM6]


def test_plan_demo_and_plan_speed_plan_the_six_arm_joints(tmp_path, capsys):
    assert plan_demo.main(["--robot", str(ROBOT_FILE), "--horizon", "10"]) == 0
    assert "robot: arm6_gripper, 6 joints" in capsys.readouterr().out
    spec = importlib.util.spec_from_file_location("plan_speed_any_arm", ROOT / "benchmarks" / "plan_speed.py")
    assert spec is not None and spec.loader is not None
    plan_speed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(plan_speed)
    figures = tmp_path / "speed.json"
    argv = ["--robot", str(ROBOT_FILE), "--horizons", "10", "--contexts", "2", "--repeats", "1"]
    assert plan_speed.main([*argv, "--json", str(figures)]) == 0
    assert "robot arm6_gripper: 6 joints, 6 key points" in capsys.readouterr().out
    payload = json.loads(figures.read_text())
    assert payload["settings"]["robot"] == str(ROBOT_FILE)
    assert len(payload["settings"]["default_posture"]) == 6


@pytest.mark.ros
@pytest.mark.slow
def test_the_main_job_learns_on_bags_of_the_gripper_robot_and_plans_its_arm_only(
    ros_env: dict[str, str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    pytest.importorskip("rclpy")
    from dlmioc_ros.cli import session

    # the node processes import this checkout; ros_env has confined os.environ to a private domain
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])))
    write_gripper_bags(tmp_path / "bags", 6)
    output = tmp_path / "session"
    argv = ["--bags", str(tmp_path / "bags"), "--robot", str(ROBOT_FILE), "--output", str(output)]
    argv += ["--planners", "1", "--generations", "3", "--domain-id", ros_env["ROS_DOMAIN_ID"]]
    code = session.main([*argv, "--quiet-planners"])
    out = capsys.readouterr().out
    assert code == 0, out[-3000:]
    assert "is the learned one in result.yaml" in out
    result = yaml.safe_load((output / "result.yaml").read_text())
    assert (result["generations"], result["failed_plans"]) == (3, 0)
    with open(output / "cross_validation.csv", newline="") as handle:  # every bag's demo was used
        demos = {(row["policy"], row["set"]): int(row["demos"]) for row in csv.DictReader(handle)}
    assert (demos[("learned", "train")], demos[("learned", "test")]) == (4, 2)
    assert [n for n in result["theta"] if n.startswith("joint_velocity/")] == [
        f"joint_velocity/{n}" for n in ARM6
    ]
    # the live plan came back from the planner, planned with the learned θ: the six arm joints from
    # the start the session sent to the goal; the fingers are not in it, so they never move
    live = yaml.safe_load((output / "live_plan.yaml").read_text())
    assert live["joint_names"] == list(ARM6)
    model = PlannerSpec.from_robot(RobotConfig.from_file(ROBOT_FILE), PlannerOptions()).build_model()
    np.testing.assert_allclose(live["start"], model.default_posture, atol=1e-9)
    end = model.end_effector_positions(np.asarray(live["end"])[None])[0]
    assert np.linalg.norm(end - np.asarray(live["goal"])) == pytest.approx(live["goal_error_mm"] / 1e3)
    assert live["goal_error_mm"] < 2.0
