"""Reports (YAML/JSON, CSV, PNG, cross-validation table) and atomic files / checkpoints."""

from __future__ import annotations

import csv
import math
import json
import os
import pickle

import numpy as np
import pytest
import yaml

from dlmioc_ros.learning import (
    GenerationRecord,
    LearningError,
    PlanJob,
    SerialEvaluator,
    TunerResult,
    atomic_write_text,
    cross_validate,
    imitation_loss,
    load_checkpoint,
    plot_cross_validation,
    random_policy,
    save_checkpoint,
    split_demos,
    write_results,
)
from dlmioc_ros.learning.losses import ElbowHeight
from dlmioc_ros.learning.synthetic import noisy_joint_demo, random_reach_contexts
from dlmioc_ros.planning import MotionOptimizer, ParameterSpace, PlannerOptions
from dlmioc_ros.robot import default_lwr_model

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _history(n: int) -> tuple[GenerationRecord, ...]:
    return tuple(
        GenerationRecord(
            generation=g,
            restart=0,
            population=6,
            demos=3,
            epoch=1,
            best_loss=1.0 / (g + 1),
            median_loss=2.0 / (g + 1),
            best_permanent=1.0 / (g + 1),
            mean_loss=1.2 / (g + 1),
            best_so_far=1.0 / (g + 1),
            best_theta=np.array([2.5, 7.0]),
            evaluations=18 * (g + 1),
            failed_plans=int(g == 1),
            sigma=2.0 * 0.9**g,
            wall_time=0.5,
            elapsed=0.5 * (g + 1),
            terms={"key_points": 0.8 / (g + 1), **({"failure": 0.2} if g == 1 else {})},
        )
        for g in range(n)
    )


@pytest.fixture
def space():
    return ParameterSpace(default_lwr_model().joint_names, exposed=("task_velocity", "posture"))


def test_results_are_written_as_yaml_json_csv_and_png(tmp_path, space):
    history = _history(4)
    result = TunerResult(
        theta=np.array([2.5, 7.0]),
        mean=np.array([2.4, 7.1]),
        names=space.names,
        raw_weights={"task_velocity": 1.0, "posture": 0.14},
        loss=0.25,
        generations=4,
        evaluations=72,
        failed_plans=1,
        elapsed=2.0,
        stop={"max_generations": 4},
        history=history,
    )
    paths = write_results(tmp_path / "run", result, space)
    document = yaml.safe_load(paths["result"].read_text())
    assert document["theta"] == {"task_velocity": 2.5, "posture": 7.0}
    assert document["cma_mean"] == {"task_velocity": 2.4, "posture": 7.1}
    assert document["parameters"][0]["raw_weight"] == pytest.approx(2.5 * 0.4)
    assert document["evaluations"] == 72 and document["stop"] == {"max_generations": 4}
    rows = list(csv.DictReader(paths["history"].open()))
    assert len(rows) == 4
    assert float(rows[2]["best_loss"]) == pytest.approx(1 / 3)
    assert (
        rows[1]["failed_plans"] == "1"
        and float(rows[1]["term:failure"]) == 0.2
        and float(rows[0]["term:failure"]) == 0.0
    )
    assert paths["learning_curve"].read_bytes().startswith(PNG_MAGIC)
    as_json = write_results(tmp_path / "json", result, space, fmt="json", plot=False)
    assert json.loads(as_json["result"].read_text())["theta"]["posture"] == 7.0
    assert "learning_curve" not in as_json
    with pytest.raises(LearningError, match="fmt"):
        write_results(tmp_path, result, space, fmt="xml")


def test_split_demos_is_a_seeded_partition():
    demos = {f"d{i}": object() for i in range(10)}
    train, test = split_demos(demos, test_fraction=0.3, rng=np.random.default_rng(1))
    assert len(test) == 3 and len(train) == 7
    assert set(train) | set(test) == set(demos) and not set(train) & set(test)
    again = split_demos(demos, test_fraction=0.3, rng=np.random.default_rng(1))
    assert (list(again[0]), list(again[1])) == (list(train), list(test))
    with pytest.raises(LearningError, match="at least 2"):
        split_demos({"a": object()}, test_fraction=0.5, rng=np.random.default_rng(0))


def test_cross_validation_table_has_a_row_per_policy_and_set_with_term_contributions(tmp_path):
    model = default_lwr_model()
    evaluator = SerialEvaluator(MotionOptimizer(model, PlannerOptions(horizon=10, duration=1.5)))
    space = ParameterSpace(model.joint_names)
    rng = np.random.default_rng(5)
    theta = rng.uniform(1, 9, space.dim)
    contexts = random_reach_contexts(model, rng, 4)
    plans = evaluator.evaluate([PlanJob("c", 0, c, theta, space.decode(theta)) for c in contexts])
    demos = {
        f"d{i}": noisy_joint_demo(model, c, p.trajectory, rng, key_point_noise=0.0)
        for i, (c, p) in enumerate(zip(contexts, plans))
    }
    train, test = split_demos(demos, test_fraction=0.5, rng=rng)
    loss = imitation_loss().with_term(ElbowHeight(), 0.1)  # evaluation loss incl. an extra objective
    table = cross_validate(
        {"truth": theta, "random": random_policy(space, rng)},
        {"train": train, "test": test},
        space=space,
        loss=loss,
        model=model,
        evaluator=evaluator,
    )
    assert [(r.policy, r.demo_set) for r in table.rows] == [
        ("truth", "train"),
        ("random", "train"),
        ("truth", "test"),
        ("random", "test"),
    ]
    for row in table.rows:
        assert sum(row.terms.values()) == pytest.approx(row.total)
        assert set(row.terms) == {"key_points", "elbow_height"} and row.demos == 2
    assert table.row("truth", "test").terms["key_points"] < 1e-5  # noise-free demos (resampling only)
    assert table.row("random", "test").terms["key_points"] > 1e-3
    text = table.format()
    header = ["policy", "set", "total", "key_points", "elbow_height", "path", "cm", "timed", "cm", "failed"]
    assert text.splitlines()[0].split() == header
    # untimed demos: a path error in cm, no time-aligned one
    assert table.row("truth", "test").timing_free_cm < 0.1 < table.row("random", "test").timing_free_cm
    assert all(math.isnan(r.time_aligned_cm) for r in table.rows)
    assert len(text.splitlines()) == 2 + 4
    table.to_csv(tmp_path / "cv.csv")
    assert len(list(csv.reader((tmp_path / "cv.csv").open()))) == 5
    plot_cross_validation(tmp_path / "cv.png", table)
    assert (tmp_path / "cv.png").read_bytes().startswith(PNG_MAGIC)


def test_atomic_write_keeps_the_old_file_when_the_replace_fails(tmp_path, monkeypatch):
    target = tmp_path / "result.yaml"
    atomic_write_text(target, "old\n")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_text(target, "new\n")
    assert target.read_text() == "old\n"
    assert os.listdir(tmp_path) == ["result.yaml"]  # the temp file was removed


def test_checkpoints_round_trip_and_reject_foreign_files(tmp_path):
    path = tmp_path / "t.ckpt"
    save_checkpoint(path, {"generation": 3, "theta": np.arange(3.0)})
    state = load_checkpoint(path)
    assert state["generation"] == 3 and np.array_equal(state["theta"], np.arange(3.0))
    (tmp_path / "garbage.ckpt").write_bytes(b"not a pickle")
    with pytest.raises(LearningError, match="unreadable"):
        load_checkpoint(tmp_path / "garbage.ckpt")
    (tmp_path / "other.ckpt").write_bytes(pickle.dumps({"format": "something/else"}))
    with pytest.raises(LearningError, match="not a tuner checkpoint"):
        load_checkpoint(tmp_path / "other.ckpt")
    with pytest.raises(LearningError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.ckpt")
