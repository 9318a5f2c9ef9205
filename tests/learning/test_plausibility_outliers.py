"""Implausible demos rejected at the tuner (learning.plausibility); outliers flagged (learning.outliers)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from dlmioc_ros.learning import LearningError, PlannerSpec, SerialEvaluator
from dlmioc_ros.learning.outliers import find_outliers
from dlmioc_ros.learning.plausibility import (
    DiscontinuityError,
    check_plausible,
    find_discontinuity,
    velocity_bounds,
)
from dlmioc_ros.planning import ParameterSpace, PlannerOptions
from dlmioc_ros.recording import RecordedDemo
from dlmioc_ros.training import TrainingConfig, default_bag_path, write_report
from dlmioc_ros.tuning_session import TUNER_NODE_OPTIONS, SessionConfig, TuningSession
from msg_adapters.bag_demos import load_bag_demos
from msg_adapters.bags import DemoBagWriter

LIMITS = np.array([2.0, 1.0])
WARNINGS: list[str] = []  # what the outlier sessions warned


def test_a_step_above_margin_times_the_velocity_limit_is_a_discontinuity() -> None:
    times = np.arange(5) * 0.01
    q = np.zeros((5, 2))
    q[1:, 1] = 0.5 * 0.01 * np.arange(1, 5)  # 0.5 rad/s: plausible
    assert find_discontinuity(times, q, LIMITS) is None
    q[3:, 1] += 0.03  # + 3 rad/s in one step: above 1.5 x 1 rad/s (+ 0.01 rad tolerance)
    found = find_discontinuity(times, q, LIMITS)
    assert found is not None and (found.index, found.joint) == (2, 1)
    assert found.speed == pytest.approx(3.5) and found.limit == 1.0
    assert find_discontinuity(times, q, LIMITS, margin=4.0) is None
    match = r"discontinuity: b steps 0.035 rad in 0.01 s .* points 2 and 3"
    with pytest.raises(DiscontinuityError, match=match):
        check_plausible(times, q, LIMITS, ("a", "b"))
    assert issubclass(DiscontinuityError, LearningError)
    # a joint without a velocity limit (0 or NaN in the URDF) is not checked
    np.testing.assert_array_equal(velocity_bounds([0.0, math.nan, 1.5]), [math.inf, math.inf, 1.5])
    assert find_discontinuity(times, q, [2.0, 0.0]) is None


def quintic(model, q0: np.ndarray, q1: np.ndarray, seconds: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    times = np.arange(int(seconds * 100) + 1) * 0.01
    s = times / times[-1]
    return times, q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5)[:, None]


def test_a_bag_demo_with_a_step_above_the_velocity_limit_is_rejected_by_the_tuner_with_its_reason(
    tmp_path: Path,
) -> None:
    optimizer = PlannerSpec.bundled_lwr(PlannerOptions(horizon=10)).build_optimizer()
    model = optimizer.model
    q0 = np.clip(model.default_posture, model.lower + 0.3, model.upper - 0.3)
    times, clean = quintic(model, q0, q0 + 0.4)
    jumped = clean.copy()
    jumped[100:, 2] += 0.3  # 0.3 rad in 10 ms: 30 rad/s on lwr_a3_joint (limit 1.96 rad/s)
    writer = DemoBagWriter(tmp_path, storage="mcap")
    for k, positions in enumerate((clean, jumped)):
        writer.write(
            RecordedDemo(
                start_ns=(1_700_000_000 + 10 * k) * 10**9,
                times=times,
                positions=positions,
                joint_names=model.joint_names,
                raw_samples=len(times),
            ),
            obstacles=(),
            frame_id="world",
        )
    demos, errors = load_bag_demos([tmp_path], model)
    assert len(demos) == 1
    (error,) = errors
    assert "1700000010.000000000" in error and "discontinuity: lwr_a3_joint steps 0.3" in error
    assert "the demo is rejected" in error

    config = SessionConfig.from_values(
        {**{spec.name: spec.default for spec in TUNER_NODE_OPTIONS}},
        TrainingConfig(population=4, test_fraction=0.0),
    )
    session = TuningSession(
        config,
        model=model,
        space=ParameterSpace(model.joint_names),
        evaluator=SerialEvaluator(optimizer),
        demos=demos,
        log=lambda line: None,
    )
    for line in errors:  # what the tuner node does with every bag error
        session.drop("bag", line)
    status = session.status_values()
    assert (status["demos"], status["dropped_bag"], status["dropped_discontinuity"]) == (1, 1, 1)


def test_the_robust_z_score_flags_only_losses_far_above_the_others() -> None:
    losses = {f"d{k}": 0.002 + 0.0002 * k for k in range(7)}
    assert find_outliers(losses).flagged == ()
    report = find_outliers({**losses, "bad": 0.05, "good": 1e-5})
    assert report.flagged == ("bad",)  # a demo fitted better than the others is not suspicious
    assert report.scores["bad"] > 50 and report.scores["good"] < 0
    assert "demo bad is an outlier: loss 0.05" in report.describe("bad")
    assert find_outliers({"a": 1.0, "b": 1.0, "c": 100.0}).flagged == ()  # too few demos to judge
    equal = {f"d{k}": 1.0 for k in range(6)}
    assert find_outliers({**equal, "x": 1.3}).flagged == ()  # the scale floor: 10 % of the median
    assert find_outliers({**equal, "x": 1.5}).flagged == ("x",)
    assert find_outliers({**equal, "x": 1.5}, threshold=6.0).flagged == ()
    with pytest.raises(LearningError, match="threshold"):
        find_outliers(equal, threshold=0.0)


@pytest.fixture(scope="module")
def eight_with_one_corrupted():
    optimizer = PlannerSpec.bundled_lwr(PlannerOptions(horizon=10)).build_optimizer()
    demos, errors = load_bag_demos([default_bag_path()], optimizer.model)
    assert not errors
    demos = dict(list(demos.items())[:8])
    key = list(demos)[3]
    demo = demos[key]
    s = np.linspace(0.0, 1.0, demo.positions.shape[0])
    bump = np.zeros_like(demo.positions)
    bump[:, :4] = 0.8 * np.sin(np.pi * s)[:, None] * np.array([1.0, -1.0, 1.0, -1.0])
    model = optimizer.model
    positions = np.clip(demo.positions + bump, model.lower, model.upper)
    demos[key] = dataclasses.replace(demo, positions=positions)  # a detour no θ can explain
    return optimizer, demos, key


def outlier_session(world, policy: str) -> TuningSession:
    optimizer, demos, _ = world
    values = {spec.name: spec.default for spec in TUNER_NODE_OPTIONS}
    training = TrainingConfig(population=4, test_fraction=0.0, outlier_policy=policy)
    return TuningSession(
        SessionConfig.from_values({**values, "max_generations": 1}, training),
        model=optimizer.model,
        space=ParameterSpace(optimizer.model.joint_names),
        evaluator=SerialEvaluator(optimizer),
        demos=demos,
        log=lambda line: None,
        warn=WARNINGS.append,
    )


def test_one_corrupted_demo_among_eight_is_flagged_in_status_and_report(
    eight_with_one_corrupted, tmp_path: Path
) -> None:
    optimizer, demos, corrupted = eight_with_one_corrupted
    WARNINGS.clear()
    live = outlier_session(eight_with_one_corrupted, "keep")
    live.run_generation()
    per_demo = live.tuner.best.per_demo
    others = [v for k, v in per_demo.items() if k != corrupted]
    assert per_demo[corrupted] > 10 * max(others)
    status = live.status_values()
    assert status["outliers"] == corrupted and status["outlier_policy"] == "keep"
    assert status[f"outlier/{corrupted}/z_score"] > 3.5
    assert len(live.tuner.demos) == 8  # kept
    assert len(WARNINGS) == 1 and f"demo {corrupted} is an outlier" in WARNINGS[0] and "kept" in WARNINGS[0]
    write_report(
        live.tuner,
        config=live.config.training,
        test_demos={},
        evaluator=live.evaluator,
        output_dir=tmp_path,
        sensitivity=False,
    )
    section = yaml.safe_load((tmp_path / "result.yaml").read_text())["outliers"]
    assert section["policy"] == "keep" and section["threshold"] == 3.5
    assert [entry["demo"] for entry in section["flagged"]] == [corrupted]


def test_outlier_policy_drop_removes_the_demo_and_counts_it(eight_with_one_corrupted) -> None:
    _, _, corrupted = eight_with_one_corrupted
    WARNINGS.clear()
    live = outlier_session(eight_with_one_corrupted, "drop")
    live.run_generation()
    assert corrupted not in live.tuner.demos and len(live.tuner.demos) == 7
    assert live.status_values()["dropped_outlier"] == 1
    assert "removed from the demos" in WARNINGS[0]
