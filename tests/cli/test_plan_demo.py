"""plan_demo CLI: runs in-process, prints its table, and maps bad input to exit code 2."""

from __future__ import annotations

import re

import numpy as np
import pytest

from dlmioc_ros.cli.plan_demo import arm_model, cold_and_warm, main
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions, PlanningContext, PositionGoal
from dlmioc_ros.robot import bundled_urdf_path

HEADER = (
    "solve",
    "status",
    "success",
    "goal err [mm]",
    "violation",
    "clearance [m]",
    "GN steps",
    "time [ms]",
)


def table_rows(out: str) -> dict[str, list[str]]:
    rows = {}
    for line in out.splitlines():
        fields = line.split()
        if fields and fields[0] in ("cold", "warm"):
            rows[fields[0]] = fields
    return rows


def test_default_demo_succeeds_and_prints_a_table(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert re.search(r"robot: kuka_lwr4, 7 joints, T = 20, dt = 0\.100 s", out)
    header = next(line for line in out.splitlines() if line.startswith("solve"))
    for column in HEADER:
        assert column in header
    rows = table_rows(out)
    assert set(rows) == {"cold", "warm"}
    for fields in rows.values():
        assert fields[1] == "converged" and fields[2] == "True"
        goal_err_mm, clearance = float(fields[3]), float(fields[5])
        assert goal_err_mm < 1.0
        assert clearance >= 0.02 - 1e-3  # the default scene has a sphere in the way
    # The warm start re-plans in fewer Gauss-Newton steps.
    assert int(rows["warm"][6]) < int(rows["cold"][6])
    assert "term costs (cold):" in out and "joint_velocity=" in out


def test_custom_urdf_and_end_effector(capsys):
    assert main(["--urdf", str(bundled_urdf_path()), "--end-effector", "lwr_palm", "--horizon", "10"]) == 0
    out = capsys.readouterr().out
    assert "T = 10" in out
    rows = table_rows(out)
    assert rows["cold"][2] == "True" and rows["warm"][2] == "True"
    assert rows["cold"][5] == "inf"  # no obstacles with a custom URDF


def test_custom_key_points(capsys):
    args = [
        "--urdf",
        str(bundled_urdf_path()),
        "--end-effector",
        "lwr_palm",
        "--key-points",
        "lwr_elbow,lwr_palm",
    ]
    assert main(args) == 0
    assert table_rows(capsys.readouterr().out)["cold"][2] == "True"


@pytest.mark.parametrize(
    "args",
    [
        ["--urdf", "/nonexistent/robot.urdf", "--end-effector", "lwr_palm"],
        ["--urdf", str(bundled_urdf_path())],  # --end-effector missing
        ["--urdf", str(bundled_urdf_path()), "--end-effector", "no_such_frame"],
        ["--urdf", str(bundled_urdf_path()), "--end-effector", "lwr_palm", "--key-points", "lwr_palm,bogus"],
    ],
    ids=["missing_urdf", "no_end_effector", "unknown_end_effector", "unknown_key_point"],
)
def test_bad_model_arguments_return_2(capsys, args):
    assert main(args) == 2
    captured = capsys.readouterr()
    assert captured.err.startswith("plan_demo: ")
    assert "solve" not in captured.out


def test_missing_urdf_names_the_file(capsys, tmp_path):
    missing = tmp_path / "gone.urdf"
    assert main(["--urdf", str(missing), "--end-effector", "lwr_palm"]) == 2
    assert str(missing) in capsys.readouterr().err


def test_unreachable_goal_returns_1(capsys):
    assert main(["--goal", "3", "0", "0.3"]) == 1
    rows = table_rows(capsys.readouterr().out)
    assert rows["cold"][1] == "unreachable_goal" and rows["cold"][2] == "False"


@pytest.mark.parametrize(
    "args",
    [["--horizon", "2"], ["--duration", "-1"], ["--theta", "nan"]],
    ids=["horizon", "duration", "theta"],
)
def test_bad_planner_arguments_return_2(capsys, args):
    assert main(args) == 2
    assert capsys.readouterr().err.startswith("plan_demo: ")


def test_cold_and_warm_replans_from_the_cold_plan_after_a_small_change() -> None:
    model = arm_model(None, None, None)  # the bundled arm, as plan_speed.py gets it too
    optimizer = MotionOptimizer(model, PlannerOptions(horizon=10))
    space = ParameterSpace(model.joint_names)
    theta = np.full(space.dim, 5.0)
    context = PlanningContext(
        q_start=np.asarray(model.default_posture), goal=PositionGoal([0.45, 0.45, 0.35])
    )
    cold, warm = cold_and_warm(optimizer, context, space, theta, np.random.default_rng(3))
    # the same as solving by hand: one θ-sized normal draw, 5 % around θ, warm-started from the cold plan
    near = theta * (1.0 + 0.05 * np.random.default_rng(3).standard_normal(space.dim))
    by_hand = optimizer.solve(context, space.decode(near), warm_start=cold.warm_start)
    assert cold.success and warm.success and warm.iterations < cold.iterations
    np.testing.assert_array_equal(warm.trajectory, by_hand.trajectory)
