"""dlmioc_session, the main job, end to end: planner processes + a tuner on bag demos + a live plan."""

from __future__ import annotations

import csv
import os
from pathlib import Path

import pytest
import yaml

pytest.importorskip("rclpy")

from dlmioc_ros.cli import session  # noqa: E402
from scenarios import cold_initial_random_losses  # noqa: E402


@pytest.mark.ros
@pytest.mark.slow
def test_the_main_job_learns_from_the_sample_bags_and_plans_with_the_learned_theta(
    ros_env: dict[str, str],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # ros_env has already confined os.environ (which the session copies) to a private domain.
    monkeypatch.setenv(
        "PYTHONPATH",
        os.pathsep.join(
            filter(None, [str(Path(__file__).resolve().parents[2]), os.environ.get("PYTHONPATH")])
        ),
    )
    output = tmp_path / "session"
    domain = int(ros_env["ROS_DOMAIN_ID"])
    code = session.main(
        ["--generations", "5", "--output", str(output), "--domain-id", str(domain), "--quiet-planners"]
    )
    out = capsys.readouterr().out
    assert code == 0, out[-3000:]
    assert "stamped on the plan) is the learned one in result.yaml" in out
    assert "end-effector goal error" in out
    result = yaml.safe_load((output / "result.yaml").read_text())
    assert result["generations"] == 5 and len(result["theta"]) == 12
    # The report scores what the tuner scored: the learned/train row is result.yaml's loss.
    with open(output / "cross_validation.csv", newline="") as handle:
        table = {(row["policy"], row["set"]): float(row["total"]) for row in csv.DictReader(handle)}
    assert table[("learned", "train")] == pytest.approx(result["loss"], rel=1e-9)
    assert table[("learned", "train")] < table[("initial random", "train")]
    assert table[("learned", "test")] < table[("initial random", "test")]
    # The initial-random rows equal an in-process cold evaluation of that θ (no planner state).
    cold = cold_initial_random_losses(1)
    for demo_set in ("train", "test"):
        assert table[("initial random", demo_set)] == cold[demo_set]
    for name in ("learning_curve.png", "cross_validation.md", "cross_validation.png", "history.csv"):
        assert (output / name).is_file(), name
