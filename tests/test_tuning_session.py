"""The live session's rules without ROS (dlmioc_ros.tuning_session): admission, state, progress, config."""

from __future__ import annotations

from pathlib import Path

import pytest

from dlmioc_ros.learning import PlannerSpec, SerialEvaluator
from dlmioc_ros.planning import ParameterSpace, PlannerOptions
from dlmioc_ros.training import TrainingConfig, default_bag_path
from dlmioc_ros.tuning_session import TUNER_NODE_OPTIONS, SessionConfig, SessionConfigError, TuningSession
from msg_adapters.bag_demos import load_bag_demos

DEFAULTS = {spec.name: spec.default for spec in TUNER_NODE_OPTIONS}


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


def test_demos_are_admitted_between_generations_and_bad_ones_dropped_and_counted(world) -> None:
    _, _, demos = world
    first, second = list(demos.values())[:2]
    live = session(world, min_demos=2)
    assert live.status_values()["state"] == "waiting_for_demos"
    live.submit("topic/a", first, temporary=False)
    live.submit("topic/a", second, temporary=False)  # the same key again
    live.submit("advice/b", second, temporary=True)
    assert live.status_values()["queued_demos"] == 3
    assert live.status_values()["state"] == "tuning"  # queued demos count towards min_demos
    outcomes = live.admit_queued(advice_weight=4.0, advice_half_life=2.0)
    assert [kind for kind, _ in outcomes] == ["permanent", "permanent", "temporary"]
    assert outcomes[0][1] == "" and "already in use" in outcomes[1][1] and outcomes[2][1] == ""
    assert live.dropped == {"permanent": 1}
    assert sorted(live.tuner.demos) == ["advice/b", "topic/a"]
    assert live.tuner.temporary_demos["advice/b"].weight == 4.0
    assert live.tuner.temporary_demos["advice/b"].half_life == 2.0
    values = live.status_values()
    assert (
        values["demos"],
        values["temporary_demos"],
        values["queued_demos"],
        values["dropped_permanent"],
    ) == (2, 1, 0, 1)
    assert live.enough_demos and not live.generations_done


def test_a_generation_reports_progress_and_the_session_ends_at_max_generations(world) -> None:
    _, _, demos = world
    live = session(world, max_generations=1)
    live.submit("topic/a", next(iter(demos.values())), temporary=False)
    live.admit_queued(advice_weight=1.0, advice_half_life=3.0)
    record = live.run_generation()
    progress = live.progress_values(record)
    assert progress["generation"] == 0 and progress["demos"] == 1
    assert progress["evaluations"] == (4 + 1) * 1  # population + the CMA mean, one demo
    assert progress["best_so_far"] == live.tuner.best.loss
    assert live.best_changed_in(record) and live.generations_done
    assert "generation 0: best" in live.progress_line(record)
    live.done.set()
    assert live.status_values()["state"] == "finished"
    live.failure = "RuntimeError: boom"
    assert live.status_values()["state"] == "failed"


def test_the_session_config_checks_its_options_and_derives_the_checkpoint(tmp_path: Path) -> None:
    training = TrainingConfig()
    config = SessionConfig.from_values({**DEFAULTS, "output_dir": str(tmp_path)}, training)
    assert config.checkpoint == tmp_path / "checkpoint.pkl" and config.bags == ()
    assert SessionConfig.from_values(DEFAULTS, training).checkpoint is None
    with pytest.raises(
        SessionConfigError, match=r"parameter evaluator must be one of \['remote', 'inprocess'\]"
    ):
        SessionConfig.from_values({**DEFAULTS, "evaluator": "cloud"}, training)
    with pytest.raises(SessionConfigError, match=r"parameter status_period must be in \[0.05, 60.0\]"):
        SessionConfig.from_values({**DEFAULTS, "status_period": 0.0}, training)
    with pytest.raises(SessionConfigError, match="world_frame must not be empty"):
        SessionConfig.from_values({**DEFAULTS, "world_frame": " "}, training)
