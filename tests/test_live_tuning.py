"""The tuner node's loop and input rules without ROS (dlmioc_ros.live_tuning), on a scripted session."""

from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
import pytest

from dlmioc_ros.learning.dispatch import EvaluationCancelled
from dlmioc_ros.live_tuning import (
    LiveInputError,
    LiveInputs,
    Step,
    ThetaLatch,
    TuningLoop,
    best_plan_stamps,
    drop_reason,
    expected_frame,
    live_key,
)


class Session:
    """What TuningLoop uses of a TuningSession, scripted: ``run`` plays a generation."""

    def __init__(self, *, demos: int = 1, min_demos: int = 1, max_generations: int = 0) -> None:
        self.done = threading.Event()
        self.failure = ""
        self.tuner = SimpleNamespace(generation=0)
        self.demos, self.min_demos, self.max_generations = demos, min_demos, max_generations
        self.queued: list[tuple[str, str]] = []
        self.finished = False
        self.run: Callable[[], Any] = lambda: SimpleNamespace(generation=self.tuner.generation)

    def admit_queued(
        self, *, advice_weight: float, advice_half_life: float, advice_unit: str | None = None
    ) -> list[tuple[str, str]]:
        self.advice = (advice_weight, advice_half_life, advice_unit)
        out, self.queued = self.queued, []
        self.demos += sum(1 for _, problem in out if not problem)
        return out

    @property
    def generations_done(self) -> bool:
        return bool(self.max_generations) and self.tuner.generation >= self.max_generations

    @property
    def enough_demos(self) -> bool:
        return self.demos >= self.min_demos

    def run_generation(self) -> Any:
        record = self.run()
        self.tuner.generation += 1
        return record

    def best_changed_in(self, record: Any) -> bool:
        return record.generation == 0

    def finish(self) -> None:
        self.finished = True


class Loop:
    def __init__(self, session: Session) -> None:
        self.session = session
        self.lines: list[str] = []
        self.fatal: list[str] = []
        self.reports: list[Step] = []
        self.loop = TuningLoop(session, log=self.lines.append, fatal=self.fatal.append)  # type: ignore[arg-type]

    def step(self) -> Step:
        return self.loop.step(
            advice_weight=2.0, advice_half_life=3.0, advice_unit="seconds", report=self.reports.append
        )


def test_a_step_waits_for_demos_then_runs_one_generation_and_reports_it() -> None:
    session = Session(demos=0, min_demos=2)
    loop = Loop(session)
    session.queued = [("permanent", ""), ("permanent", "topic/a: already in use")]
    waiting = loop.step()
    assert waiting == Step([("permanent", "topic/a: already in use")]) and session.advice == (
        2.0,
        3.0,
        "seconds",
    )
    session.queued = [("temporary", "")]
    running: list[bool] = []

    def generation() -> Any:
        running.append(loop.loop.generation_running)
        return SimpleNamespace(generation=session.tuner.generation)

    session.run = generation
    first = loop.step()
    assert first.record.generation == 0 and first.best_changed and not first.ended
    assert running == [True] and not loop.loop.generation_running
    second = loop.step()
    assert second.record.generation == 1 and not second.best_changed
    assert loop.reports == [waiting, first, second]  # every step is reported


def test_the_loop_finishes_after_max_generations_and_then_does_nothing() -> None:
    session = Session(max_generations=1)
    loop = Loop(session)
    loop.step()
    assert not session.finished
    end = loop.step()
    assert end.ended and session.finished and session.done.is_set() and end.record is None
    assert loop.step() == Step() and len(loop.reports) == 2


def test_a_cancelled_generation_ends_the_loop_quietly() -> None:
    session = Session()
    loop = Loop(session)

    def cancelled() -> Any:
        loop.loop.stopping.set()  # what the node does before it cancels the evaluator
        raise EvaluationCancelled("batch 0 cancelled with 4 of 4 jobs open")

    session.run = cancelled
    end = loop.step()
    assert not end.ended and session.done.is_set() and not session.finished and not session.failure
    assert loop.lines == ["tuning stopped during generation 0: batch 0 cancelled with 4 of 4 jobs open"]
    assert not loop.loop.generation_running


def test_a_failing_generation_marks_the_session_failed_and_says_why() -> None:
    session = Session()
    loop = Loop(session)
    session.run = lambda: (_ for _ in ()).throw(RuntimeError("boom"))
    end = loop.step()
    assert end.ended and session.done.is_set() and session.failure == "RuntimeError: boom"
    assert loop.fatal[0].startswith("tuning loop stopped: RuntimeError: boom\nTraceback")
    assert loop.reports == [end]


def test_stop_waits_for_the_running_step() -> None:
    session = Session()
    loop = Loop(session)
    inside, release = threading.Event(), threading.Event()

    def blocking() -> Any:
        inside.set()
        assert release.wait(10.0)
        return SimpleNamespace(generation=0)

    session.run = blocking
    worker = threading.Thread(target=loop.step)
    worker.start()
    assert inside.wait(10.0)
    assert loop.loop.stop(timeout=0.05) is False  # still in its generation
    release.set()
    assert loop.loop.stop(timeout=10.0) is True
    worker.join(10.0)
    assert session.done.is_set() and loop.step() == Step()  # no step after a stop
    assert len(loop.reports) == 1 and loop.reports[0].record is not None  # the running one still reported


def test_live_inputs_and_names() -> None:
    inputs = LiveInputs()
    with pytest.raises(LiveInputError, match="a sketch starts at the current configuration"):
        inputs.start()
    with pytest.raises(LiveInputError, match="a grasp demo starts at the current configuration"):
        inputs.grasp("grasp_object")
    inputs.q_current = np.zeros(7)
    with pytest.raises(LiveInputError, match=r"no grasp object \(a 'grasp_object' marker\)"):
        inputs.grasp("grasp_object")
    inputs.grasp_object = "cylinder"
    q, thing = inputs.grasp("grasp_object")
    assert thing == "cylinder" and q is inputs.q_current
    assert expected_frame("", "lab") == "" and expected_frame("world", "lab") == "lab"
    assert (
        live_key("17.5", temporary=False) == "topic/17.5"
        and live_key("17.5", temporary=True) == "advice/17.5"
    )
    assert (
        drop_reason("sketch", temporary=True) == "temporary_sketch"
        and drop_reason("grasp", temporary=False) == "grasp"
    )


def test_theta_is_taken_once_per_change_and_best_plans_get_unique_stamps() -> None:
    latch = ThetaLatch()
    assert latch.take(None) is None
    best = SimpleNamespace(theta=np.array([1.0, 2.0]))
    np.testing.assert_array_equal(latch.take(best), [1.0, 2.0])
    assert latch.take(SimpleNamespace(theta=np.array([1.0, 2.0]))) is None
    np.testing.assert_array_equal(latch.take(SimpleNamespace(theta=np.array([1.0, 3.0]))), [1.0, 3.0])
    stamps = best_plan_stamps(5 * 10**9 - 2, 4)
    assert stamps == [(4, 999_999_998), (4, 999_999_999), (5, 0), (5, 1)]
    assert best_plan_stamps(0, 0) == []
