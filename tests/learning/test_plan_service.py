"""PlanService without ROS: live goals first, chunks answered whole and in order, busy, crashes, counts."""

from __future__ import annotations

import threading
from dataclasses import dataclass, replace

import numpy as np
import pytest

from dlmioc_ros.learning import PlannerSpec
from dlmioc_ros.learning.plan_service import PlanService, ServiceBusy
from dlmioc_ros.planning import (
    CostWeights,
    ParameterSpace,
    PlannerOptions,
    PlanningContext,
    PositionGoal,
    WarmStart,
)


@dataclass(frozen=True)
class Request:
    key: str
    context: PlanningContext
    weights: CostWeights
    warm_start: WarmStart | None = None
    demo_key: str = ""


class Recorder:
    def __init__(self) -> None:
        self.events: list[tuple[str, object]] = []
        self.chunks = threading.Semaphore(0)
        self.lives = threading.Semaphore(0)
        self.tags: list[str] = []

    def on_live(self, result, tag: str = "") -> bool:
        self.events.append(("live", result))
        self.tags.append(tag)
        self.lives.release()
        return bool(result.success)

    def on_chunk(self, answers) -> None:
        self.events.append(("chunk", answers))
        self.chunks.release()


@pytest.fixture(scope="module")
def setup():
    optimizer = PlannerSpec.bundled_lwr(PlannerOptions(horizon=10)).build_optimizer()
    model = optimizer.model
    space = ParameterSpace(model.joint_names)
    q0 = np.asarray(model.default_posture)
    goal = model.end_effector_positions(q0[None])[0] + np.array([0.0, 0.15, -0.05])
    return (
        optimizer,
        PlanningContext(q_start=q0, goal=PositionGoal(position=goal)),
        space.decode(space.default_theta()),
    )


def test_chunks_are_answered_whole_in_order_with_the_in_process_bits(setup) -> None:
    optimizer, context, weights = setup
    rec = Recorder()
    service = PlanService(
        optimizer, max_pending=10, on_live=rec.on_live, on_chunk=rec.on_chunk, log_error=print
    )
    try:
        cold = optimizer.solve(context, weights)
        service.submit_chunk(
            [Request("k0", context, weights), Request("k1", context, weights, cold.warm_start)]
        )
        assert rec.chunks.acquire(timeout=60)
        ((kind, answers),) = rec.events
        assert kind == "chunk" and [key for key, _ in answers] == ["k0", "k1"]
        np.testing.assert_array_equal(answers[0][1].trajectory, cold.trajectory)
        warm = optimizer.solve(context, weights, warm_start=cold.warm_start)
        np.testing.assert_array_equal(answers[1][1].trajectory, warm.trajectory)
        assert service.counts() == {"served": 2, "failed": 0, "live_plans": 0, "pending": 0}
    finally:
        service.close()


def test_live_goals_jump_the_queue_and_a_full_service_refuses_whole_submissions(setup) -> None:
    optimizer, context, weights = setup
    rec = Recorder()
    gate = threading.Event()  # holds the worker inside the first chunk's callback

    def slow_chunk(answers) -> None:
        rec.on_chunk(answers)
        gate.wait(timeout=60)

    service = PlanService(optimizer, max_pending=3, on_live=rec.on_live, on_chunk=slow_chunk, log_error=print)
    try:
        service.submit_chunk([Request("first", context, weights)])
        assert rec.chunks.acquire(timeout=60)  # the worker now waits in slow_chunk
        service.submit_chunk([Request("a", context, weights), Request("b", context, weights)])
        with pytest.raises(ServiceBusy, match="2 plans are pending"):
            service.submit_chunk([Request("c", context, weights), Request("d", context, weights)])
        service.submit_live(context, weights)  # 3 pending: the limit
        with pytest.raises(ServiceBusy):
            service.submit_live(context, weights)
        gate.set()
        assert rec.lives.acquire(timeout=60) and rec.chunks.acquire(timeout=60)
        assert [kind for kind, _ in rec.events] == ["chunk", "live", "chunk"]  # the live goal went first
        assert [key for key, _ in rec.events[2][1]] == ["a", "b"]
        assert service.counts() == {"served": 4, "failed": 0, "live_plans": 1, "pending": 0}
    finally:
        gate.set()
        service.close()


def test_a_crashing_job_answers_exception_and_its_chunk_still_goes_out(setup) -> None:
    optimizer, context, weights = setup
    rec = Recorder()
    errors: list[str] = []
    bad = Request("bad", context, weights=None)  # type: ignore[arg-type]  # the optimizer raises on it
    service = PlanService(
        optimizer, max_pending=5, on_live=rec.on_live, on_chunk=rec.on_chunk, log_error=errors.append
    )
    try:
        service.submit_chunk([bad, Request("good", context, weights)])
        assert rec.chunks.acquire(timeout=60)
        ((_, answers),) = rec.events
        assert (
            answers[0][0] == "bad"
            and answers[0][1].status in ("exception", "rejected")
            and not answers[0][1].success
        )
        assert answers[1][0] == "good" and answers[1][1].success
        assert service.counts()["failed"] == 1 and service.counts()["pending"] == 0
    finally:
        service.close()


def test_a_live_goal_keeps_the_weights_it_was_submitted_with_and_hands_back_its_tag(setup) -> None:
    optimizer, context, weights = setup
    rec = Recorder()
    gate = threading.Event()  # holds the worker in a chunk while the live goals queue up

    def slow_chunk(answers) -> None:
        rec.on_chunk(answers)
        gate.wait(timeout=60)

    other = replace(weights, task_velocity=weights.task_velocity * 20.0)
    service = PlanService(optimizer, max_pending=5, on_live=rec.on_live, on_chunk=slow_chunk, log_error=print)
    try:
        service.submit_chunk([Request("first", context, weights)])
        assert rec.chunks.acquire(timeout=60)
        service.submit_live(context, weights, tag="theta-a")
        service.submit_live(context, other, tag="theta-b")  # a new θ arrives meanwhile
        gate.set()
        assert rec.lives.acquire(timeout=60) and rec.lives.acquire(timeout=60)
        # live goals are served newest first (front of the queue); each with its own weights and tag
        lives = {
            tag: result for (kind, result), tag in zip((e for e in rec.events if e[0] == "live"), rec.tags)
        }
        assert set(lives) == {"theta-a", "theta-b"}
        np.testing.assert_array_equal(
            lives["theta-a"].trajectory, optimizer.solve(context, weights).trajectory
        )
        np.testing.assert_array_equal(lives["theta-b"].trajectory, optimizer.solve(context, other).trajectory)
        assert not np.array_equal(lives["theta-a"].trajectory, lives["theta-b"].trajectory)
    finally:
        gate.set()
        service.close()
