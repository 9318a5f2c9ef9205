"""What a live tuning session keeps across restarts (dlmioc_ros.session_memory) and a life-long
session's current results (dlmioc_ros.tuning_session), without ROS."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
import yaml

from dlmioc_ros.learning import PlannerSpec, SerialEvaluator
from dlmioc_ros.planning import ParameterSpace, PlannerOptions
from dlmioc_ros.session_memory import SessionMemory, SessionMemoryError, sidecar_path
from dlmioc_ros.training import TrainingConfig, default_bag_path
from dlmioc_ros.tuning_session import TUNER_NODE_OPTIONS, SessionConfig, TuningSession
from msg_adapters.bag_demos import load_bag_demos

DEFAULTS = {spec.name: spec.default for spec in TUNER_NODE_OPTIONS}


def test_claims_refusals_and_takes_follow_the_rules_and_survive_a_save(tmp_path: Path) -> None:
    path = sidecar_path(tmp_path / "checkpoint.pkl")
    assert path == tmp_path / "checkpoint.session.json" and sidecar_path(None) is None
    memory = SessionMemory.open(path, resume=True)  # no file yet: empty
    assert memory.claim("topic/a", "d1")
    assert not memory.claim("topic/a", "d2")  # claimed, not yet taken: a second copy is a repeat
    memory.take(["topic/a", "bag/x"])
    assert memory.claim("topic/b", "d3")
    assert memory.refuse("topic/b", "d3")  # bad: the key is free again, the message remembered
    assert not memory.claim("topic/b", "d3") and memory.claim("topic/b", "d4")  # a corrected one
    assert memory.claim("topic/c", "d5")  # claimed only: not saved
    memory.count("trajectory", 2)
    assert not memory.refuse("", "d3")  # the same bad input again: not new
    assert memory.repeated == 3
    assert memory.save() and not memory.save()  # nothing changed since
    document = json.loads(path.read_text())
    assert document["taken"] == ["bag/x", "topic/a"] and document["refused"] == ["d3"]

    again = SessionMemory.open(path, resume=True)
    assert again.dropped == {"trajectory": 2} and again.taken == {"bag/x", "topic/a"}
    assert not again.claim("topic/a") and not again.claim("topic/x", "d3")
    assert again.claim("topic/b", "d4") and again.claim("topic/c", "d5")  # claims of a killed run
    assert SessionMemory.open(path, resume=False).dropped == {}  # no checkpoint: a fresh start
    path.write_text("{not json")
    with pytest.raises(SessionMemoryError, match="unreadable"):
        SessionMemory.open(path, resume=True)


@pytest.fixture(scope="module")
def world():
    optimizer = PlannerSpec.bundled_lwr(PlannerOptions(horizon=10)).build_optimizer()
    demos, errors = load_bag_demos([default_bag_path()], optimizer.model)
    assert not errors
    return optimizer, ParameterSpace(optimizer.model.joint_names), demos


def session(world, **overrides) -> TuningSession:
    optimizer, space, _ = world
    config = SessionConfig.from_values(
        {**DEFAULTS, **overrides}, TrainingConfig(population=4, test_fraction=0.0)
    )
    return TuningSession(
        config,
        model=optimizer.model,
        space=space,
        evaluator=SerialEvaluator(optimizer),
        demos={},
        log=lambda line: None,
    )


def test_drop_counters_and_the_demos_seen_survive_a_restart(world, tmp_path: Path) -> None:
    _, _, demos = world
    first, second = list(demos.values())[:2]
    checkpoint = str(tmp_path / "tuner.ckpt")
    live = session(world, checkpoint=checkpoint, min_demos=5)
    for key, demo in (("topic/a", first), ("topic/b", second)):
        assert live.claim(key, f"digest-{key}", temporary=False)
        live.submit(key, demo, temporary=False, digest=f"digest-{key}")
    assert live.drop("trajectory", "invalid trajectory demo", key="topic/c", digest="bad")
    assert live.drop("trajectory", "discontinuity: lwr_a1_joint steps 1 rad in 0.01 s")
    live.drop("joint_state", "NaN")
    live.admit_queued(advice_weight=1.0, advice_half_life=3.0)  # saves the session memory
    live.tuner.remove_demo("topic/b")  # as outlier_policy drop does
    live.drop("outlier")
    live.close()

    resumed = session(world, checkpoint=checkpoint, min_demos=5)
    want = {"trajectory": 2, "discontinuity": 1, "joint_state": 1, "outlier": 1}
    assert resumed.dropped == want
    assert {k: v for k, v in resumed.status_values().items() if k.startswith("dropped_")} == {
        f"dropped_{k}": v for k, v in want.items()
    }
    # the recorder's history again: the demo in the checkpoint, the removed one, the bad message
    assert not resumed.claim("topic/a", "digest-topic/a", temporary=False)
    assert not resumed.claim("topic/b", "digest-topic/b", temporary=False)
    assert not resumed.claim("topic/c", "bad", temporary=False)
    assert resumed.claim("topic/new", "digest-new", temporary=False)  # announced while it was down
    assert resumed.status_values()["repeated_demos"] == 3 and list(resumed.tuner.demos) == ["topic/a"]
    assert resumed.claim("advice/a", "", temporary=True)  # advice is never a repeat
    assert resumed.drop("bag", "demo_0001: corrupt", digest="bag:demo_0001: corrupt")
    resumed.close()

    # a bad bag is read again at every start: counted once
    third = session(world, checkpoint=checkpoint, min_demos=5)
    assert not third.drop("bag", "demo_0001: corrupt", digest="bag:demo_0001: corrupt")
    assert third.dropped == {**want, "bag": 1}


def test_a_life_long_session_writes_its_results_every_few_generations_and_at_close(
    world, tmp_path: Path
) -> None:
    _, _, demos = world
    output = tmp_path / "out"
    live = session(world, output_dir=str(output), report_every=2)
    live.submit("topic/a", next(iter(demos.values())), temporary=False)
    live.admit_queued(advice_weight=1.0, advice_half_life=3.0)
    live.run_generation()
    assert not (output / "result.yaml").exists()  # generation 1 of every 2
    live.run_generation()
    assert yaml.safe_load((output / "result.yaml").read_text())["generations"] == 2
    assert {"history.csv", "learning_curve.png", "checkpoint.pkl"} <= {p.name for p in output.iterdir()}
    live.run_generation()
    live.close()  # a stop between two reports: the results are of the last generation
    result = yaml.safe_load((output / "result.yaml").read_text())
    assert result["generations"] == 3 and result["outliers"]["policy"] == "keep"
    with open(output / "history.csv") as f:
        assert [int(r["generation"]) for r in csv.DictReader(f)] == [0, 1, 2]
    assert not (output / "sensitivity.yaml").exists()  # the full report plans: at max_generations
