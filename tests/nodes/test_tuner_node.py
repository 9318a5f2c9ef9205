"""The tuner node with the real planner and demo_recorder entry points, and in-process.

Multi-process tests start ``python -m dlmioc_ros.nodes.<node>`` in the test's isolated ROS domain
(``ros_env``) and watch them from a helper node in a private ``rclpy`` context of the test process
(``tuner/progress``, ``theta``, ``planner_heartbeat``); they wait for matching before sending and
stop every process with SIGTERM, then SIGKILL, asserting exit codes (see ``check_exit``).
In-process tests run a ``TunerNode`` in a private context with ``parameter_overrides`` and
``evaluator:=inprocess``.

Sizes are small (horizon 12, 4-8 demos, λ = 6-8, ≤ 14 generations).  Planners are stateless (a
request carries the weights, the context and the warm start), so a remote plan equals the
in-process one.  Demos come from the virtual teacher of ``tests/scenarios.py`` (oracle plans at a
hidden θ* plus a small wobble).
"""

from __future__ import annotations

import collections
import csv
import math
import os
import queue
import re
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PointStamped  # noqa: E402
from nav_msgs.msg import Path as PathMsg  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

import msg_adapters as ma  # noqa: E402
from dlmioc_ros.nodes.common import DEMO_QOS, LATCHED_QOS, RELIABLE_QOS, make_executor  # noqa: E402
from dlmioc_ros.nodes.tuner import TunerNode  # noqa: E402
from dlmioc_ros.planning import GraspObject, ParameterSpace, PlanningContext, Sphere  # noqa: E402
from dlmioc_ros.learning import PlanJob  # noqa: E402
from msg_adapters.bags import DemoBagWriter, read_demo_bags  # noqa: E402
from dlmioc_ros.processes import node_command, stop_node_process  # noqa: E402
from msg_adapters.bag_demos import load_bag_demos  # noqa: E402
from ros_isolation import wait_for_message, wait_until  # noqa: E402
from scenarios import HORIZON, HZ, THETA_B, Teacher  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TYPES = ma.rclpy_types()
SEED = 1
POPULATION = 8
PLANNER = {"horizon": HORIZON, "heartbeat_period": 0.2}
# tuner/progress is volatile and a tuner with enough demos starts at once, so the tests gate the first
# generation until their helper hears the tuner: with planner_wait (a remote generation waits this
# long for a first planner; the planners start after the tuner matched) or with min_demos (the last
# demo comes from the test).
TUNER = {
    "horizon": HORIZON,
    "population": POPULATION,
    "seed": SEED,
    "heartbeat_timeout": 1.0,
    "planner_wait": 30.0,
}
RECORDER = {
    "horizon": HORIZON,
    "rest_duration": 0.3,
    "pre_roll": 0.1,
    "post_roll": 0.1,
    "max_gap": 1.0,
    "status_period": 0.2,
}
SPEEDUP = 3.0  # joint states: stamps 10 ms apart, sent every 10/SPEEDUP ms


@pytest.fixture(scope="module")
def teacher() -> Teacher:
    return Teacher.make()


# -- the graph: node processes + a watching helper node -------------------------------------------


class Graph:
    """Node processes from the real entry points, and a helper node in a private context."""

    def __init__(self, env: dict[str, str], tmp_path: Path) -> None:
        self.env = {
            **env,
            "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")])),
            "PYTHONUNBUFFERED": "1",
            "RCUTILS_COLORIZED_OUTPUT": "0",
        }
        self.tmp_path = tmp_path
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}  # the log of the latest process under each name
        self.starts: dict[str, int] = {}
        self.killed: set[str] = set()
        self.lock = threading.Lock()
        self.progress: list[dict[str, str]] = []
        self.thetas: list[tuple[np.ndarray, int]] = []  # (θ in space order, progress messages seen before it)
        self.served: dict[str, int] = {}
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("tuner_test_helper", context=self.context)
        self.names = Teacher.make().space.names
        self.subs = [
            self.node.create_subscription(DiagnosticArray, "tuner/progress", self._on_progress, RELIABLE_QOS),
            self.node.create_subscription(Float64MultiArray, "theta", self._on_theta, LATCHED_QOS),
            self.node.create_subscription(
                DiagnosticArray, "planner_heartbeat", self._on_heartbeat, RELIABLE_QOS
            ),
        ]
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    # callbacks (executor thread)
    def _on_progress(self, msg: DiagnosticArray) -> None:
        values = ma.diagnostic_status(msg, "tuner").values
        with self.lock:
            self.progress.append(values)

    def _on_theta(self, msg: Float64MultiArray) -> None:
        theta = ma.multiarray_theta(msg, self.names)
        with self.lock:
            self.thetas.append((theta, len(self.progress)))

    def _on_heartbeat(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            values = ma.diagnostic_status(msg, status.name).values
            with self.lock:
                self.served[status.name] = int(values["served"])

    # processes
    def start(
        self, name: str, module: str, params: dict[str, Any], *, node_name: str | None = None
    ) -> subprocess.Popen:
        cmd = node_command(module, params, node_name=node_name)
        self.starts[name] = self.starts.get(name, 0) + 1
        log_path = self.tmp_path / f"{name}.{self.starts[name]}.log"
        self.logs[name] = log_path
        with open(log_path, "w") as log:
            proc = subprocess.Popen(
                cmd, env=self.env, cwd=self.tmp_path, stdout=log, stderr=subprocess.STDOUT
            )
        self.procs[name] = proc
        return proc

    def planner(self, planner_id: str) -> subprocess.Popen:
        return self.start(planner_id, "planner", {"planner_id": planner_id, **PLANNER}, node_name=planner_id)

    def log(self, name: str) -> str:
        return self.logs[name].read_text()

    def wait_log(self, name: str, text: str, timeout: float) -> str:
        def seen() -> str | None:
            log = self.log(name)
            if text in log:
                return log
            if "tuning loop stopped" in log:
                raise AssertionError(f"{name}: the tuning loop died:\n{log[-3000:]}")
            if self.procs[name].poll() is not None:
                raise AssertionError(
                    f"{name} exited with {self.procs[name].returncode} before {text!r}:\n{log[-3000:]}"
                )
            return None

        try:
            return wait_until(seen, timeout, f"{text!r} in the log of {name}")
        except AssertionError as err:
            raise AssertionError(f"{err}\n--- {name} log tail ---\n{self.log(name)[-3000:]}") from None

    def kill(self, name: str) -> None:
        self.killed.add(name)
        self.procs[name].send_signal(signal.SIGKILL)

    def stop(self, name: str, timeout: float = 15.0) -> int:
        return stop_node_process(self.procs[name], timeout=timeout)

    def retire(self, name: str, timeout: float = 15.0) -> int:
        """Stop a node that has done its part; it is no longer watched (its log stays)."""
        code = self.stop(name, timeout)
        del self.procs[name]
        return code

    def wait_tuner(self, timeout: float = 60.0) -> None:
        """The tuner's progress publisher matched the helper and it logged that it is ready."""
        wait_until(lambda: self.subs[0].get_publisher_count() > 0, timeout, "tuner/progress to match")
        self.wait_log("tuner", "tuner ready", timeout)

    def generations(self, name: str) -> list[int]:
        """Generation numbers the node logged, in order (its own record, independent of DDS)."""
        return [
            int(line.split("]: generation ")[1].split(":")[0])
            for line in self.log(name).splitlines()
            if "]: generation " in line
        ]

    def wait_ready(self, planners: tuple[str, ...] = (), tuner: bool = True, timeout: float = 60.0) -> None:
        def ready() -> bool:
            for name, proc in self.procs.items():
                if proc.poll() is not None and name not in self.killed:
                    raise AssertionError(f"{name} exited with {proc.returncode}:\n{self.log(name)[-3000:]}")
            with self.lock:
                beating = all(p in self.served for p in planners)
            return beating and (not tuner or self.subs[0].get_publisher_count() > 0)

        wait_until(ready, timeout, f"planners {planners} and the tuner")

    def progress_values(self, key: str) -> list[str]:
        with self.lock:
            return [p.get(key, "") for p in self.progress]

    def close(self) -> dict[str, int]:
        codes = {}
        for name in reversed(list(self.procs)):  # one at a time, the last started first
            codes[name] = self.stop(name)
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        return codes


def check_exit(name: str, code: int, want: int, log: str) -> None:
    # run_node treats rclpy's SIGTERM shutdown race (RCLError, ros2/rclpy#398) as a clean stop,
    # so a node stopped with SIGTERM must exit 0.
    if code != want:
        raise AssertionError(f"{name} exited with {code}, expected {want}:\n{log[-3000:]}")


@pytest.fixture
def graph(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Graph]:
    g = Graph(ros_env, tmp_path)
    try:
        yield g
    finally:
        codes = g.close()
        for name, code in codes.items():
            check_exit(name, code, -signal.SIGKILL if name in g.killed else 0, g.log(name))


def learned_theta(output: Path, names: tuple[str, ...]) -> np.ndarray:
    result = yaml.safe_load((output / "result.yaml").read_text())
    return np.array([result["theta"][n] for n in names])


def history(output: Path) -> list[dict[str, str]]:
    with open(output / "history.csv") as f:
        return list(csv.DictReader(f))


def held_out(teacher: Teacher, seed: int = 101, count: int = 5) -> dict:
    """Noise-free demos of θ* on obstacle-free reaches no tuner saw."""
    rng = np.random.default_rng(seed)
    contexts, plans = teacher.contexts(rng, count, teacher.theta(), obstacle=False)
    return {f"held/{k}": teacher.demo(c, p, rng, noise=0.0) for k, (c, p) in enumerate(zip(contexts, plans))}


def extra_demo(teacher: Teacher, seed: int = 21) -> JointTrajectory:
    """One more demo of θ*, as the message a recorder would publish."""
    rng = np.random.default_rng(seed)
    (_,), (plan,) = teacher.contexts(rng, 1, teacher.theta(), obstacle=False)
    msg = ma.trajectory_to_joint_trajectory(
        teacher.motion(plan, rng, noise=0.005), 1.0 / HZ, teacher.model.joint_names, TYPES
    )
    msg.header.stamp = TYPES.Time(sec=1_760_000_000, nanosec=0)
    return msg


def demo_bags(teacher: Teacher, out: Path, count: int, *, seed: int = 1) -> list[Path]:
    rng = np.random.default_rng(seed)
    contexts, plans = teacher.contexts(rng, count, teacher.theta(), obstacle=False)
    return teacher.write_bags(out, contexts, plans, rng, noise=0.005)


# -- 1. recorder -> tuner -> planner ----------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.slow
def test_recorded_demos_train_a_policy_that_beats_the_random_start(
    graph: Graph, teacher: Teacher, tmp_path: Path
) -> None:
    demos = 6
    rng = np.random.default_rng(SEED)
    contexts, plans = teacher.chained_contexts(rng, demos, teacher.theta())
    stream = [np.asarray(contexts[0].q_start)] * int(0.6 * HZ)
    for plan in plans:
        stream += list(teacher.motion(plan, rng, noise=0.005)[1:]) + [np.asarray(plan.trajectory[-1])] * int(
            0.6 * HZ
        )

    graph.planner("planner_1")
    graph.start("recorder", "demo_recorder", {"output_dir": str(tmp_path / "demos"), **RECORDER})
    output = tmp_path / "result"
    graph.start(
        "tuner", "tuner", {**TUNER, "min_demos": demos, "max_generations": 8, "output_dir": str(output)}
    )
    joints = graph.node.create_publisher(
        JointState, "joint_states", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    )
    recorder_status: list[dict[str, str]] = []
    graph.node.create_subscription(
        DiagnosticArray,
        "demo_recorder/status",
        lambda m: recorder_status.append(ma.diagnostic_status(m, "demo_recorder").values),
        RELIABLE_QOS,
    )
    graph.wait_tuner()
    graph.wait_ready(planners=("planner_1",))

    def wired() -> bool:  # recorder -> tuner on demos/trajectory, and the recorder on joint_states
        subs = {i.node_name for i in graph.node.get_subscriptions_info_by_topic("/demos/trajectory")}
        pubs = {i.node_name for i in graph.node.get_publishers_info_by_topic("/demos/trajectory")}
        return "tuner" in subs and "demo_recorder" in pubs and joints.get_subscription_count() > 0

    wait_until(wired, 30.0, "recorder, tuner and the joint_states publisher to match")
    # The helper's view of the graph can run ahead of the recorder's own matching: wait until the
    # recorder itself reports its joint_states publisher and its demos/trajectory subscriber (the tuner).
    wait_for_message(
        recorder_status,
        lambda v: int(v.get("joint_state_publishers", 0)) >= 1 and int(v.get("demo_subscribers", 0)) >= 1,
        30.0,
        "the recorder to report its matched joint_states publisher and the tuner",
    )

    stamp_ns = 1_700_000_000 * 10**9
    names = list(teacher.model.joint_names)
    period, next_time = 1.0 / (HZ * SPEEDUP), time.monotonic()
    for q in stream:
        stamp_ns += int(1e9 / HZ)
        stamp = TYPES.Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        joints.publish(ma.positions_to_joint_state(np.asarray(q), names, TYPES, stamp=stamp))
        next_time += period
        time.sleep(max(0.0, next_time - time.monotonic()))

    log = graph.wait_log("tuner", "tuning finished", 120.0)
    assert log.count("added permanent demo topic/") == demos, log[-3000:]
    bagged, errors = read_demo_bags(tmp_path / "demos")
    assert len(bagged) == demos and errors == []
    assert graph.progress_values("demos")[-1] == str(demos)
    remote = [int(v) for v in graph.progress_values("remote_remote")]
    assert remote and min(remote) > 0, graph.progress[-1]  # the planner node computed the generations
    assert graph.served["planner_1"] > 0

    theta = learned_theta(output, teacher.space.names)
    x0 = teacher.initial_policy(SEED)
    oracle, learned, random = teacher.losses([teacher.theta(), theta, x0], held_out(teacher))
    print(f"held-out loss: oracle {oracle:.5f}, learned {learned:.5f}, initial random {random:.5f}")
    assert learned < 0.5 * random


# -- 2. bag replay ------------------------------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.slow
def test_bag_replay_trains_through_the_node(graph: Graph, teacher: Teacher, tmp_path: Path) -> None:
    demo_bags(teacher, tmp_path / "bags", 8)
    output = tmp_path / "result"
    graph.start(
        "tuner",
        "tuner",
        {**TUNER, "bags": [str(tmp_path / "bags")], "max_generations": 6, "output_dir": str(output)},
    )
    graph.wait_tuner()
    graph.planner("planner_1")
    graph.wait_ready(planners=("planner_1",))
    log = graph.wait_log("tuner", "tuning finished", 120.0)
    assert "6 train demos, 2 held out" in log
    assert graph.generations("tuner") == list(range(6))
    assert [int(v) for v in graph.progress_values("generation")] == list(range(6))
    rows = history(output)
    assert [int(r["generation"]) for r in rows] == list(range(6))
    first, last = float(rows[0]["best_so_far"]), float(rows[-1]["best_so_far"])
    assert last < first, (first, last)
    assert (output / "cross_validation.md").is_file()
    theta = learned_theta(output, teacher.space.names)
    # the latched θ a late joiner gets is the result's, bit for bit
    late: queue.Queue[Float64MultiArray] = queue.Queue()
    graph.node.create_subscription(Float64MultiArray, "theta", late.put, LATCHED_QOS)
    np.testing.assert_array_equal(ma.multiarray_theta(late.get(timeout=10.0), teacher.space.names), theta)
    with graph.lock:
        assert graph.thetas, "no θ was published"
        np.testing.assert_array_equal(graph.thetas[-1][0], theta)
        assert len(graph.thetas) >= 2  # it was published again as the best improved


# -- 2b. best plans and their paths from a planner node ------------------------------------------------


@pytest.mark.ros
def test_best_plans_and_paths_are_published_with_a_planner_node(
    graph: Graph, teacher: Teacher, tmp_path: Path
) -> None:
    # The best plans come from the planner node's results (which carry their warm start too).
    demo_bags(teacher, tmp_path / "bags", 4)
    demos, errors = load_bag_demos([str(tmp_path / "bags")], teacher.model)
    assert len(demos) == 4 and errors == []
    plans: queue.Queue[JointTrajectory] = queue.Queue()
    paths: queue.Queue[PathMsg] = queue.Queue()
    plan_sub = graph.node.create_subscription(JointTrajectory, "tuner/best_plans", plans.put, RELIABLE_QOS)
    path_sub = graph.node.create_subscription(PathMsg, "tuner/best_paths", paths.put, RELIABLE_QOS)
    generations = 3
    graph.start(
        "tuner",
        "tuner",
        {**TUNER, "bags": [str(tmp_path / "bags")], "max_generations": generations, "test_fraction": 0.0},
    )
    graph.wait_tuner()
    wait_until(
        lambda: plan_sub.get_publisher_count() > 0 and path_sub.get_publisher_count() > 0,
        30.0,
        "tuner/best_plans and best_paths",
    )
    graph.planner("planner_1")  # generation 0 waits for it (planner_wait)
    graph.wait_ready(planners=("planner_1",))
    graph.wait_log("tuner", "tuning finished", 120.0)
    wait_until(lambda: len(graph.progress) == generations, 10.0, "every progress message")
    assert min(int(v) for v in graph.progress_values("remote_remote")) > 0, (
        graph.progress
    )  # planned by the node
    assert all(v == "0" for v in graph.progress_values("failed_plans")), graph.progress
    best = [float(v) for v in graph.progress_values("best_so_far")]
    improved = 1 + sum(b < a for a, b in zip(best, best[1:]))  # generation 0 always sets the best
    wait_until(
        lambda: plans.qsize() == paths.qsize() == improved * len(demos),
        10.0,
        f"{improved} × {len(demos)} plans and paths",
    )

    names = list(teacher.model.joint_names)
    for batch in range(improved):
        got = [(plans.get_nowait(), paths.get_nowait()) for _ in demos]
        assert sorted(plan.header.frame_id for plan, _ in got) == sorted(demos)  # one per demo key
        for plan, path in got:
            _, q = ma.joint_trajectory_arrays(plan, names)
            assert q.shape == (HORIZON + 1, len(names))
            np.testing.assert_allclose(q[0], demos[plan.header.frame_id].context.q_start, rtol=0, atol=1e-12)
            # its path: the end-effector trace in the world frame, paired by stamp
            assert path.header.frame_id == "world" and path.header.stamp == plan.header.stamp
            np.testing.assert_allclose(
                ma.path_points(path, expected_frame="world"),
                teacher.model.end_effector_positions(q),
                rtol=0,
                atol=1e-12,
            )
        assert len({(p.header.stamp.sec, p.header.stamp.nanosec) for p, _ in got}) == len(
            demos
        )  # unique stamps
    assert plans.empty() and paths.empty()  # and no more (all were published before "tuning finished")


# -- 3. two planners, one killed -----------------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.slow
def test_two_planners_share_the_load_and_a_killed_one_does_not_stall(
    graph: Graph, teacher: Teacher, tmp_path: Path
) -> None:
    demo_bags(teacher, tmp_path / "bags", 6)
    generations = 6
    killed: list[int] = []  # generations completed before planner_2 died
    answered: dict[int, dict[str, int]] = {}  # generation in flight -> plan results per planner
    names = teacher.model.joint_names

    def count_and_kill(msg: Float64MultiArray) -> None:
        records = [r for r in ma.decode_plan_results(msg, names) if not isinstance(r, ma.RecordError)]
        if not records:
            return
        planner = records[0].planner_id  # a planner answers a chunk of requests with one message
        with graph.lock:
            done = len(graph.progress)
            per = answered.setdefault(done, {})
            per[planner] = per.get(planner, 0) + len(records)
        # planner_2 dies right after answering jobs of a generation (≥ 1) that planner_1 serves too:
        # mid-batch, with more jobs in flight to it
        if done >= 1 and planner == "planner_2" and per.get("planner_1", 0) > 0 and not killed:
            graph.kill("planner_2")
            killed.append(done)

    graph.node.create_subscription(Float64MultiArray, "plan_results", count_and_kill, RELIABLE_QOS)
    # Everything is discovered before the first generation: planners up, then the tuner, which
    # waits (min_demos) for one more demo from the test until it has heard both planners.
    graph.planner("planner_1")
    graph.planner("planner_2")
    graph.wait_ready(planners=("planner_1", "planner_2"), tuner=False)
    tuner = graph.start(
        "tuner",
        "tuner",
        {
            **TUNER,
            "bags": [str(tmp_path / "bags")],
            "max_generations": generations,
            "test_fraction": 0.0,
            "exit_when_done": True,
            "job_timeout": 10.0,
            "min_demos": 7,
        },
    )
    demo_pub = graph.node.create_publisher(JointTrajectory, "demos/trajectory", DEMO_QOS)
    graph.wait_tuner()

    def heard(planner: str) -> bool:  # the tuner opens plan_requests/<id> at the planner's first heartbeat
        return any(
            i.node_name == "tuner_transport"  # the remote evaluator's node
            for i in graph.node.get_publishers_info_by_topic(f"/plan_requests/{planner}")
        )

    wait_until(lambda: heard("planner_1") and heard("planner_2"), 30.0, "the tuner to hear both planners")
    wait_until(
        lambda: demo_pub.get_subscription_count() > 0, 30.0, "the tuner's demos/trajectory subscription"
    )
    demo_pub.publish(extra_demo(teacher))
    wait_until(lambda: killed, 60.0, "both planners to serve one generation")
    killed_after = killed[0]
    assert tuner.wait(timeout=60.0) == 0, graph.log("tuner")[-3000:]  # exit_when_done: it finished and exited
    log = graph.log("tuner")
    assert "tuning finished" in log
    assert graph.procs["planner_2"].wait(timeout=5.0) == -signal.SIGKILL
    # the whole history: every generation ran and was reported, in order
    assert graph.generations("tuner") == list(range(generations))
    wait_until(lambda: len(graph.progress) == generations, 10.0, "every progress message")
    assert [int(v) for v in graph.progress_values("generation")] == list(range(generations))
    with graph.lock:
        after = [p for p in graph.progress if int(p["generation"]) >= killed_after]
        served = {g: dict(per) for g, per in answered.items()}
    redispatched = log.count("planner planner_2 is gone; re-dispatching")
    print(
        f"planner_2 killed in generation {killed_after}, {len(after)} generations from then on, "
        f"{redispatched} jobs re-dispatched; results per generation and planner {served}; "
        f"wall times {[round(float(p['wall_time']), 2) for p in graph.progress]}"
    )
    assert killed_after < generations - 2, "planner_2 was killed too late to show anything"
    assert (
        served[killed_after].get("planner_1", 0) > 0 and served[killed_after].get("planner_2", 0) > 0
    )  # shared load
    # the survivor took over: every later generation was answered by planner_1 alone
    assert all(set(served[g]) == {"planner_1"} for g in range(killed_after + 1, generations)), served
    assert redispatched >= 1  # planner_2's jobs in flight were sent again
    # every re-dispatch the progress counts is one of these log lines (any reason: say which)
    reasons = collections.Counter(
        re.sub(r"job \S+ \(.*?\): ", "", line.split("]: ", 1)[-1])
        for line in log.splitlines()
        if "re-dispatching" in line
    )
    assert sum(int(p["remote_redispatched"]) for p in after) == redispatched, (reasons, after)
    # ... because planner_2 fell silent (heartbeat_timeout 1 s), not because they waited out their
    # job_timeout (10 s): no job timed out, none went to the in-process fallback
    assert all(p["remote_timeouts"] == "0" and p["remote_fallback"] == "0" for p in graph.progress), (
        graph.progress
    )
    assert sum(int(p["remote_remote"]) for p in graph.progress) == sum(
        int(p["remote_jobs"]) for p in graph.progress
    )


# -- 4. kill -9 and resume --------------------------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.slow
def test_a_killed_tuner_resumes_from_its_checkpoint(graph: Graph, teacher: Teacher, tmp_path: Path) -> None:
    demo_bags(teacher, tmp_path / "bags", 6)
    output = tmp_path / "result"
    generations = 6
    params = {
        **TUNER,
        "bags": [str(tmp_path / "bags")],
        "max_generations": generations,
        "output_dir": str(output),
        "evaluator": "inprocess",
        "exit_when_done": True,
    }
    # The generations start at once (in-process, bag demos): the node's log is the record of
    # which generations ran; tuner/progress is volatile and may start before the helper matches.
    first = graph.start("tuner", "tuner", params)
    wait_until(
        lambda: any(g >= 2 for g in graph.generations("tuner")) or first.poll() is not None,
        60.0,
        "generation 2",
    )
    graph.kill("tuner")
    assert first.wait(timeout=10.0) == -signal.SIGKILL
    before = graph.generations("tuner")
    assert before == list(range(len(before))) and 3 <= len(before) < generations, before
    assert (output / "checkpoint.pkl").is_file() and "tuning finished" not in graph.log("tuner")
    with graph.lock:
        seen_before = len(graph.progress)

    graph.killed.discard("tuner")
    second = graph.start("tuner", "tuner", params)
    log = graph.wait_log("tuner", "resumed", 30.0)
    resumed_at = int(log.split(" at generation ")[1].split()[0])
    assert resumed_at >= len(before)  # everything logged before the kill was checkpointed
    assert second.wait(timeout=60.0) == 0, graph.log("tuner")[-3000:]  # exit_when_done
    assert "tuning finished" in graph.log("tuner")
    assert graph.generations("tuner") == list(range(resumed_at, generations))  # continues, never from 0
    with graph.lock:
        heard = [int(p["generation"]) for p in graph.progress[seen_before:]]
    assert heard == sorted(heard) and all(g >= resumed_at for g in heard), heard
    rows = history(output)
    assert [int(r["generation"]) for r in rows] == list(range(generations))
    assert yaml.safe_load((output / "result.yaml").read_text())["generations"] == generations

    # The learning core resumes bit-identically: the same session uninterrupted (train_from_bags
    # builds it from the same parameters) ends at the same θ.
    from dlmioc_ros.cli import train as train_cli

    assert (
        train_cli.main(
            [
                str(tmp_path / "bags"),
                "--output",
                str(tmp_path / "reference"),
                "--generations",
                str(generations),
                "--workers",
                "1",
                "--seed",
                str(SEED),
                "--horizon",
                str(HORIZON),
                "--population",
                str(POPULATION),
            ]
        )
        == 0
    )
    np.testing.assert_array_equal(
        learned_theta(output, teacher.space.names), learned_theta(tmp_path / "reference", teacher.space.names)
    )
    reference = history(tmp_path / "reference")
    assert [r["best_loss"] for r in rows] == [r["best_loss"] for r in reference]


# -- 4b. a clean stop while a generation waits for planners --------------------------------------------


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_stops_a_tuner_waiting_for_planners_promptly(
    graph: Graph, teacher: Teacher, tmp_path: Path, sig: int
) -> None:
    demo_bags(teacher, tmp_path / "bags", 4)
    status: list[dict[str, str]] = []
    graph.node.create_subscription(
        DiagnosticArray,
        "tuner/status",
        lambda m: status.append(ma.diagnostic_status(m, "tuner").values),
        LATCHED_QOS,
    )
    # No planner ever comes: generation 0 sits in the evaluator's 600 s wait for a first planner.
    params = {**TUNER, "bags": [str(tmp_path / "bags")], "planner_wait": 600.0, "status_period": 0.1}
    proc = graph.start("tuner", "tuner", params)
    graph.wait_log("tuner", "tuner ready", 60.0)
    wait_for_message(
        status,
        lambda v: v.get("generation_running") == "True",
        60.0,
        "the status to show generation 0 running",
    )
    proc.send_signal(sig)
    # Prompt: the evaluator is cancelled (the 600 s wait is not waited out, nor the 30 s grace).
    assert proc.wait(timeout=10.0) == 0, graph.log("tuner")[-3000:]
    log = graph.log("tuner")
    stopped = [line for line in log.splitlines() if "tuning stopped during generation 0: " in line]
    assert stopped and "cancelled" in stopped[0], log[-3000:]
    assert "tuning loop stopped" not in log and "Traceback" not in log, log[-3000:]
    assert "did not end within" not in log, log[-3000:]


# -- 5. temporary advice -----------------------------------------------------------------------------------


@pytest.mark.ros
@pytest.mark.slow
def test_advice_moves_the_published_plan_toward_it_within_bounds_and_returns(
    graph: Graph, teacher: Teacher, tmp_path: Path
) -> None:
    """Issue 10 through the nodes, small: a tuner that has converged for 6 generations gets advice;
    within 5 generations the published θ closes most of the advice's reachable gap, its permanent
    loss stays ≤ 3× the pre-advice one, and after the fade it is the pre-advice θ again."""
    demo_bags(teacher, tmp_path / "bags", 5)  # style A: permanent
    rng = np.random.default_rng(11)
    (context,), (plan,) = teacher.contexts(rng, 1, teacher.theta(THETA_B), obstacle=False)
    demo_b = teacher.demo(context, plan, rng, noise=0.0, label="B")  # style B: shoulder reluctant, wrist free
    msg_b = ma.trajectory_to_joint_trajectory(
        np.asarray(plan.trajectory), plan.dt, teacher.model.joint_names, TYPES
    )
    msg_b.header.stamp = TYPES.Time(sec=1_750_000_000, nanosec=0)
    key = "advice/1750000000.000000000"
    advice = graph.node.create_publisher(JointTrajectory, "demos/temporary/trajectory", RELIABLE_QOS)
    params = {
        **TUNER,
        "bags": [str(tmp_path / "bags")],
        "checkpoint": str(tmp_path / "tuner.ckpt"),
        "test_fraction": 0.0,
        "status_period": 0.2,
    }  # advice with the defaults: share 1 of the permanent demos, half-life 3 generations
    # 1. Converge for 6 generations. Generation 0 waits for a first planner (planner_wait), which
    # starts once the helper hears the tuner: no progress message goes out before it listens.
    first = graph.start("tuner", "tuner", {**params, "max_generations": 6})
    graph.wait_tuner()
    graph.planner("planner_0")
    graph.wait_log("tuner", "tuning finished", 120.0)
    assert graph.stop("tuner") == 0
    assert graph.retire("planner_0") == 0
    wait_until(lambda: len(graph.progress) == 6, 10.0, "the first 6 progress messages")
    assert first.returncode == 0
    with graph.lock:
        before = graph.thetas[-1][0]  # the pre-advice θ

    # 2. Resume with planner nodes: generation 6 waits for a first planner (planner_wait), the advice
    # published meanwhile enters generation 7 whatever the machine's load (and as remote plans equal
    # in-process ones the run is then deterministic). Dropped below 1 % after 20 generations.
    status: list[dict[str, str]] = []
    graph.node.create_subscription(
        DiagnosticArray,
        "tuner/status",
        lambda m: status.append(ma.diagnostic_status(m, "tuner").values),
        LATCHED_QOS,
    )
    generations = 31
    graph.start("tuner", "tuner", {**params, "max_generations": generations})
    graph.wait_tuner()
    wait_until(lambda: advice.get_subscription_count() > 0, 30.0, "the tuner's advice subscription")
    wait_for_message(
        status,
        lambda v: v.get("generation_running") == "True" and v["generation"] == "6",
        30.0,
        "generation 6 to wait for a planner",
    )
    advice.publish(msg_b)
    wait_for_message(status, lambda v: v["queued_demos"] == "1", 30.0, "the advice to be queued")
    graph.planner("planner_1")
    graph.wait_ready(planners=("planner_1",))
    graph.wait_log("tuner", f"advice {key} enters generation 7", 30.0)
    graph.wait_log("tuner", "tuning finished", 120.0)
    wait_until(lambda: len(graph.progress) == generations, 10.0, "every progress message")
    log = graph.log("tuner")
    assert f"advice {key} faded and was dropped after generation 26" in log, log[-3000:]
    assert "advice over: θ returns to the pre-advice θ" in log, log[-3000:]

    temporary = graph.progress_values("temporary_demos")
    assert temporary == ["0"] * 7 + ["1"] * 20 + ["0"] * 4, temporary
    permanent = [float(v) for v in graph.progress_values("best_so_far")]
    # per advice, the progress carries its share, the published θ's loss and distance, time left
    shares = [float(v) for v in graph.progress_values(f"{key}/weight")[7:26]]
    assert shares == pytest.approx([2 ** (-g / 3) for g in range(1, 20)])  # after generations 7..25
    assert all(float(v) > 0 for v in graph.progress_values(f"{key}/distance_cm")[7:26])
    with graph.lock:
        published = list(graph.thetas)  # (θ, progress messages seen when it arrived)
    during = [theta for theta, seen in published if 7 < seen <= 12]  # after generations 7..11
    assert during, "no θ was published while the advice was active"
    # planned as the planner node plans the advice's context: timed by the permanent demos' model
    permanent_demos, errors = load_bag_demos([tmp_path / "bags"], teacher.model)
    assert not errors, errors
    l_star, l_before, *l_during = teacher.losses(
        [teacher.theta(THETA_B), before, *during], {"B": demo_b}, timed_by=permanent_demos
    )
    closed = [(l_before - v) / (l_before - l_star) for v in l_during]
    # θ_B plans the advice exactly but is ~40× worse on the permanent demos: what the 3× bound lets
    # any θ reach is less.  A direct search for the lowest advice loss within the bound gives it.
    l_bounded = bounded_advice_loss(teacher, before, {"B": demo_b}, permanent_demos, 3.0 * permanent[6])
    assert l_bounded < l_before  # the bound leaves room to follow the advice
    within = [(l_before - v) / (l_before - l_bounded) for v in l_during]
    print(
        f"advice loss: before {l_before:.5f}, reachable {l_star:.5f}, within 3× {l_bounded:.5f}; "
        f"gap closed {closed}, of the bounded gap {within}"
    )
    print(f"published permanent loss per generation: {permanent}")
    assert max(within) >= 0.6  # within 5 generations of entering, of what the bound allows
    assert max(permanent[7:27]) <= 3.0 * permanent[6]  # never 3× worse on the permanent demos
    # After the fade: exactly the pre-advice θ again (advice leaves no trace), then the parked search.
    assert permanent[26] == permanent[6] and permanent[-1] <= permanent[26]
    assert any(np.array_equal(theta, before) for theta, seen in published if seen >= 26)


def bounded_advice_loss(
    teacher: Teacher,
    start: np.ndarray,
    advice: dict[str, Any],
    permanent: dict[str, Any],
    bound: float,
    generations: int = 8,
) -> float:
    """The lowest advice loss a CMA search from ``start`` (σ = 2 σ0, seeded) finds among θ whose
    permanent loss stays ≤ ``bound`` (cold plans, timed by the permanent demos)."""
    import cma

    rng = np.random.default_rng(5)
    opts = {"randn": lambda *shape: rng.standard_normal(shape), "seed": np.nan, "verbose": -9}
    es = cma.CMAEvolutionStrategy(start, 4.0, opts)
    best = teacher.losses([start], advice, timed_by=permanent)[0]
    for _ in range(generations):
        asked = es.ask()
        xs = [np.abs(x) for x in asked]  # the cost uses |θ|
        on_advice = teacher.losses(xs, advice, timed_by=permanent)
        on_permanent = teacher.losses(xs, permanent, timed_by=permanent)
        es.tell(asked, [a if p <= bound else 1e6 * (1 + p / bound) for a, p in zip(on_advice, on_permanent)])
        best = min([best, *(a for a, p in zip(on_advice, on_permanent) if p <= bound)])
    return best


# -- 6. bad input, in-process -------------------------------------------------------------------------------


class InProcess:
    """A TunerNode (evaluator inprocess) and a helper node in a private context, spun in a thread by
    the nodes' executor (``run_node``'s)."""

    def __init__(self, **overrides: Any) -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        params = {"evaluator": "inprocess", "horizon": HORIZON, "population": 6, "seed": SEED, **overrides}
        self.tuner = TunerNode(
            context=self.context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
        )
        self.helper = Node("tuner_test_helper", context=self.context)
        self.progress: queue.Queue[dict[str, str]] = queue.Queue()
        self.progress_sub = self.helper.create_subscription(
            DiagnosticArray,
            "tuner/progress",
            lambda m: self.progress.put(ma.diagnostic_status(m, "tuner").values),
            RELIABLE_QOS,
        )
        self.status: list[dict[str, str]] = []
        self.status_sub = self.helper.create_subscription(
            DiagnosticArray,
            "tuner/status",
            lambda m: self.status.append(ma.diagnostic_status(m, "tuner").values),
            RELIABLE_QOS,
        )
        kinds = {
            "demos/trajectory": JointTrajectory,
            "demos/temporary/trajectory": JointTrajectory,
            "demos/sketch": PathMsg,
            "demos/temporary/sketch": PathMsg,
            "demos/grasp": PointStamped,
            "demos/temporary/grasp": PointStamped,
            "joint_states": JointState,
            "scene": MarkerArray,
        }
        qos = {"scene": LATCHED_QOS, "demos/trajectory": DEMO_QOS}  # the tuner's QoS, as a recorder's
        self.pubs = {
            t: self.helper.create_publisher(k, t, qos.get(t, RELIABLE_QOS)) for t, k in kinds.items()
        }
        self.params = AsyncParameterClient(self.helper, "tuner")
        self.executor = make_executor(self.context)
        self.executor.add_node(self.tuner)
        self.executor.add_node(self.helper)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        try:
            for topic, pub in self.pubs.items():
                wait_until(
                    lambda: pub.get_subscription_count() > 0, 10.0, f"the tuner to subscribe to {topic}"
                )
            wait_until(lambda: self.progress_sub.get_publisher_count() > 0, 10.0, "tuner/progress")
        except BaseException:
            self.close()
            raise

    def dropped(self) -> dict[str, int]:
        return self.tuner.session.dropped  # a copy, taken under the session's lock

    def set_parameter(self, name: str, value: Any) -> Any:
        assert self.params.wait_for_services(timeout_sec=10.0)
        future = self.params.set_parameters([Parameter(name, value=value)])
        wait_until(future.done, 10.0, f"setting {name}")
        return future.result().results[0]

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.tuner.destroy_node()
        self.helper.destroy_node()
        rclpy.shutdown(context=self.context)


def _trajectory(
    teacher: Teacher,
    q: np.ndarray,
    *,
    names: list[str] | None = None,
    points: int | None = None,
    sec: int = 1_700_000_100,
) -> JointTrajectory:
    """A demo message of ``q`` (model joint order); then broken as asked (the adapters refuse to
    build bad messages, so NaN and out-of-limit values are written into a good one)."""
    finite = np.where(np.isfinite(q), q, 0.0)
    msg = ma.trajectory_to_joint_trajectory(
        np.clip(finite, teacher.model.lower, teacher.model.upper), 0.1, teacher.model.joint_names, TYPES
    )
    msg.header.stamp = TYPES.Time(sec=sec, nanosec=0)
    for point, row in zip(msg.points, q):
        point.positions = [float(v) for v in row]
    if names is not None:
        msg.joint_names = names
    if points is not None:
        msg.points = msg.points[:points]
    return msg


@pytest.mark.ros
def test_bad_demos_scenes_and_parameters_are_rejected_and_the_node_keeps_working(
    ros_env: dict[str, str], teacher: Teacher
) -> None:
    rng = np.random.default_rng(3)
    (context,), (plan,) = teacher.contexts(rng, 1, teacher.theta(), obstacle=False)
    good = np.asarray(plan.trajectory)
    graph = InProcess(min_demos=1, max_generations=2)
    try:
        nan = good.copy()
        nan[4, 2] = math.nan
        outside = good.copy()
        outside[5, 3] = teacher.model.upper[3] + 0.5
        unknown = ["foo_joint", *teacher.model.joint_names[1:]]
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, nan))
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, good, names=unknown))
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, good, points=1))
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, outside))
        graph.pubs["demos/temporary/trajectory"].publish(_trajectory(teacher, nan))
        graph.pubs["joint_states"].publish(
            JointState(name=list(teacher.model.joint_names), position=[math.nan] * 7)
        )
        sketch = ma.points_to_path(teacher.model.end_effector_positions(good), "world", TYPES)
        graph.pubs["demos/sketch"].publish(sketch)  # no (valid) joint state yet
        bad_scene = ma.obstacles_to_marker_array(
            [Sphere(center=[0.6, 0.25, 0.45], radius=0.08)], "world", TYPES, clear_previous=False
        )
        bad_scene.markers[0].type = 1  # CUBE: no obstacle type
        graph.pubs["scene"].publish(bad_scene)
        want = {"trajectory": 4, "temporary_trajectory": 1, "joint_state": 1, "sketch": 1, "scene": 1}
        wait_until(lambda: graph.dropped() == want, 10.0, f"drops {want}")
        assert graph.progress.empty() and len(graph.tuner.tuner.demos) == 0

        # parameters: only the advice settings are writable, and only with finite in-range values
        for name, value in (
            ("temporary_weight", math.nan),
            ("temporary_weight", -1.0),
            ("temporary_half_life", math.inf),
            ("max_generations", 5),
            ("evaluator", "remote"),
        ):
            result = graph.set_parameter(name, value)
            assert not result.successful, (name, value)
        assert graph.tuner.get_parameter("temporary_weight").value == 1.0
        assert graph.set_parameter("temporary_weight", 2.5).successful
        assert graph.tuner.get_parameter("temporary_weight").value == 2.5

        # still accepting: a good demo starts the generations
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, good))
        progress = graph.progress.get(timeout=30.0)
        assert progress["generation"] == "0" and progress["demos"] == "1"
        assert {k: int(v) for k, v in progress.items() if k.startswith("dropped_")} == {
            f"dropped_{k}": v for k, v in want.items()
        }
        assert list(graph.tuner.tuner.demos) == ["topic/1700000100.000000000"]
        assert graph.tuner.done.wait(timeout=30.0) and graph.tuner.tuner.generation == 2
    finally:
        graph.close()


@pytest.mark.ros
def test_a_resumed_tuner_reports_the_temporary_demos_of_its_checkpoint(
    ros_env: dict[str, str], teacher: Teacher, tmp_path: Path
) -> None:
    rng = np.random.default_rng(5)
    _, plans = teacher.contexts(rng, 3, teacher.theta(), obstacle=False)
    checkpoint = str(tmp_path / "tuner.ckpt")
    graph = InProcess(checkpoint=checkpoint, min_demos=2, max_generations=1)
    try:
        graph.pubs["demos/temporary/trajectory"].publish(
            _trajectory(teacher, np.asarray(plans[0].trajectory), sec=1_700_000_400)
        )
        wait_until(lambda: len(graph.tuner.tuner.demos) == 1, 10.0, "the advice")
        graph.pubs["demos/trajectory"].publish(
            _trajectory(teacher, np.asarray(plans[1].trajectory), sec=1_700_000_401)
        )
        first = graph.progress.get(timeout=30.0)
        assert graph.tuner.done.wait(timeout=30.0)
    finally:
        graph.close()
    assert (first["generation"], first["demos"], first["temporary_demos"]) == ("0", "2", "1")

    # restarted: the advice is in the checkpoint and still active (half-life 3 generations)
    graph = InProcess(checkpoint=checkpoint, min_demos=3, max_generations=2)
    try:
        assert list(graph.tuner.tuner.temporary_demos) == ["advice/1700000400.000000000"]
        graph.pubs["demos/trajectory"].publish(
            _trajectory(teacher, np.asarray(plans[2].trajectory), sec=1_700_000_402)
        )
        resumed = graph.progress.get(timeout=30.0)
    finally:
        graph.close()
    assert (resumed["generation"], resumed["demos"], resumed["temporary_demos"]) == ("1", "3", "1")


@pytest.mark.ros
def test_sketches_grasp_points_and_scenes_in_another_frame_are_dropped(
    ros_env: dict[str, str], teacher: Teacher, monkeypatch: pytest.MonkeyPatch
) -> None:
    errors: list[tuple[str, str]] = []
    drop = TunerNode._drop

    def recording_drop(self: TunerNode, reason: str, error: str, **kw: str) -> None:
        errors.append((reason, error))
        drop(self, reason, error, **kw)

    monkeypatch.setattr(TunerNode, "_drop", recording_drop)
    rng = np.random.default_rng(3)
    (_,), (plan,) = teacher.contexts(rng, 1, teacher.theta(), obstacle=False)
    good = np.asarray(plan.trajectory)
    trace = teacher.model.end_effector_positions(good)
    on_object = GRASP_OBJECT.base + 0.1 * GRASP_OBJECT.axis
    # the robot's world frame is "lab" here: "world" is the frame of some other setup
    graph = InProcess(world_frame="lab", min_demos=100)
    try:
        graph.pubs["joint_states"].publish(
            JointState(name=list(teacher.model.joint_names), position=[float(v) for v in good[0]])
        )
        wait_until(lambda: graph.tuner.inputs.q_current is not None, 10.0, "the joint state")
        graph.pubs["scene"].publish(ma.scene_to_marker_array([], "world", TYPES, grasp_object=GRASP_OBJECT))
        wait_until(lambda: graph.dropped() == {"scene": 1}, 10.0, "the scene in 'world' to be dropped")
        assert graph.tuner.inputs.grasp_object is None
        graph.pubs["scene"].publish(ma.scene_to_marker_array([], "lab", TYPES, grasp_object=GRASP_OBJECT))
        wait_until(lambda: graph.tuner.inputs.grasp_object is not None, 10.0, "the scene in 'lab'")

        def sketch(frame: str, sec: int) -> PathMsg:
            msg = ma.points_to_path(trace, frame, TYPES)
            msg.header.stamp = TYPES.Time(sec=sec, nanosec=0)
            return msg

        graph.pubs["demos/sketch"].publish(sketch("world", 1_700_000_500))
        graph.pubs["demos/temporary/sketch"].publish(sketch("world", 1_700_000_501))
        world_point, lab_point = (
            ma.point_to_point_stamped(on_object, "world", TYPES),
            ma.point_to_point_stamped(on_object, "lab", TYPES),
        )
        world_point.header.stamp = lab_point.header.stamp = TYPES.Time(sec=1_700_000_502, nanosec=0)
        graph.pubs["demos/grasp"].publish(world_point)
        graph.pubs["demos/temporary/grasp"].publish(world_point)
        want = {"scene": 1, "sketch": 1, "temporary_sketch": 1, "grasp": 1, "temporary_grasp": 1}
        wait_until(lambda: graph.dropped() == want, 10.0, f"drops {want}")
        assert len(errors) == 5
        for reason, error in errors:  # every log names the frame it got and the one it expected
            assert "frame_id is 'world'" in error and "'lab'" in error, (reason, error)

        # the world frame, and '' (read as the world frame, as the planner does), are accepted
        graph.pubs["demos/sketch"].publish(sketch("lab", 1_700_000_510))
        graph.pubs["demos/sketch"].publish(sketch("", 1_700_000_511))
        graph.pubs["demos/grasp"].publish(lab_point)
        wait_until(lambda: len(graph.tuner.tuner.demos) == 3, 10.0, "three demos")
        assert sorted(graph.tuner.tuner.demos) == [
            "topic/1700000502.000000000",
            "topic/1700000510.000000000",
            "topic/1700000511.000000000",
        ]
        assert graph.dropped() == want
    finally:
        graph.close()


@pytest.mark.ros
def test_a_corrupt_bag_is_skipped_and_the_others_train(
    ros_env: dict[str, str], teacher: Teacher, tmp_path: Path
) -> None:
    bags = demo_bags(teacher, tmp_path / "bags", 4)
    storage = next(p for p in bags[1].iterdir() if p.suffix == ".mcap")
    storage.write_bytes(storage.read_bytes()[:200])  # truncated
    graph = InProcess(bags=[str(b) for b in bags], test_fraction=0.0, min_demos=4, max_generations=1)
    try:
        assert graph.tuner.session.dropped == {"bag": 1}
        assert sorted(k.split("/")[0] for k in graph.tuner.tuner.demos) == [
            bags[0].name,
            bags[2].name,
            bags[3].name,
        ]
        rng = np.random.default_rng(4)
        (_,), (plan,) = teacher.contexts(rng, 1, teacher.theta(), obstacle=False)
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, np.asarray(plan.trajectory)))
        progress = graph.progress.get(timeout=30.0)
        assert progress["generation"] == "0" and progress["demos"] == "4" and progress["dropped_bag"] == "1"
        assert graph.tuner.done.wait(timeout=30.0) and graph.tuner.tuner.generation == 1
    finally:
        graph.close()


@pytest.mark.ros
def test_progress_reports_the_remote_statistics_of_the_whole_generation(
    ros_env: dict[str, str], teacher: Teacher, tmp_path: Path
) -> None:
    bags = demo_bags(teacher, tmp_path / "bags", 2)
    # remote evaluator, no planner anywhere: every job of the generation goes to the fallback
    graph = InProcess(
        evaluator="remote",
        planner_wait=0.0,
        bags=[str(b) for b in bags],
        test_fraction=0.0,
        min_demos=3,
        max_generations=2,
    )
    try:
        graph.pubs["demos/trajectory"].publish(extra_demo(teacher))
        first, second = graph.progress.get(timeout=30.0), graph.progress.get(timeout=30.0)
        jobs = int(second["evaluations"]) - int(first["evaluations"])  # every plan of generation 1
        assert jobs >= 6 * 3  # at least λ × demos
        assert (int(second["remote_jobs"]), int(second["remote_fallback"]), int(second["remote_remote"])) == (
            jobs,
            jobs,
            0,
        ), second
    finally:
        graph.close()


# -- 7. grasp points (paper V-E): live on demos/grasp and from bags ---------------------------------------

GRASP_EXPOSED = ["grasp_axis", "grasp_center", "grasp_ends", "task_velocity", "posture"]
GRASP_THETA_STAR = np.array(
    [8.0, 10.0, 0.1, 5.0, 5.0]
)  # a strong pull to the centre of mass, weak end barriers
_Z = np.linspace(0.0, 0.24, 9)
GRASP_OBJECT = GraspObject(
    base=[0.55, 0.15, 0.25],
    axis=[0.0, 0.0, 1.0],
    height=0.24,
    profile_heights=_Z,
    profile_radii=0.035 + 0.01 * np.cos(_Z / 0.24 * np.pi),
    center_of_mass_height=0.06,
)


def grasp_teacher(teacher: Teacher, count: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Start configurations and the palm positions θ* ends at on ``GRASP_OBJECT`` from them."""
    space = ParameterSpace(teacher.model.joint_names, exposed=GRASP_EXPOSED)
    q_default = np.asarray(teacher.model.default_posture, dtype=float)
    starts = [
        np.clip(q_default + offset, teacher.model.lower, teacher.model.upper)
        for offset in np.random.default_rng(7).uniform(-0.15, 0.15, (count, teacher.model.n_joints))
    ]
    contexts = [PlanningContext(q_start=q, goal=None, grasp_object=GRASP_OBJECT) for q in starts]
    plans = [
        PlanJob(f"g{k}", 0, c, GRASP_THETA_STAR, space.decode(GRASP_THETA_STAR))
        for k, c in enumerate(contexts)
    ]
    results = teacher.evaluator.evaluate(plans)
    assert all(r.success for r in results)
    return starts, [teacher.model.end_effector_positions(np.asarray(r.trajectory)[-1:])[0] for r in results]


def _point(xyz: np.ndarray, sec: int) -> PointStamped:
    msg = ma.point_to_point_stamped(xyz, "world", TYPES)
    msg.header.stamp = TYPES.Time(sec=sec, nanosec=0)
    return msg


@pytest.mark.ros
def test_grasp_points_on_the_scene_object_train_the_grasp_weights(
    ros_env: dict[str, str], teacher: Teacher
) -> None:
    starts, points = grasp_teacher(teacher, 3)
    heights = [float((p - GRASP_OBJECT.base) @ GRASP_OBJECT.axis) for p in points]
    assert all(0.08 < h < 0.12 for h in heights), (
        heights
    )  # θ* grasps below the middle (0.12), towards the centre of mass
    graph = InProcess(min_demos=3, max_generations=30, population=8, exposed_parameters=GRASP_EXPOSED)
    names = list(teacher.model.joint_names)
    try:
        # before any scene: the point has no object to be on
        graph.pubs["joint_states"].publish(JointState(name=names, position=[float(v) for v in starts[0]]))
        wait_until(lambda: graph.tuner.inputs.q_current is not None, 10.0, "the joint state")
        graph.pubs["demos/grasp"].publish(_point(points[0], 1_700_000_200))
        wait_until(
            lambda: graph.dropped() == {"grasp": 1}, 10.0, "the grasp point without an object to be dropped"
        )
        graph.pubs["scene"].publish(ma.scene_to_marker_array([], "world", TYPES, grasp_object=GRASP_OBJECT))
        wait_until(lambda: graph.tuner.inputs.grasp_object is not None, 10.0, "the scene's grasp object")
        # a point half a metre off the object is a frame or unit mistake: refused by the learning core
        graph.pubs["demos/grasp"].publish(_point(GRASP_OBJECT.base + [0.5, 0.0, 0.1], 1_700_000_201))
        wait_until(
            lambda: graph.dropped() == {"grasp": 1, "permanent": 1},
            10.0,
            "the off-object point to be dropped",
        )
        for k, (q, point) in enumerate(zip(starts, points)):
            graph.pubs["joint_states"].publish(JointState(name=names, position=[float(v) for v in q]))
            wait_until(lambda: np.array_equal(graph.tuner.inputs.q_current, q), 10.0, f"joint state {k}")
            graph.pubs["demos/grasp"].publish(_point(point, 1_700_000_210 + k))
            # before the next joint state: the executor may take joint_states before demos/grasp
            wait_until(lambda: len(graph.tuner.tuner.demos) == k + 1, 10.0, f"grasp demo {k} to be taken")
        assert graph.tuner.done.wait(timeout=60.0) and graph.tuner.tuner.generation == 30
        demos = graph.tuner.tuner.demos
        assert sorted(demos) == [f"topic/{1_700_000_210 + k}.000000000" for k in range(3)]
        for k, q in enumerate(starts):  # each demo starts where the arm was when its point came
            np.testing.assert_array_equal(demos[f"topic/{1_700_000_210 + k}.000000000"].context.q_start, q)
        first = graph.progress.get(timeout=5.0)
        while not graph.progress.empty():
            last = graph.progress.get()
        assert int(last["failed_plans"]) == 0
        # the loss is the mean palm-to-grasp-point distance in metres (16 mm at generation 0 here)
        print(
            f"grasp demos: best loss generation 0 {float(first['best_loss']):.3g} m -> "
            f"{float(last['best_so_far']):.3g} m"
        )
        assert float(last["best_so_far"]) < 0.3 * float(first["best_loss"]), (
            first["best_loss"],
            last["best_so_far"],
        )
        assert float(last["best_so_far"]) < 0.002  # within 2 mm of the teacher's grasp points on average
    finally:
        graph.close()


@pytest.mark.ros
def test_grasp_points_replay_from_bags_with_their_scene_and_start(
    ros_env: dict[str, str], teacher: Teacher, tmp_path: Path
) -> None:
    starts, points = grasp_teacher(teacher, 2)
    writer = DemoBagWriter(tmp_path / "bags")
    rt = writer.types
    names = list(teacher.model.joint_names)
    for k, (q, point) in enumerate(zip(starts, points)):
        stamp = 1_700_000_300 + k
        writer.write_messages(
            [
                (
                    "/scene",
                    ma.scene_to_marker_array([], "world", rt, grasp_object=GRASP_OBJECT),
                    stamp * 10**9,
                ),
                (
                    "/joint_states",
                    ma.positions_to_joint_state(q, names, rt, stamp=float(stamp)),
                    stamp * 10**9 + 1,
                ),
                (
                    "/demos/grasp",
                    ma.point_to_point_stamped(point, "world", rt, stamp=float(stamp)),
                    stamp * 10**9 + 2,
                ),
            ]
        )
    # a grasp point whose bag has no grasp object is reported and skipped
    writer.write_messages(
        [
            ("/joint_states", ma.positions_to_joint_state(starts[0], names, rt), 10**9),
            ("/demos/grasp", ma.point_to_point_stamped(points[0], "world", rt), 10**9 + 1),
        ]
    )
    graph = InProcess(
        bags=[str(tmp_path / "bags")],
        test_fraction=0.0,
        min_demos=2,
        max_generations=1,
        exposed_parameters=GRASP_EXPOSED,
    )
    try:
        assert graph.tuner.session.dropped == {"bag": 1}
        demos = graph.tuner.tuner.demos
        assert sorted(demos) == ["demo_0001/1700000300.000000000", "demo_0002/1700000301.000000000"], sorted(
            demos
        )
        for key, q, point in zip(sorted(demos), starts, points):
            np.testing.assert_array_equal(demos[key].context.q_start, q)
            np.testing.assert_array_equal(demos[key].point, point)
            np.testing.assert_allclose(
                demos[key].context.grasp_object.profile_radii, GRASP_OBJECT.profile_radii, atol=1e-12
            )
        assert graph.tuner.done.wait(timeout=60.0) and graph.tuner.tuner.generation == 1
        assert int(graph.progress.get(timeout=5.0)["failed_plans"]) == 0
    finally:
        graph.close()


@pytest.mark.ros
def test_status_shows_what_the_tuner_waits_for_and_what_it_dropped(
    ros_env: dict[str, str], teacher: Teacher
) -> None:
    rng = np.random.default_rng(3)
    (_,), (plan,) = teacher.contexts(rng, 1, teacher.theta(), obstacle=False)
    good = np.asarray(plan.trajectory)
    nan = good.copy()
    nan[3, 1] = math.nan
    graph = InProcess(min_demos=2, max_generations=1, status_period=0.1)
    try:
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, nan))
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, good))
        # no generation yet (1 of 2 demos), so tuner/progress is silent; the status is not
        status = wait_until(
            lambda: next((v for v in reversed(graph.status) if v.get("demos") == "1"), None),
            10.0,
            "a status with the good demo",
        )
        assert (
            status["state"] == "waiting_for_demos"
            and status["min_demos"] == "2"
            and status["generation"] == "0"
        )
        assert status["dropped_trajectory"] == "1" and graph.progress.empty()
        graph.pubs["demos/trajectory"].publish(_trajectory(teacher, good, sec=1_700_000_101))
        assert graph.tuner.done.wait(timeout=30.0)
        done = wait_until(
            lambda: graph.status and graph.status[-1]["state"] == "finished" and graph.status[-1],
            10.0,
            "finished",
        )
        assert done["generation"] == "1" and done["demos"] == "2" and float(done["best_loss"]) < 1.0
    finally:
        graph.close()


@pytest.mark.ros
@pytest.mark.parametrize(
    ("module", "params", "message"),
    [
        ("tuner", {"domain": [5.0, 1.0]}, "domain"),
        ("tuner", {"evaluator": "gpu"}, "evaluator must be one of"),
        ("tuner", {"exposed_parameters": ["no_such_weight"]}, "no_such_weight"),
        ("tuner", {"world_frame": " "}, "world_frame"),
        ("planner", {"horizon": 2}, "horizon"),
        (
            "planner",
            {"key_points": ["lwr_elbow"], "key_point_radii": [0.1, 0.2]},
            "key_point_radii has 2 entries for 1 key_points",
        ),
        ("planner", {"urdf_path": "/nonexistent/arm.urdf"}, "urdf_path"),
    ],
)
def test_bad_start_parameters_exit_2_with_a_message_naming_them(
    ros_env: dict[str, str], module: str, params: dict, message: str
) -> None:
    done = subprocess.run(
        node_command(module, params),
        env={**ros_env, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    assert done.returncode == 2, (done.returncode, done.stdout[-2000:], done.stderr[-2000:])
    assert message in done.stdout + done.stderr, (done.stdout + done.stderr)[-2000:]
    assert "Traceback" not in done.stdout + done.stderr


@pytest.mark.ros
def test_a_failed_start_after_the_remote_transport_is_up_still_exits_2(
    ros_env: dict[str, str], tmp_path: Path
) -> None:
    """The remote evaluator's transport thread is up before the checkpoint is read: a bad
    checkpoint must end in the same clean exit 2, not in a SIGABRT of its still spinning executor."""
    checkpoint = tmp_path / "checkpoint.pkl"
    checkpoint.write_bytes(b"not a pickle")
    done = subprocess.run(
        node_command("tuner", {"evaluator": "remote", "checkpoint": str(checkpoint)}),
        env={**ros_env, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
    )
    out = done.stdout + done.stderr
    assert done.returncode == 2, (done.returncode, out[-2000:])  # was -6 (SIGABRT)
    assert f"checkpoint {checkpoint} is unreadable" in out and "Traceback" not in out, out[-2000:]
