"""The planner node and RemotePlannerEvaluator: in-process graphs and real planner processes.

In-process tests run the node in a private ``rclpy.context.Context`` with ``parameter_overrides``
and a helper node, spun by an executor thread of the test.  Multi-process tests start the real
entry point (``python -m dlmioc_ros.nodes.planner``) in the test's isolated domain and stop it
with SIGTERM (then SIGKILL).  Planners are stateless (a request carries the weights, the context
and the warm start, if any) and a tuner uses only planners whose heartbeat announces its own
horizon, joints and ``planner_hash``: every remote result must equal the in-process solve bit for
bit, warm starts included.
"""

from __future__ import annotations

import math
import os
import queue
import signal
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Path as PathMsg  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

import msg_adapters as ma  # noqa: E402
from dlmioc_ros.learning.evaluators import PlanJob, PlannerSpec, SerialEvaluator, solve_job  # noqa: E402
from dlmioc_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, SENSOR_QOS, make_executor  # noqa: E402
from dlmioc_ros.nodes.planner import PlannerNode  # noqa: E402
from dlmioc_ros.learning.dispatch import DispatchOptions  # noqa: E402
from dlmioc_ros.nodes.remote_evaluator import RemotePlannerEvaluator  # noqa: E402
from dlmioc_ros.planning import (  # noqa: E402
    JointGoal,
    MotionOptimizer,
    ParameterSpace,
    PlannerOptions,
    PlanningContext,
    PositionGoal,
    Sphere,
    theta_id,
)
from dlmioc_ros.robot import ArmModel, bundled_urdf_path  # noqa: E402
from ros_isolation import wait_until  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
PLANNER_ID = "p_test"
TYPES = ma.rclpy_types()
SPEC = PlannerSpec.bundled_lwr(PlannerOptions())  # what the planner nodes of these tests run (all defaults)


def reach_jobs(
    model: ArmModel, space: ParameterSpace, contexts: int, candidates: int, seed: int
) -> list[PlanJob]:
    """``candidates`` θ around the default × ``contexts`` reaches around one sphere (deterministic)."""
    rng = np.random.default_rng(seed)
    found: list[PlanningContext] = []
    while len(found) < contexts:
        q0 = np.clip(model.default_posture + rng.normal(0.0, 0.15, model.n_joints), model.lower, model.upper)
        start = model.end_effector_positions(q0[None])[0]
        goal = start + rng.uniform([-0.3, 0.2, -0.2], [0.0, 0.45, 0.05])
        center = 0.5 * (start + goal) + np.array([0.0, 0.0, 0.12])
        if min(np.linalg.norm(goal - center), np.linalg.norm(start - center)) < 0.17:
            continue
        found.append(
            PlanningContext(
                q_start=q0, goal=PositionGoal(position=goal), obstacles=(Sphere(center=center, radius=0.05),)
            )
        )
    thetas = [space.default_theta() * (1.0 + 0.2 * rng.standard_normal(space.dim)) for _ in range(candidates)]
    return [
        PlanJob(f"demo_{c}", k, context, theta, space.decode(theta))
        for k, theta in enumerate(thetas)
        for c, context in enumerate(found)
    ]


def assert_same_results(got: Sequence[Any], want: Sequence[Any]) -> None:
    """The same plans bit for bit, and the same warm starts (the state each solve ended in)."""
    assert len(got) == len(want)
    for k, (a, b) in enumerate(zip(got, want)):
        assert (a.status, a.success) == (b.status, b.success), k
        np.testing.assert_array_equal(a.trajectory, b.trajectory, err_msg=f"job {k}")
        assert a.dt == b.dt and a.max_violation == b.max_violation, k
        assert (a.warm_start is None) == (b.warm_start is None), k
        if a.warm_start is not None:
            for part in ("trajectory", "eq_multipliers", "ineq_multipliers"):
                np.testing.assert_array_equal(
                    getattr(a.warm_start, part), getattr(b.warm_start, part), err_msg=f"job {k} {part}"
                )
            assert a.warm_start.penalty == b.warm_start.penalty, k


def heard_planners(evaluator: RemotePlannerEvaluator) -> list[str]:
    """``evaluator.live_planners()`` after taking in the heartbeats received since its last batch.

    ``Dispatcher.live_planners()`` only knows the events the last ``evaluate()`` drained, so on its
    own it cannot show planners coming up before a batch (see
    ``test_live_planners_sees_planners_heard_before_the_first_batch``).  Call between batches,
    in the thread that calls ``evaluate()`` (the dispatcher's state is that thread's).
    """
    evaluator._drain(0.0)
    return evaluator.live_planners()


def warm_started(jobs: Sequence[PlanJob], results: Sequence[Any]) -> list[PlanJob]:
    """The jobs again, each initialized from the warm start of another job's result for the same
    context (as the tuner warm-starts a candidate from a plan of the same demo)."""
    by_demo: dict[str, list[Any]] = {}
    for job, result in zip(jobs, results):
        assert result.warm_start is not None, job.demo_key
        by_demo.setdefault(job.demo_key, []).append(result.warm_start)
    out = []
    for k, job in enumerate(jobs):
        starts = by_demo[job.demo_key]
        out.append(replace(job, warm_start=starts[(k + 1) % len(starts)]))
    return out


# -- an in-process graph -----------------------------------------------------------------------


class Graph:
    """A planner node and a helper node in a private context, spun by a background executor."""

    def __init__(self, **overrides: Any) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        params = {"planner_id": PLANNER_ID, "heartbeat_period": 0.1, **overrides}
        self.planner = PlannerNode(
            context=self.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
        )
        self.helper = Node("test_helper", context=self.context)
        self.inbox: dict[str, queue.Queue] = {}
        for topic, kind in (
            ("planned_trajectory", JointTrajectory),
            ("planned_path", PathMsg),
            ("plan_results", Float64MultiArray),
            ("planner_heartbeat", DiagnosticArray),
        ):
            box = self.inbox[topic] = queue.Queue()
            self.helper.create_subscription(kind, topic, box.put, RELIABLE_QOS)
        qos = {"joint_states": SENSOR_QOS, "scene": LATCHED_QOS, "theta": LATCHED_QOS}
        kinds = {
            "joint_states": JointState,
            "scene": MarkerArray,
            "theta": Float64MultiArray,
            "goal_pose": PoseStamped,
            "goal_joints": JointState,
            f"plan_requests/{PLANNER_ID}": Float64MultiArray,
        }
        self.pubs = {
            topic: self.helper.create_publisher(kind, topic, qos.get(topic, RELIABLE_QOS))
            for topic, kind in kinds.items()
        }
        self.executor = make_executor(self.context)
        self.executor.add_node(self.planner)
        self.executor.add_node(self.helper)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        self.model = self.planner.model
        self.names = self.model.joint_names
        for topic, pub in self.pubs.items():
            wait_until(lambda: pub.get_subscription_count() > 0, 10.0, f"the planner to subscribe to {topic}")
        for topic, sub in zip(self.inbox, self.helper.subscriptions):
            wait_until(lambda: sub.get_publisher_count() > 0, 10.0, f"the planner to publish {topic}")
        self.reference = MotionOptimizer(
            PlannerSpec.bundled_lwr(PlannerOptions()).build_model(), PlannerOptions()
        )

    def publish(self, topic: str, msg: Any) -> None:
        self.pubs[topic].publish(msg)

    def counts_reach(self, **wanted: int) -> None:
        """Wait until the planner's counters reach ``wanted`` (exactly)."""
        try:
            wait_until(
                lambda: all(self.planner.session.counts()[k] == v for k, v in wanted.items()),
                10.0,
                f"counts {wanted}",
            )
        except AssertionError as err:
            raise AssertionError(f"{err}; have {self.planner.session.counts()}") from None

    def send_state(self, q: np.ndarray) -> None:
        order = list(reversed(range(len(self.names))))  # message order differs from the model's
        msg = ma.positions_to_joint_state(
            np.r_[q[order], 0.02], [self.names[i] for i in order] + ["gripper"], TYPES
        )
        self.publish("joint_states", msg)
        wait_until(
            lambda: (
                self.planner.session.q_latest is not None and np.array_equal(self.planner.session.q_latest, q)
            ),
            10.0,
            "the joint state",
        )

    def send_goal(self, position: Sequence[float], frame: str = "world") -> None:
        goal = PositionGoal(position=np.asarray(position, dtype=float))
        self.publish("goal_pose", ma.position_goal_to_pose_stamped(goal, frame, TYPES))

    def get(self, topic: str, timeout: float = 10.0) -> Any:
        return self.inbox[topic].get(timeout=timeout)

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.planner.destroy_node()
        self.helper.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def graph(ros_env: dict[str, str]) -> Iterator[Graph]:
    g = Graph()
    try:
        yield g
    finally:
        g.close()


START = np.array([0.0, -0.5, 0.0, 1.2, 0.0, -0.6, 0.0])  # LWR_DEFAULT_POSTURE
GOAL = (0.45, 0.45, 0.35)
SPHERE = Sphere(center=[0.6, 0.25, 0.45], radius=0.08)


def reference_plan(g: Graph, theta: np.ndarray, obstacles: tuple = (SPHERE,)) -> Any:
    context = PlanningContext(q_start=START, goal=PositionGoal(position=GOAL), obstacles=obstacles)
    return g.reference.solve(context, g.planner.space.decode(theta))


# -- in-process tests --------------------------------------------------------------------------


@pytest.mark.ros
def test_live_goal_pose_gives_trajectory_and_path(graph: Graph) -> None:
    graph.send_goal(GOAL)  # no joint state yet
    graph.counts_reach(dropped_goal=1)
    graph.publish("scene", ma.obstacles_to_marker_array([SPHERE], "world", TYPES))
    wait_until(lambda: len(graph.planner.session.obstacles) == 1, 10.0, "the scene")
    graph.send_state(START)
    graph.send_goal(GOAL)
    trajectory, path = graph.get("planned_trajectory"), graph.get("planned_path")
    times, q = ma.joint_trajectory_arrays(trajectory, graph.names)
    # a live plan names the θ that made it (here the default θ) in its frame id
    default_id = theta_id(graph.planner.space.default_theta())
    assert q.shape == (21, 7) and trajectory.header.frame_id == f"theta/{default_id}"
    assert path.header.frame_id == "world"
    np.testing.assert_array_equal(q[0], START)
    np.testing.assert_allclose(times, 0.1 * np.arange(21), atol=1e-9)
    np.testing.assert_array_equal(q, reference_plan(graph, graph.planner.space.default_theta()).trajectory)
    points = ma.path_points(path, expected_frame="world")
    assert points.shape == (21, 3)
    assert np.linalg.norm(points[-1] - GOAL) < 1.5e-3
    graph.counts_reach(served=1, failed=0, live_plans=1, dropped=1)


@pytest.mark.ros
def test_live_goal_joints_plans_from_the_latest_state_ignoring_extra_joints(graph: Graph) -> None:
    q_goal = np.array([0.8, 0.2, -0.3, 1.0, 0.4, -0.8, 0.5])
    latest = START + np.array([0.1, 0.0, 0.0, -0.1, 0.0, 0.0, 0.2])
    graph.send_state(START)
    graph.send_state(latest)  # the plan must leave from this one, not the first
    order = [2, 0, 6, 1, 5, 3, 4]  # message order differs from the model's
    # joints the planner does not plan (a gripper's, any other) are ignored, NaN included
    names = ["gripper", *(graph.names[i] for i in order), "other_joint"]
    graph.publish("goal_joints", JointState(name=names, position=[0.02, *q_goal[order], math.nan]))
    trajectory, path = graph.get("planned_trajectory"), graph.get("planned_path")
    times, q = ma.joint_trajectory_arrays(trajectory, graph.names)
    assert q.shape == (21, 7)
    np.testing.assert_array_equal(q[0], latest)
    assert np.max(np.abs(q[-1] - q_goal)) < 1e-3
    assert np.max(np.abs(q[-1] - START)) > 0.5  # a real motion, not the start echoed back
    np.testing.assert_allclose(times, 0.1 * np.arange(21), atol=1e-9)
    context = PlanningContext(q_start=latest, goal=JointGoal(positions=q_goal))
    reference = graph.reference.solve(
        context, graph.planner.space.decode(graph.planner.space.default_theta())
    )
    np.testing.assert_array_equal(q, reference.trajectory)
    points = ma.path_points(path, expected_frame="world")
    np.testing.assert_allclose(points, graph.model.end_effector_positions(q), atol=1e-9)
    graph.counts_reach(served=1, failed=0, live_plans=1, dropped=0)


@pytest.mark.ros
def test_robot_description_parameter_gives_the_default_plan(ros_env: dict[str, str]) -> None:
    # A trailing comment marks the text: the model must come from the parameter, not the file.
    xml = bundled_urdf_path().read_text() + "\n<!-- passed as robot_description -->\n"
    g = Graph(robot_description=xml, urdf_path="")
    try:
        assert g.planner.model_config.spec.urdf_xml == xml
        assert g.names == tuple(f"lwr_a{i}_joint" for i in range(1, 8))
        g.send_state(START)
        g.send_goal(GOAL)
        trajectory, path = g.get("planned_trajectory"), g.get("planned_path")
        q = ma.joint_trajectory_arrays(trajectory, g.names)[1]
        np.testing.assert_array_equal(
            q, reference_plan(g, g.planner.space.default_theta(), obstacles=()).trajectory
        )
        assert np.linalg.norm(ma.path_points(path, expected_frame="world")[-1] - GOAL) < 1.5e-3
        g.counts_reach(served=1, failed=0, live_plans=1)
    finally:
        g.close()


@pytest.mark.ros
def test_theta_message_changes_the_plan(graph: Graph) -> None:
    graph.send_state(START)
    graph.send_goal(GOAL)
    first = graph.get("planned_trajectory")
    default = ma.joint_trajectory_arrays(first, graph.names)[1]
    space = graph.planner.space
    theta = np.full(space.dim, 9.0)
    reordered = list(reversed(space.names))  # the label order does not matter, the names do
    graph.publish("theta", ma.theta_to_multiarray(theta, reordered, TYPES))
    wait_until(lambda: graph.planner.session.theta_source == "topic", 10.0, "θ to arrive")
    np.testing.assert_array_equal(graph.planner.session.theta, theta)
    graph.send_goal(GOAL)
    second = graph.get("planned_trajectory")
    tuned = ma.joint_trajectory_arrays(second, graph.names)[1]
    assert np.max(np.abs(tuned - default)) > 1e-3
    # each plan names its θ: a robot log can tell which policy produced a motion
    assert first.header.frame_id == f"theta/{theta_id(space.default_theta())}"
    assert second.header.frame_id == f"theta/{theta_id(theta)}" != first.header.frame_id
    np.testing.assert_array_equal(tuned, reference_plan(graph, theta, obstacles=()).trajectory)
    heartbeat = ma.diagnostic_status(graph.get("planner_heartbeat"), PLANNER_ID)
    assert heartbeat.values["theta_names"] == ",".join(space.names)
    assert heartbeat.values["theta_id"] == theta_id(theta)


def _marker(kind: int) -> MarkerArray:
    msg = ma.obstacles_to_marker_array([SPHERE], "world", TYPES, clear_previous=False)
    msg.markers[0].type = kind
    return msg


@pytest.mark.ros
def test_bad_inputs_are_dropped_and_the_node_keeps_serving(graph: Graph) -> None:
    names = list(graph.names)
    space = graph.planner.space
    nan_state = START.copy()
    nan_state[3] = math.nan
    graph.publish("joint_states", JointState(name=names, position=nan_state.tolist()))
    graph.publish("joint_states", JointState(name=["foo", *names[1:]], position=START.tolist()))
    graph.publish(
        "joint_states", JointState(name=names, position=(START + np.r_[0.0, 0.0, 0.0, 3.0, 0, 0, 0]).tolist())
    )
    graph.publish("joint_states", JointState(name=names, position=START.tolist()[:6]))
    graph.counts_reach(dropped_joint_states=4)
    assert graph.planner.session.q_latest is None
    graph.send_state(START)

    graph.publish("theta", ma.theta_to_multiarray(np.ones(2), ["posture", "orientation"], TYPES))
    graph.counts_reach(dropped_theta=1)  # (theta is keep-last-1: one at a time)
    bad_theta = ma.theta_to_multiarray(np.ones(space.dim), space.names, TYPES)
    bad_theta.data[0] = math.nan
    graph.publish("theta", bad_theta)
    graph.counts_reach(dropped_theta=2)
    assert graph.planner.session.theta_source == "default"

    nan_pose = ma.position_goal_to_pose_stamped(PositionGoal(position=GOAL), "world", TYPES)
    nan_pose.pose.position.y = math.nan
    graph.publish("goal_pose", nan_pose)
    graph.send_goal(GOAL, frame="map")  # unknown frame
    graph.publish(
        "goal_joints", JointState(name=["x1", *names[1:]], position=START.tolist())
    )  # a planned joint missing (the extra x1 does not stand in for it)
    graph.publish(
        "goal_joints", JointState(name=names, position=(START + 5.0).tolist())
    )  # outside the limits
    graph.counts_reach(dropped_goal=4)
    graph.send_goal((3.0, 0.0, 0.5))  # beyond the arm's reach: planned, fails, nothing published
    graph.counts_reach(served=1, failed=1)
    # (nothing published: the first trajectory and path received below are those of the good goal)

    graph.publish("scene", _marker(1))  # a CUBE is no obstacle type
    graph.counts_reach(dropped_scene=1)
    assert not graph.planner.session.scene_ok
    graph.send_goal(GOAL)  # refused while the scene is invalid
    graph.counts_reach(dropped_goal=5)

    # a request for another arm (a joint name this planner does not have): answered "rejected"
    job = PlanJob(
        "d",
        0,
        PlanningContext(q_start=START, goal=PositionGoal(position=GOAL)),
        space.default_theta(),
        space.decode(space.default_theta()),
    )
    bad_request = ma.encode_plan_request(job, "t/0/0", names[:-1] + ["other_a7_joint"], TYPES)
    graph.publish(f"plan_requests/{PLANNER_ID}", bad_request)
    rejected = ma.decode_plan_result(graph.get("plan_results"), names)
    assert (
        rejected.request_key,
        rejected.planner_id,
        rejected.status,
        rejected.success,
        rejected.trajectory,
    ) == ("t/0/0", PLANNER_ID, "rejected", False, None)
    assert "missing ['lwr_a7_joint'], unknown ['other_a7_joint']" in rejected.message, rejected.message
    graph.publish(f"plan_requests/{PLANNER_ID}", Float64MultiArray())  # no key: dropped, no answer
    graph.counts_reach(dropped_request=2)
    graph.publish(f"plan_requests/{PLANNER_ID}", ma.encode_plan_request(job, "t/0/1", names, TYPES))
    answer = ma.decode_plan_result(graph.get("plan_results"), names)  # the next answer is this one's
    assert answer.request_key == "t/0/1"
    assert_same_results([answer], [solve_job(graph.reference, job)])

    graph.publish("scene", ma.obstacles_to_marker_array([SPHERE], "world", TYPES))
    wait_until(lambda: graph.planner.session.scene_ok, 10.0, "a valid scene")
    graph.send_goal(GOAL)
    q = ma.joint_trajectory_arrays(graph.get("planned_trajectory"), graph.names)[1]
    np.testing.assert_array_equal(q, reference_plan(graph, space.default_theta()).trajectory)
    points = ma.path_points(graph.get("planned_path"), expected_frame="world")
    np.testing.assert_allclose(
        points, graph.model.end_effector_positions(q), atol=1e-9
    )  # this plan's path, not another's
    graph.counts_reach(served=3, failed=1, live_plans=1, dropped=4 + 2 + 5 + 1 + 2)
    assert graph.inbox["planned_trajectory"].empty() and graph.inbox["planned_path"].empty()
    heartbeat = ma.diagnostic_status(graph.get("planner_heartbeat"), PLANNER_ID)
    assert {
        "served",
        "failed",
        "dropped",
        "pending",
        "horizon",
        "theta_hash",
        "planner_hash",
        "session",
    } <= set(heartbeat.values)
    assert heartbeat.values["horizon"] == "20" and heartbeat.values["joint_names"] == ",".join(names)
    assert (
        heartbeat.values["planner_hash"] == SPEC.fingerprint()
    )  # a tuner on the bundled defaults uses this planner


@pytest.mark.ros
def test_parameters_are_validated(graph: Graph) -> None:
    planner = graph.planner
    results = planner.set_parameters([Parameter("heartbeat_period", value=math.nan)])
    assert not results[0].successful
    assert not planner.set_parameters([Parameter("heartbeat_period", value=100.0)])[0].successful
    assert not planner.set_parameters([Parameter("planner_id", value="other")])[0].successful  # read-only
    assert not planner.set_parameters([Parameter("horizon", value=30)])[0].successful
    assert planner.set_parameters([Parameter("heartbeat_period", value=0.2)])[0].successful
    assert planner.set_parameters([Parameter("use_goal_orientation", value=True)])[0].successful
    assert planner.config.heartbeat_period == 0.2 and planner.config.use_goal_orientation
    graph.get("planner_heartbeat")  # the new timer keeps beating


@pytest.mark.ros
def test_bad_start_parameters_fail_cleanly(ros_env: dict[str, str]) -> None:
    context = Context()
    rclpy.init(context=context)
    try:
        bad = (
            [("planner_id", "9lives")],
            [("heartbeat_period", 0.001)],
            [("horizon", 2.5)],
            [("key_points", ["no_such_frame"]), ("key_point_radii", [0.05])],
        )
        for overrides, match in zip(
            bad,
            ("topic-name token", "out of range", "bad parameter override", "unknown frame 'no_such_frame'"),
        ):
            with pytest.raises(ValueError, match=match):
                PlannerNode(
                    context=context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides]
                )
    finally:
        rclpy.shutdown(context=context)


@pytest.mark.ros
def test_evaluation_request_round_trip(graph: Graph) -> None:
    space = graph.planner.space
    jobs = reach_jobs(graph.model, space, contexts=2, candidates=2, seed=3)
    for k, job in enumerate(jobs):  # one request per message: one answer message each
        graph.publish(
            f"plan_requests/{PLANNER_ID}", ma.encode_plan_request(job, f"t/1/{k}", graph.names, TYPES)
        )
    answers = {}
    for _ in jobs:
        result = ma.decode_plan_result(graph.get("plan_results"), graph.names)
        answers[result.request_key] = result
    assert sorted(answers) == [f"t/1/{k}" for k in range(len(jobs))]
    cold = [solve_job(graph.reference, job) for job in jobs]
    for k, job in enumerate(jobs):
        got = answers[f"t/1/{k}"]
        assert got.planner_id == PLANNER_ID
        assert_same_results([got], [cold[k]])

    # A chunk: warm-started jobs (each from another candidate's plan of its context) and a cold
    # one in one message, answered by one message with a record per job, in order; the warm
    # starts give the in-process bits too.
    warm = warm_started(jobs, cold)
    chunk = [*warm, jobs[0]]
    keys = [f"t/2/{k}" for k in range(len(chunk))]
    graph.publish(
        f"plan_requests/{PLANNER_ID}", ma.encode_plan_requests(list(zip(keys, chunk)), graph.names, TYPES)
    )
    records = ma.decode_plan_results(graph.get("plan_results"), graph.names)
    assert [r.request_key for r in records] == keys and {r.planner_id for r in records} == {PLANNER_ID}
    want = [solve_job(graph.reference, job) for job in chunk]
    assert_same_results(records, want)
    # the planner used the warm starts: a warm-started plan differs from the cold plan of its job
    assert any(not np.array_equal(w.trajectory, c.trajectory) for w, c in zip(want, cold)), (
        "the warm starts changed nothing"
    )
    graph.counts_reach(served=len(jobs) + len(chunk), failed=0, pending=0, dropped=0)


@pytest.mark.ros
def test_remote_evaluator_survives_a_silent_planner(graph: Graph) -> None:
    """A planner that heartbeats but never answers: its jobs time out and go to the real one.
    Planners that announce another horizon or another planner_hash are never sent a job."""
    space = graph.planner.space
    helper = graph.helper
    requests: dict[str, list[Any]] = {"p_silent": [], "p_wrong": [], "p_other": []}
    for pid, box in requests.items():
        helper.create_subscription(Float64MultiArray, f"plan_requests/{pid}", box.append, RELIABLE_QOS)
    beat = helper.create_publisher(DiagnosticArray, "planner_heartbeat", RELIABLE_QOS)
    other_spec = PlannerSpec.bundled_lwr(PlannerOptions(duration=3.0))  # same arm and horizon, other plans
    assert other_spec.fingerprint() != SPEC.fingerprint()
    values = {
        "horizon": "20",
        "theta_names": ",".join(space.names),
        "joint_names": ",".join(graph.names),
        "planner_hash": SPEC.fingerprint(),
        "session": "s1",
    }

    def heartbeat() -> None:
        beat.publish(ma.diagnostics("p_silent", values, TYPES))
        beat.publish(ma.diagnostics("p_wrong", {**values, "horizon": "50"}, TYPES))
        beat.publish(ma.diagnostics("p_other", {**values, "planner_hash": other_spec.fingerprint()}, TYPES))

    timer = helper.create_timer(0.1, heartbeat)
    tuner = Node("tuner", context=graph.context)
    graph.executor.add_node(tuner)
    fallback = SerialEvaluator(graph.reference)
    options = DispatchOptions(job_timeout=1.0, max_in_flight=2, heartbeat_timeout=1.0, planner_wait=5.0)
    evaluator = RemotePlannerEvaluator(
        tuner, spec=SPEC, joint_names=graph.names, fallback=fallback, options=options, tuner_id="tuner_t"
    )
    try:
        wait_until(
            lambda: heard_planners(evaluator) == sorted([PLANNER_ID, "p_silent"]), 10.0, "both planners"
        )
        stale = ma.encode_plan_result(
            fallback.evaluate(reach_jobs(graph.model, space, 1, 1, 9))[0],
            "tuner_t/99/0",
            "p_x",
            graph.names,
            TYPES,
        )
        results_pub = helper.create_publisher(Float64MultiArray, "plan_results", RELIABLE_QOS)
        wait_until(
            lambda: results_pub.get_subscription_count() >= 2, 10.0, "the evaluator's result subscription"
        )
        jobs = reach_jobs(graph.model, space, contexts=4, candidates=2, seed=5)
        results_pub.publish(stale)  # a key of no batch of this evaluator: ignored
        results = evaluator.evaluate(jobs)
        assert_same_results(results, fallback.evaluate(jobs))
        batch = evaluator.last_batch
        assert batch["per_planner"] == {PLANNER_ID: len(jobs)} and batch["fallback"] == 0
        # p_silent got its max_in_flight jobs, let them time out and got nothing more; nothing
        # went to the incompatible p_wrong and p_other.
        assert batch["timeouts"] == batch["redispatched"] == options.max_in_flight, batch

        def silent_keys() -> list[str]:
            return [
                r.key for msg in list(requests["p_silent"]) for r in ma.decode_plan_requests(msg, graph.names)
            ]

        wait_until(lambda: len(silent_keys()) >= options.max_in_flight, 5.0, "p_silent's requests")
        assert len(silent_keys()) == options.max_in_flight and all(
            k.startswith("tuner_t/0/") for k in silent_keys()
        )
        assert requests["p_wrong"] == [] and requests["p_other"] == []
        wait_until(lambda: evaluator.stats()["stale_results"] >= 1, 5.0, "the stale result to be counted")
        assert heard_planners(evaluator) == sorted([PLANNER_ID, "p_silent"])  # (still heartbeating)
    finally:
        helper.destroy_timer(timer)
        evaluator.close()
        graph.executor.remove_node(tuner)
        tuner.destroy_node()


@pytest.mark.ros
def test_live_planners_sees_planners_heard_before_the_first_batch(graph: Graph) -> None:
    tuner = Node("tuner", context=graph.context)
    graph.executor.add_node(tuner)
    evaluator = RemotePlannerEvaluator(
        tuner, spec=SPEC, joint_names=graph.names, fallback=SerialEvaluator(graph.reference)
    )
    try:
        wait_until(
            lambda: evaluator.live_planners() == [PLANNER_ID], 5.0, "the planner (heartbeat every 0.1 s)"
        )
    finally:
        evaluator.close()
        graph.executor.remove_node(tuner)
        tuner.destroy_node()


@pytest.mark.ros
def test_remote_evaluator_sends_rejected_jobs_to_the_fallback(graph: Graph) -> None:
    space = graph.planner.space
    tuner = Node("tuner", context=graph.context)
    graph.executor.add_node(tuner)
    fallback = SerialEvaluator(graph.reference)
    evaluator = RemotePlannerEvaluator(
        tuner,
        spec=SPEC,
        joint_names=graph.names,
        fallback=fallback,
        options=DispatchOptions(planner_wait=5.0),
    )
    try:
        wait_until(lambda: heard_planners(evaluator) == [PLANNER_ID], 10.0, "the planner")
        good = reach_jobs(graph.model, space, contexts=3, candidates=1, seed=2)
        bad_goal = PositionGoal(position=good[0].context.goal.position, frame="no_such_frame")
        bad = PlanJob("bad", 0, PlanningContext(q_start=START, goal=bad_goal), good[0].theta, good[0].weights)
        with pytest.raises(ValueError, match="unknown frame 'no_such_frame'"):  # as SerialEvaluator raises
            evaluator.evaluate([*good, bad])
        assert evaluator.stats()["rejected"] == 1
        assert graph.planner.session.counts()["dropped_request"] == 1
        results = evaluator.evaluate(good)  # the planner is still used
        assert_same_results(results, fallback.evaluate(good))
        assert evaluator.last_batch["per_planner"] == {PLANNER_ID: len(good)}
        # warm-started jobs too give the in-process bits
        warm = warm_started(good, results)
        assert_same_results(evaluator.evaluate(warm), fallback.evaluate(warm))
        assert (
            evaluator.last_batch["per_planner"] == {PLANNER_ID: len(warm)}
            and evaluator.last_batch["fallback"] == 0
        )
    finally:
        evaluator.close()
        graph.executor.remove_node(tuner)
        tuner.destroy_node()


@pytest.mark.ros
def test_remote_evaluator_without_planners_uses_the_fallback(ros_env: dict[str, str]) -> None:
    context = Context()
    rclpy.init(context=context)
    tuner = Node("tuner", context=context)
    executor = make_executor(context)
    executor.add_node(tuner)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    optimizer = SPEC.build_optimizer()
    space = ParameterSpace(optimizer.model.joint_names)
    evaluator = RemotePlannerEvaluator(
        tuner,
        spec=SPEC,
        joint_names=optimizer.model.joint_names,
        fallback=SerialEvaluator(optimizer),
        options=DispatchOptions(planner_wait=0.3),
    )
    try:
        jobs = reach_jobs(optimizer.model, space, contexts=3, candidates=2, seed=1)
        results = evaluator.evaluate(jobs)
        assert_same_results(results, [solve_job(optimizer, job) for job in jobs])
        assert evaluator.last_batch["fallback"] == len(jobs) and evaluator.last_batch["remote"] == 0
        never = RemotePlannerEvaluator(
            tuner,
            spec=SPEC,
            joint_names=optimizer.model.joint_names,
            fallback=SerialEvaluator(optimizer),
            options=DispatchOptions(fallback="never"),
        )
        with pytest.raises(Exception, match="no usable planner"):
            never.evaluate(jobs[:1])
        never.close()
    finally:
        executor.shutdown(timeout_sec=5.0)
        thread.join(timeout=5.0)
        evaluator.close()
        tuner.destroy_node()
        rclpy.shutdown(context=context)


@pytest.mark.ros
def test_the_transport_node_follows_the_tuners_name_namespace_and_remaps(ros_env: dict[str, str]) -> None:
    """The transport's own node: named after the tuner (a global ``__node:=`` renames the tuner
    only), in its namespace, topics resolved with the tuner's remaps; its callbacks run without
    the tuner node being spun."""
    context = Context()
    rclpy.init(context=context, args=["--ros-args", "-r", "__node:=my_tuner"])
    tuner = Node(
        "tuner",
        namespace="/robot1",
        context=context,
        cli_args=["--ros-args", "-r", "plan_results:=/elsewhere/results"],
    )
    optimizer = SPEC.build_optimizer()
    evaluator = RemotePlannerEvaluator(
        tuner, spec=SPEC, joint_names=optimizer.model.joint_names, fallback=SerialEvaluator(optimizer)
    )
    helper = Node("helper", context=context)
    try:
        assert tuner.get_name() == "my_tuner"
        assert (evaluator.transport.node.get_name(), evaluator.transport.node.get_namespace()) == (
            "my_tuner_transport",
            "/robot1",
        )

        def subscribed() -> set[str]:
            found = helper.get_subscriber_names_and_types_by_node("my_tuner_transport", "/robot1")
            return {name for name, _ in found}

        wait_until(lambda: {"/elsewhere/results", "/robot1/planner_heartbeat"} <= subscribed(), 5.0, "topics")
        # a planner heard on the resolved heartbeat topic gets a request publisher in the namespace,
        # created by the transport's callback: nothing spins the tuner node here
        beat = helper.create_publisher(DiagnosticArray, "/robot1/planner_heartbeat", RELIABLE_QOS)
        wait_until(lambda: beat.get_subscription_count() == 1, 5.0, "the heartbeat subscription")
        beat.publish(ma.diagnostics("p_1", {"horizon": "20"}, TYPES))

        def published() -> set[str]:
            found = helper.get_publisher_names_and_types_by_node("my_tuner_transport", "/robot1")
            return {name for name, _ in found}

        wait_until(lambda: "/robot1/plan_requests/p_1" in published(), 5.0, "the request publisher")
    finally:
        evaluator.close()
        helper.destroy_node()
        tuner.destroy_node()
        rclpy.shutdown(context=context)


# -- multi-process tests -----------------------------------------------------------------------


class Planners:
    """Planner processes started from the real entry point, stopped with SIGTERM then SIGKILL."""

    def __init__(self, env: dict[str, str], tmp_path: Path) -> None:
        self.env = {
            **env,
            "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")])),
            "PYTHONUNBUFFERED": "1",
        }
        self.tmp_path = tmp_path
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: list[Any] = []
        self.killed: set[str] = set()

    def start(self, planner_id: str) -> subprocess.Popen:
        log = open(self.tmp_path / f"{planner_id}.log", "w")  # noqa: SIM115 - closed in stop()
        self.logs.append(log)
        cmd = [
            sys.executable,
            "-m",
            "dlmioc_ros.nodes.planner",
            "--ros-args",
            "-r",
            f"__node:=planner_{planner_id}",
            "-p",
            f"planner_id:={planner_id}",
            "-p",
            "heartbeat_period:=0.2",
        ]
        proc = subprocess.Popen(cmd, env=self.env, cwd=self.tmp_path, stdout=log, stderr=subprocess.STDOUT)
        self.procs[planner_id] = proc
        return proc

    def kill(self, planner_id: str) -> None:
        self.killed.add(planner_id)
        self.procs[planner_id].send_signal(signal.SIGKILL)

    def stop(self) -> dict[str, int]:
        codes = {}
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for pid, proc in self.procs.items():
            try:
                codes[pid] = proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                codes[pid] = proc.wait()
        for log in self.logs:
            log.close()
        return codes

    def log(self, planner_id: str) -> str:
        return (self.tmp_path / f"{planner_id}.log").read_text()


class Tuner:
    """A tuner-side node in a private context with a RemotePlannerEvaluator, spun in a thread."""

    def __init__(self, options: DispatchOptions) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("tuner", context=self.context)
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self.optimizer = SPEC.build_optimizer()
        self.space = ParameterSpace(self.optimizer.model.joint_names)
        self.fallback = SerialEvaluator(self.optimizer)
        self.evaluator = RemotePlannerEvaluator(
            self.node,
            spec=SPEC,
            joint_names=self.optimizer.model.joint_names,
            fallback=self.fallback,
            options=options,
        )
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.evaluator.close()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def cluster(ros_env: dict[str, str], tmp_path: Path) -> Iterator[tuple[Planners, Tuner]]:
    planners = Planners(ros_env, tmp_path)
    tuner = Tuner(DispatchOptions(job_timeout=20.0, max_in_flight=3, heartbeat_timeout=1.0))
    try:
        yield planners, tuner
    finally:
        tuner.close()
        codes = planners.stop()
        for pid, code in codes.items():
            want = -signal.SIGKILL if pid in planners.killed else 0
            assert code == want, (
                f"planner {pid} exited with {code}, expected {want}:\n{planners.log(pid)[-3000:]}"
            )


def _start_two(planners: Planners, tuner: Tuner) -> None:
    planners.start("pa")
    planners.start("pb")
    wait_until(lambda: heard_planners(tuner.evaluator) == ["pa", "pb"], 60.0, "two planner processes")


@pytest.mark.ros
@pytest.mark.slow
def test_two_planner_processes_share_a_batch(cluster: tuple[Planners, Tuner]) -> None:
    planners, tuner = cluster
    _start_two(planners, tuner)
    jobs = reach_jobs(tuner.optimizer.model, tuner.space, contexts=8, candidates=5, seed=11)
    results = tuner.evaluator.evaluate(jobs)
    cold = tuner.fallback.evaluate(jobs)
    assert_same_results(results, cold)
    batch = tuner.evaluator.last_batch
    print(f"two planners: {len(jobs)} jobs in {batch['seconds']:.2f} s: {batch}")
    assert batch["fallback"] == 0 and batch["redispatched"] == 0 and batch["timeouts"] == 0, batch
    assert set(batch["per_planner"]) == {"pa", "pb"} and all(n > 0 for n in batch["per_planner"].values()), (
        batch
    )
    assert sum(batch["per_planner"].values()) == len(jobs)

    # The next generation's way: jobs warm-started from other candidates' plans of their context.
    # Whichever process solves a job, the bits are the in-process ones.
    warm = warm_started(jobs, cold)
    assert_same_results(tuner.evaluator.evaluate(warm), tuner.fallback.evaluate(warm))
    batch = tuner.evaluator.last_batch
    assert batch["fallback"] == 0 and set(batch["per_planner"]) == {"pa", "pb"}, batch


@pytest.mark.ros
@pytest.mark.slow
def test_a_planner_killed_mid_batch_does_not_stall(cluster: tuple[Planners, Tuner]) -> None:
    planners, tuner = cluster
    _start_two(planners, tuner)
    # Kill pb the moment its second chunk is sent: its first (max_in_flight jobs) was answered,
    # the second is in flight.
    chunks_to_pb: list[int] = []
    killed = threading.Event()

    def watch(msg: Float64MultiArray) -> None:
        chunks_to_pb.append(len(ma.decode_plan_requests(msg, tuner.optimizer.model.joint_names)))
        if len(chunks_to_pb) == 2 and not killed.is_set():
            planners.kill("pb")
            killed.set()

    watcher = tuner.node.create_subscription(Float64MultiArray, "plan_requests/pb", watch, RELIABLE_QOS)
    wait_until(lambda: watcher.get_publisher_count() > 0, 10.0, "the evaluator's request publisher for pb")
    jobs = reach_jobs(tuner.optimizer.model, tuner.space, contexts=8, candidates=5, seed=12)
    results = tuner.evaluator.evaluate(jobs)
    assert killed.is_set()
    assert_same_results(results, tuner.fallback.evaluate(jobs))
    batch = tuner.evaluator.last_batch
    print(
        f"pb killed: {len(jobs)} jobs in {batch['seconds']:.2f} s, chunks sent to pb {chunks_to_pb}: {batch}"
    )
    assert batch["per_planner"]["pb"] >= 1 and batch["per_planner"]["pa"] >= 1, batch
    assert batch["redispatched"] >= 1, batch
    # pb's jobs were taken back because it fell silent (heartbeat_timeout 1 s), not after their
    # job_timeout (20 s): no job timed out
    assert batch["timeouts"] == 0, batch
    assert sum(batch["per_planner"].values()) + batch["fallback"] == len(jobs)
    assert planners.procs["pb"].wait(timeout=5.0) == -signal.SIGKILL
    assert heard_planners(tuner.evaluator) == ["pa"]
