"""The planner node's rules without ROS (dlmioc_ros.planner_session): parameters, inputs, requests."""

from __future__ import annotations

import threading
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from dlmioc_ros.learning import PlannerSpec
from dlmioc_ros.planning import (
    JointGoal,
    ParameterSpace,
    PlannerOptions,
    PlanningContext,
    PlanningError,
    PositionGoal,
    Sphere,
)
from dlmioc_ros.planner_session import (
    INPUTS,
    JOINT_LIMIT_TOLERANCE,
    PLANNER_NODE_OPTIONS,
    PlannerConfig,
    PlannerConfigError,
    PlannerInputError,
    PlannerSession,
    live_plan_refusal,
)

DEFAULTS = {spec.name: spec.default for spec in PLANNER_NODE_OPTIONS}
SPEC = PlannerSpec.bundled_lwr(PlannerOptions(horizon=10))
START = np.array([0.0, -0.5, 0.0, 1.2, 0.0, -0.6, 0.0])


class Planner:
    """A session whose service callbacks are recorded."""

    def __init__(self, **overrides: Any) -> None:
        self.optimizer = SPEC.build_optimizer()
        self.config = PlannerConfig.from_values({**DEFAULTS, **overrides}, default_id="planner_7")
        self.chunks: list[list[tuple[str, Any]]] = []
        self.answered = threading.Event()
        self.space = ParameterSpace(self.optimizer.model.joint_names)
        self.session = PlannerSession(
            self.optimizer,
            self.space,
            self.config,
            fingerprint=SPEC.fingerprint(),
            on_live=lambda result, tag: True,
            on_chunk=self._on_chunk,
            log_error=lambda text: None,
        )

    def _on_chunk(self, answers: list[tuple[str, Any]]) -> None:
        self.chunks.append(answers)
        self.answered.set()

    def request(self, key: str, goal: Any = None) -> SimpleNamespace:
        goal = goal if goal is not None else PositionGoal(position=np.array([0.45, 0.3, 0.5]))
        weights = self.space.decode(self.space.default_theta())
        context = PlanningContext(q_start=START, goal=goal)
        return SimpleNamespace(key=key, demo_key="d", context=context, weights=weights, warm_start=None)


@pytest.fixture
def planner() -> Any:
    made = Planner()
    yield made
    made.session.close()


def test_the_config_checks_every_parameter() -> None:
    config = PlannerConfig.from_values(DEFAULTS, default_id="planner_42")
    assert (config.planner_id, config.world_frame, config.heartbeat_period, config.max_pending) == (
        "planner_42",
        "world",
        0.5,
        1000,
    )
    assert config.live_requests and not config.use_goal_orientation
    for overrides, match in (
        ({"planner_id": "9lives"}, "topic-name token"),
        ({"planner_id": "a-b"}, "topic-name token"),
        ({"heartbeat_period": 100.0}, r"heartbeat_period must be in \[0.05, 60.0\]"),
        ({"heartbeat_period": float("nan")}, "heartbeat_period must be finite"),
        ({"max_pending": 0}, "max_pending must be in"),
        ({"world_frame": " "}, "world_frame must not be empty"),
    ):
        with pytest.raises(PlannerConfigError, match=match):
            PlannerConfig.from_values({**DEFAULTS, **overrides}, default_id="p")
    writable = {spec.name for spec in PLANNER_NODE_OPTIONS if not spec.read_only}
    assert writable == {"use_goal_orientation", "heartbeat_period"}


def test_joint_states_are_clipped_within_the_tolerance_and_refused_beyond(planner: Planner) -> None:
    session, model = planner.session, planner.optimizer.model
    near = START.copy()
    near[3] = model.upper[3] + 0.5 * JOINT_LIMIT_TOLERANCE
    session.set_joint_state(near)
    assert session.q_latest[3] == model.upper[3]  # clipped into the limit
    far = START.copy()
    far[1] = model.lower[1] - 0.1
    with pytest.raises(PlannerInputError, match=rf"for joints \['{model.joint_names[1]}'\]"):
        session.set_joint_state(far)
    assert session.q_latest[1] == START[1]  # the previous state stays
    with pytest.raises(PlannerInputError, match="goal_joints position leave the joint limits"):
        session.joint_goal(START + 5.0)
    assert isinstance(session.joint_goal(START), JointGoal)


def test_live_goals_need_a_joint_state_a_valid_scene_and_known_frames(planner: Planner) -> None:
    session = planner.session
    goal = PositionGoal(position=np.array([0.45, 0.3, 0.5]))
    with pytest.raises(PlannerInputError, match="no valid joint state"):
        session.live_context(goal)
    session.set_joint_state(START)
    sphere = Sphere(center=[0.6, 0.25, 0.45], radius=0.08)
    session.set_scene([sphere])
    context = session.live_context(goal)
    assert context.obstacles == (sphere,) and np.array_equal(context.q_start, START)
    error = session.scene_failed(ValueError("a CUBE is no obstacle"))
    assert "live planning is off until a valid scene arrives" in str(error) and not session.scene_ok
    assert session.heartbeat_level() == (1, "invalid scene: live planning off")
    with pytest.raises(PlannerInputError, match="the last scene message was invalid"):
        session.live_context(goal)
    session.set_scene([])
    assert session.scene_ok and session.heartbeat_level() == (0, "ok")
    with pytest.raises(Exception, match="unknown frame 'no_such_frame'"):
        session.live_context(PositionGoal(position=np.zeros(3), frame="no_such_frame"))
    session.check_frame("", "PoseStamped")
    session.check_frame("world", "PoseStamped")
    with pytest.raises(PlannerInputError, match="PoseStamped.header.frame_id 'map' is not the world frame"):
        session.check_frame("map", "PoseStamped")
    with pytest.raises(PlannerInputError, match=r"MarkerArray.markers\[2\]"):
        session.check_marker_frames(["world", None, "camera"])


def test_theta_must_fit_the_space(planner: Planner) -> None:
    session = planner.session
    assert session.theta_source == "default"
    with pytest.raises(PlanningError):
        session.set_theta(np.ones(2))
    session.set_theta(np.full(planner.space.dim, 2.0))
    assert session.theta_source == "topic" and np.all(session.theta == 2.0)


def test_requests_are_rejected_answered_busy_or_queued_and_counted(planner: Planner) -> None:
    session = planner.session
    broken = SimpleNamespace(key="t/0/0", planner_id="", error=PlanningError("cannot decode"))
    elsewhere = planner.request("t/0/1", PositionGoal(position=np.zeros(3), frame="no_such_frame"))
    refusals = session.submit_requests([broken, elsewhere, planner.request("t/0/2")])
    assert [(r.key, r.status) for r in refusals] == [("t/0/0", "rejected"), ("t/0/1", "rejected")]
    assert "cannot decode" in refusals[0].message and "no_such_frame" in refusals[1].message
    assert planner.answered.wait(30.0)  # the good request of the message, answered as a chunk
    assert [key for key, _ in planner.chunks[0]] == ["t/0/2"]
    assert session.refuse(None, PlanningError("no key")).key is None
    counts = session.counts()
    assert counts["dropped_request"] == 3 and counts["dropped"] == 3 and counts["served"] == 1
    assert set(counts) >= {f"dropped_{name}" for name in INPUTS} | {
        "served",
        "failed",
        "pending",
        "live_plans",
    }


def test_a_chunk_beyond_max_pending_is_answered_busy() -> None:
    made = Planner(max_pending=1)
    try:
        refusals = made.session.submit_requests([made.request("a"), made.request("b")])
        assert [(r.key, r.status) for r in refusals] == [("a", "busy"), ("b", "busy")]
        assert refusals[0].message == "planner planner_7 has 1 plans pending"
        assert made.session.counts()["dropped_request"] == 2
    finally:
        made.session.close()


def test_the_heartbeat_announces_what_a_tuner_matches_on(planner: Planner) -> None:
    values = planner.session.heartbeat_values()
    assert values["horizon"] == 10 and values["planner_hash"] == SPEC.fingerprint()
    assert values["joint_names"] == ",".join(planner.optimizer.model.joint_names)
    assert values["theta_names"] == ",".join(planner.space.names) and len(str(values["theta_hash"])) == 8
    assert values["theta_source"] == "default" and len(str(values["session"])) == 8
    other = Planner()
    try:
        assert other.session.heartbeat_values()["session"] != values["session"]  # new at every start
    finally:
        other.session.close()


def test_a_failed_live_plan_is_never_published() -> None:
    failed = SimpleNamespace(
        success=False, trajectory=None, status="infeasible", message="sphere", max_violation=0.25
    )
    assert (
        live_plan_refusal(failed)
        == "live plan failed (infeasible): sphere; violation 0.25; nothing published"
    )
    ok = SimpleNamespace(success=True, trajectory=np.zeros((3, 7)))
    assert live_plan_refusal(ok) is None
