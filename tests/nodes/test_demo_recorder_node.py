"""demo_recorder as a real process: streamed joint states → bagged and published demos, SIGKILL safety.

Most tests start the real entry point (``python -m dlmioc_ros.nodes.demo_recorder``) in the
test's isolated ROS domain, with a helper node in a private context of the test process that
publishes JointStates (stamped with synthetic times, at twice real time), listens on
``demos/trajectory`` and ``demo_recorder/status`` and calls the Trigger services.  The helper
waits for the recorder's subscriptions, publishers and services before sending anything.  The
input-filter tests (joint limits, scene frame) also run the node in-process and call its
callbacks directly, so that they can compare exact sample counts with a plain ``DemoSegmenter``.
"""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

import msg_adapters as ma  # noqa: E402
from dlmioc_ros.learning import DEFAULT_LIMIT_TOLERANCE  # noqa: E402
from dlmioc_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS, make_executor  # noqa: E402
from dlmioc_ros.nodes.demo_recorder import DemoRecorderNode  # noqa: E402
from dlmioc_ros.planning import Sphere  # noqa: E402
from dlmioc_ros.processes import node_command, stop_node_process  # noqa: E402
from dlmioc_ros.recording import DemoSegmenter, RecordedDemo  # noqa: E402
from msg_adapters.bags import read_demo_bags  # noqa: E402
from dlmioc_ros.robot import LWR_DEFAULT_POSTURE, default_lwr_model  # noqa: E402
from ros_isolation import wait_until  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TYPES = ma.rclpy_types()
NAMES = tuple(f"lwr_a{i}_joint" for i in range(1, 8))
Q0 = np.array(LWR_DEFAULT_POSTURE)
HZ = 100.0
SPEEDUP = 2.0  # stamps advance 10 ms per sample, samples go out every 5 ms
SPHERE = Sphere(center=[0.6, 0.25, 0.45], radius=0.08)
SPHERE_2 = Sphere(center=[0.3, -0.4, 0.6], radius=0.05)
MODEL = default_lwr_model()
LOWER, UPPER = MODEL.lower, MODEL.upper
TOL = DEFAULT_LIMIT_TOLERANCE  # 0.05 rad: what the recorder (and the tuner) accept beyond a limit
# Short rests and rolls keep the streams brief; a generous max_gap absorbs scheduling hiccups.
FAST = {"rest_duration": 0.3, "pre_roll": 0.1, "post_roll": 0.1, "max_gap": 1.0, "status_period": 0.2}


def with_joint(q: np.ndarray, index: int, value: float) -> np.ndarray:
    out = np.array(q, dtype=float)
    out[index] = value
    return out


def motion(q0: np.ndarray, q1: np.ndarray, seconds: float) -> list[np.ndarray]:
    steps = int(round(seconds * HZ))
    s = np.arange(1, steps + 1) / steps
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5
    return [q0 + (q1 - q0) * b for b in blend]


def rest(q: np.ndarray, seconds: float) -> list[np.ndarray]:
    return [q.copy() for _ in range(int(round(seconds * HZ)))]


class Recorder:
    """The recorder process plus a helper node in the test process."""

    def __init__(self, env: dict[str, str], output: Path, **params: Any) -> None:
        cmd = node_command("demo_recorder", {"output_dir": str(output), **FAST, **params})
        self.output = output
        self.log = open(output.parent / f"{output.name}.log", "w+")
        self.proc = subprocess.Popen(
            cmd,
            env={**env, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"},
            stdout=self.log,
            stderr=subprocess.STDOUT,
            cwd=ROOT,
        )
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("recorder_test_helper", context=self.context)
        self.demos: queue.Queue[JointTrajectory] = queue.Queue()
        self.status: list[dict[str, str]] = []
        self.demo_sub = self.node.create_subscription(
            JointTrajectory, "demos/trajectory", self.demos.put, RELIABLE_QOS
        )
        self.status_sub = self.node.create_subscription(
            DiagnosticArray, "demo_recorder/status", self._on_status, RELIABLE_QOS
        )
        # a reliable publisher, as a robot driver's: matches the recorder's best-effort subscription
        self.joints = self.node.create_publisher(
            JointState, "joint_states", QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        )
        self.scene = self.node.create_publisher(MarkerArray, "scene", LATCHED_QOS)
        self.start_client = self.node.create_client(Trigger, "demo_recorder/start_recording")
        self.stop_client = self.node.create_client(Trigger, "demo_recorder/stop_recording")
        self.params = AsyncParameterClient(self.node, "demo_recorder")
        self.executor = make_executor(self.context)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()
        self.stamp_ns = 1_700_000_000 * 10**9
        self.sent: dict[int, np.ndarray] = {}  # stamp ns -> positions (model order)
        self.returncode: int | None = None

    def wait_ready(self, timeout: float = 20.0) -> None:
        def ready() -> bool:
            if self.proc.poll() is not None:
                raise AssertionError(f"recorder exited with {self.proc.returncode}:\n{self.output_log()}")
            return (
                self.joints.get_subscription_count() > 0
                and self.scene.get_subscription_count() > 0
                and self.demo_sub.get_publisher_count() > 0
                and self.status_sub.get_publisher_count() > 0
                and self.start_client.service_is_ready()
                and self.stop_client.service_is_ready()
            )

        wait_until(ready, timeout, "the recorder's topics and services")
        # The helper's view of the matching can run ahead of the recorder's own: samples sent before
        # the recorder matched the joint_states publisher would be lost.
        wait_until(
            lambda: int(self.latest_status().get("joint_state_publishers", 0)) >= 1,
            timeout,
            "the recorder to report the matched joint_states publisher",
        )

    def output_log(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return self.log.read()

    def _on_status(self, msg: DiagnosticArray) -> None:
        self.status.append(ma.diagnostic_status(msg, "demo_recorder").values)

    def send(self, positions: list[np.ndarray], *, extra: bool = True) -> None:
        """Publish samples in real time / SPEEDUP, stamps 10 ms apart; joints shuffled + a gripper."""
        order = [3, 0, 6, 1, 5, 2, 4]
        period = 1.0 / (HZ * SPEEDUP)
        next_time = time.monotonic()
        for q in positions:
            self.stamp_ns += int(1e9 / HZ)
            names = [NAMES[i] for i in order] + (["gripper_joint"] if extra else [])
            values = np.r_[q[order], [0.04] if extra else []]
            stamp = TYPES.Time(sec=self.stamp_ns // 10**9, nanosec=self.stamp_ns % 10**9)
            self.joints.publish(ma.positions_to_joint_state(values, names, TYPES, stamp=stamp))
            self.sent[self.stamp_ns] = np.array(q)
            next_time += period
            time.sleep(max(0.0, next_time - time.monotonic()))

    def wait_taken(self) -> None:
        """Until the recorder has taken in every sample sent (so a trigger cuts where the test means)."""
        wait_until(
            lambda: self.latest_status().get("samples_accepted") == str(len(self.sent)),
            10.0,
            f"the recorder to take in all {len(self.sent)} samples",
        )

    def send_raw(self, msg: JointState) -> None:
        self.stamp_ns += int(1e9 / HZ)
        msg.header.stamp.sec, msg.header.stamp.nanosec = self.stamp_ns // 10**9, self.stamp_ns % 10**9
        self.joints.publish(msg)

    def call(self, client: Any) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        try:
            wait_until(future.done, 10.0, f"a response of {client.srv_name}")
        except AssertionError as err:
            raise AssertionError(f"{err}; recorder log:\n{self.output_log()[-3000:]}") from None
        return future.result()

    def set_parameter(self, name: str, value: Any) -> SetParametersResult:
        future = self.params.set_parameters([Parameter(name, value=value)])
        wait_until(future.done, 10.0, f"setting {name}")
        return future.result().results[0]

    def get_demos(self, count: int, timeout: float = 15.0) -> list[JointTrajectory]:
        return [self.demos.get(timeout=timeout) for _ in range(count)]

    def latest_status(self) -> dict[str, str]:
        return self.status[-1] if self.status else {}

    def terminate(self) -> int:
        return stop_node_process(self.proc)

    def close(self) -> None:
        self.terminate()
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
        self.log.close()


@pytest.fixture
def recorder_factory(ros_env: dict[str, str], tmp_path: Path) -> Iterator[Callable[..., Recorder]]:
    made: list[Recorder] = []

    def make(name: str = "session", **params: Any) -> Recorder:
        recorder = Recorder(ros_env, tmp_path / name, **params)
        made.append(recorder)
        recorder.wait_ready()
        return recorder

    yield make
    for recorder in made:
        recorder.close()


class InProcess:
    """DemoRecorderNodes in a private context of the test process, fed by direct callback calls and
    spun in a background thread by the nodes' executor (which runs their bag writer and status)."""

    def __init__(self, tmp_path: Path) -> None:
        self.tmp_path = tmp_path
        self.context = Context()
        rclpy.init(context=self.context)
        self.nodes: list[DemoRecorderNode] = []
        self.stamp_ns = 1_700_000_000 * 10**9
        self.executor = make_executor(self.context)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def node(self, name: str = "inprocess", **params: Any) -> DemoRecorderNode:
        overrides = {"output_dir": str(self.tmp_path / name), **FAST, **params}
        node = DemoRecorderNode(
            context=self.context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
        )
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def feed(self, node: DemoRecorderNode, positions: list[np.ndarray]) -> list[tuple[int, np.ndarray]]:
        """Each sample to ``_on_joint_state``, stamps 10 ms apart; returns the (stamp ns, q) fed."""
        fed = []
        for q in positions:
            self.stamp_ns += int(1e9 / HZ)
            stamp = TYPES.Time(sec=self.stamp_ns // 10**9, nanosec=self.stamp_ns % 10**9)
            node._on_joint_state(ma.positions_to_joint_state(q, NAMES, TYPES, stamp=stamp))
            fed.append((self.stamp_ns, np.array(q)))
        return fed

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def inprocess(ros_env: dict[str, str], tmp_path: Path) -> Iterator[InProcess]:
    made = InProcess(tmp_path)
    yield made
    made.close()


def within_limits(q: np.ndarray) -> bool:
    return bool(np.all((q >= LOWER - TOL) & (q <= UPPER + TOL)))


def reference_demos(
    node: DemoRecorderNode, samples: list[tuple[int, np.ndarray]]
) -> tuple[list[RecordedDemo], DemoSegmenter]:
    """What a plain segmenter with the node's options makes of ``samples``."""
    segmenter = DemoSegmenter(NAMES, node.session.segmenter.options)
    demos = [segmenter.feed(ns * 1e-9, q, stamp_ns=ns) for ns, q in samples]
    return [d for d in demos if d is not None], segmenter


def scene(obstacles: list[Sphere], frame: str) -> MarkerArray:
    return ma.obstacles_to_marker_array(obstacles, frame, TYPES)


def assert_matches_bags(published: list[JointTrajectory], output: Path) -> None:
    """Every published demo is in the bags, bit for bit, under its key."""
    bagged, errors = read_demo_bags(output)
    assert errors == []
    assert [b.key for b in bagged] == [f"demo_{k + 1:04d}/{ma.demo_key(m)}" for k, m in enumerate(published)]
    for bag_demo, msg in zip(bagged, published):
        times_bag, q_bag = ma.joint_trajectory_arrays(bag_demo.message, NAMES)
        times_pub, q_pub = ma.joint_trajectory_arrays(msg, NAMES)
        np.testing.assert_array_equal(q_bag, q_pub)
        np.testing.assert_array_equal(times_bag, times_pub)


def check_against_stream(
    msg: JointTrajectory, sent: dict[int, np.ndarray], start: np.ndarray, end: np.ndarray
) -> None:
    """The demo's stamp is one of the sent samples' and it runs from rest at ``start`` to rest at ``end``."""
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    assert stamp in sent
    _, q = ma.joint_trajectory_arrays(msg, NAMES)
    np.testing.assert_allclose(q[0], sent[stamp], atol=1e-12)
    np.testing.assert_allclose(q[0], start, atol=1e-3)
    np.testing.assert_allclose(q[-1], end, atol=1e-3)


# -- tests ----------------------------------------------------------------------------------------


@pytest.mark.ros
def test_streamed_motions_become_bagged_and_published_demos(
    recorder_factory: Callable[..., Recorder],
) -> None:
    rec = recorder_factory()
    rec.scene.publish(ma.obstacles_to_marker_array([SPHERE], "world", TYPES))
    wait_until(lambda: rec.latest_status().get("scene_obstacles") == "1", 10.0, "the scene")
    q1 = Q0 + np.array([0.4, 0.3, 0.0, -0.3, 0.0, 0.2, 0.0])
    q2 = Q0 + np.array([-0.3, 0.1, 0.2, 0.0, 0.3, 0.0, 0.0])

    bad = [
        JointState(name=list(NAMES), position=list(np.r_[Q0[:3], np.nan, Q0[4:]])),  # NaN
        ma.positions_to_joint_state(Q0[:6], NAMES[:6], TYPES),  # missing lwr_a7_joint
        JointState(name=list(NAMES), position=list(Q0[:5])),  # 7 names, 5 positions
        JointState(name=list(NAMES), position=list(Q0), velocity=[0.0, 0.0]),  # wrong velocity length
    ]
    rec.send(rest(Q0, 0.6))
    for msg in bad:
        rec.send_raw(msg)
    rec.send(rest(Q0, 0.2) + motion(Q0, q1, 0.8) + rest(q1, 0.6))
    for msg in bad:
        rec.send_raw(msg)
    rec.send(rest(q1, 0.2) + motion(q1, q2, 0.6) + rest(q2, 0.6))

    published = rec.get_demos(2)
    check_against_stream(published[0], rec.sent, Q0, q1)
    check_against_stream(published[1], rec.sent, q1, q2)
    assert_matches_bags(published, rec.output)
    bagged, _ = read_demo_bags(rec.output)
    assert all(len(ma.marker_array_obstacles(b.scene)) == 1 for b in bagged)

    def drops_counted() -> dict[str, str] | None:
        s = rec.latest_status()
        return s if s.get("demos_saved") == "2" and int(s.get("dropped/wrong_length", 0)) >= 1 else None

    status = wait_until(drops_counted, 10.0, "the status to count the bad joint states")
    assert rec.demos.empty()  # the two saved demos are the two announced
    assert int(status["dropped/non_finite"]) >= 1 and int(status["dropped/missing_joints"]) >= 1
    assert status["state"] == "idle" and status["write_failures"] == "0"
    log = rec.output_log()
    assert (
        "demo 1 saved to" in log
        and "demo 2 saved to" in log
        and "dropped a JointState (missing_joints, 1 so far)" in log
    )

    # runtime parameters: thresholds may change, bad values are refused
    assert rec.set_parameter("move_speed", float("nan")).successful is False
    refused = rec.set_parameter("rest_speed", 0.5)
    assert not refused.successful and "must be below move_speed" in refused.reason
    assert rec.set_parameter("output_dir", "/tmp/elsewhere").successful is False
    assert rec.set_parameter("move_speed", 0.2).successful is True

    # still recording after all that
    rec.send(rest(q2, 0.4) + motion(q2, Q0, 0.6) + rest(Q0, 0.6))
    (third,) = rec.get_demos(1)
    check_against_stream(third, rec.sent, q2, Q0)
    assert rec.terminate() == 0
    assert_matches_bags(published + [third], rec.output)


@pytest.mark.ros
def test_out_of_limit_joint_states_are_dropped_and_a_long_excursion_aborts_the_segment(
    inprocess: InProcess,
) -> None:
    node = inprocess.node()
    # demo 1: a 3-sample encoder glitch (a1 0.06 rad past its limit) in the middle of a motion that
    # ends pushed 0.03 rad past a4's limit (within the tolerance: recorded as measured, not clipped)
    q1 = with_joint(Q0 + np.array([0.4, 0.3, 0.0, 0.0, 0.0, 0.2, 0.0]), 3, UPPER[3] + 0.03)
    move = motion(Q0, q1, 0.8)
    glitch = [with_joint(q, 0, UPPER[0] + 0.06) for q in move[40:43]]
    fed = inprocess.feed(node, rest(Q0, 0.6) + move[:40] + glitch + move[43:] + rest(q1, 0.6))
    assert (
        node.session.dropped["out_of_limits"] == 3 and node.session.segmenter.samples_accepted == len(fed) - 3
    )
    assert node.status_values()["dropped/out_of_limits"] == 3
    # demo attempt 2: a4 beyond limit + tolerance for > max_gap = 1.0 s: the segment is aborted by
    # the first sample back inside the limits
    q_far = with_joint(q1, 3, UPPER[3] + 0.3)
    fed += inprocess.feed(node, motion(q1, q_far, 0.4) + rest(q_far, 1.2))
    assert node.session.segmenter.state == "moving" and node.session.segmenter.counts["gap"] == 0
    back = motion(q_far, Q0, 0.6)
    first_inside = next(k for k, q in enumerate(back) if within_limits(q))
    fed += inprocess.feed(node, back[: first_inside + 1])
    assert node.session.segmenter.state == "waiting_for_rest" and node.session.segmenter.counts["gap"] == 1
    fed += inprocess.feed(node, back[first_inside + 1 :] + rest(Q0, 0.6))
    # demo 2: a clean motion afterwards
    q2 = Q0 + np.array([-0.3, 0.1, 0.2, 0.0, 0.3, 0.0, 0.0])
    fed += inprocess.feed(node, motion(Q0, q2, 0.6) + rest(q2, 0.6))

    kept = [(ns, q) for ns, q in fed if within_limits(q)]
    dropped = len(fed) - len(kept)
    assert dropped > 3 + 120  # the glitch, the 1.2 s beyond the limit and the motions' outer parts
    assert node.session.dropped["out_of_limits"] == dropped
    assert node.session.segmenter.samples_accepted == len(kept)
    assert node.session.segmenter.counts["gap"] == 1 and node.session.segmenter.demos_finished == 2
    assert node.session.dropped["non_finite"] == node.session.dropped["missing_joints"] == 0
    wait_until(lambda: node.session.demos_saved == 2, 10.0, "both demos to be bagged")

    # the segmenter got exactly the in-limit samples: the same demos as a plain segmenter fed with them
    expected, segmenter = reference_demos(node, kept)
    assert len(expected) == 2 and segmenter.counts["gap"] == 1
    bagged, errors = read_demo_bags(node.config.output_dir)
    assert errors == [] and [b.key for b in bagged] == [
        f"demo_{k + 1:04d}/{d.key}" for k, d in enumerate(expected)
    ]
    for bag_demo, demo in zip(bagged, expected):
        _, q = ma.joint_trajectory_arrays(bag_demo.message, NAMES)
        np.testing.assert_array_equal(q, demo.positions)
        assert within_limits(q)
        ma.joint_trajectory_demo(bag_demo.message, MODEL)  # the tuner accepts it (it raised on the glitch)
    _, q_first = ma.joint_trajectory_arrays(bagged[0].message, NAMES)
    np.testing.assert_allclose(q_first[0], Q0, atol=1e-9)
    assert q_first[-1, 3] == UPPER[3] + 0.03  # the state within the tolerance was kept as measured
    _, q_second = ma.joint_trajectory_arrays(bagged[1].message, NAMES)
    np.testing.assert_allclose(q_second[[0, -1]], [Q0, q2], atol=1e-9)


@pytest.mark.ros
def test_scenes_outside_world_frame_are_dropped_and_the_previous_scene_kept(inprocess: InProcess) -> None:
    node = inprocess.node()
    node._on_scene(scene([SPHERE], "world"))
    node._on_scene(scene([SPHERE, SPHERE_2], "camera"))  # not transformed: dropped
    mixed = scene([SPHERE, SPHERE_2], "world")
    mixed.markers[-1].header.frame_id = ""  # one marker in '' and one in world: ambiguous, dropped
    node._on_scene(mixed)
    status = node.status_values()
    assert status["bad_scenes"] == 2 and status["scene_obstacles"] == 1
    np.testing.assert_array_equal(node.session.obstacles[0].center, SPHERE.center)
    node._on_scene(scene([SPHERE, SPHERE_2], ""))  # '' alone is read as world_frame, as by the planner
    assert node.status_values()["scene_obstacles"] == 2 and node.session.bad_scenes == 2
    assert node.config.world_frame == "world"  # the default

    # another world frame: the bagged scene is in it
    other = inprocess.node("base", world_frame="base_link")
    other._on_scene(scene([SPHERE, SPHERE_2], "world"))
    assert other.session.bad_scenes == 1 and other.status_values()["scene_obstacles"] == "none"
    other._on_scene(scene([SPHERE_2], "base_link"))
    q1 = Q0 + np.array([0.3, 0.2, 0.0, -0.2, 0.0, 0.1, 0.0])
    inprocess.feed(other, rest(Q0, 0.6) + motion(Q0, q1, 0.6) + rest(q1, 0.6))
    wait_until(lambda: other.session.demos_saved == 1, 10.0, "the demo to be bagged")
    (bagged,), errors = read_demo_bags(other.config.output_dir)
    assert errors == [] and {m.header.frame_id for m in bagged.scene.markers if m.action == 0} == {
        "base_link"
    }
    (obstacle,) = ma.marker_array_obstacles(bagged.scene, expected_frame="base_link")
    np.testing.assert_allclose(obstacle.center, SPHERE_2.center)
    assert obstacle.radius == pytest.approx(SPHERE_2.radius)

    with pytest.raises(ValueError, match="world_frame must not be empty"):
        inprocess.node("empty", world_frame=" ")


@pytest.mark.ros
def test_bad_input_is_counted_and_dropped_while_a_demo_records(
    recorder_factory: Callable[..., Recorder],
) -> None:
    rec = recorder_factory()
    rec.scene.publish(scene([SPHERE], "world"))
    wait_until(lambda: rec.latest_status().get("scene_obstacles") == "1", 10.0, "the scene")
    rec.scene.publish(scene([SPHERE, SPHERE_2], "camera"))  # not in world_frame: dropped, the sphere stays
    wait_until(lambda: rec.latest_status().get("bad_scenes") == "1", 10.0, "the camera scene to be counted")
    assert rec.latest_status()["scene_obstacles"] == "1"
    assert rec.set_parameter("world_frame", "camera").successful is False  # read-only

    q1 = Q0 + np.array([0.4, 0.3, 0.0, -0.3, 0.0, 0.2, 0.0])
    move = motion(Q0, q1, 0.8)
    rec.send(rest(Q0, 0.6) + move[:40])
    wait_until(lambda: rec.latest_status().get("state") == "moving", 10.0, "the motion to be recorded")
    # one bad JointState at a time, mid-motion: each is counted under its reason, the demo goes on
    wrong_names = [name.replace("lwr_", "") for name in NAMES]
    bad = [
        (JointState(), "missing_joints", 1),  # empty
        (JointState(name=list(NAMES), position=list(with_joint(move[40], 2, np.nan))), "non_finite", 1),
        (ma.positions_to_joint_state(move[40], wrong_names, TYPES), "missing_joints", 2),
        (
            ma.positions_to_joint_state(with_joint(move[40], 0, UPPER[0] + 0.1), NAMES, TYPES),
            "out_of_limits",
            1,
        ),
    ]
    for msg, reason, count in bad:
        rec.send_raw(msg)
        wait_until(
            lambda: rec.latest_status().get(f"dropped/{reason}") == str(count),
            10.0,
            f"dropped/{reason} = {count}",
        )
    status = rec.latest_status()
    assert status["state"] == "moving" and status["demos_saved"] == "0"
    rec.send(move[40:] + rest(q1, 0.6))

    (demo,) = rec.get_demos(1)
    check_against_stream(demo, rec.sent, Q0, q1)
    assert_matches_bags([demo], rec.output)
    (bagged,), _ = read_demo_bags(rec.output)
    (obstacle,) = ma.marker_array_obstacles(
        bagged.scene, expected_frame="world"
    )  # the world scene, not the camera one
    np.testing.assert_allclose(obstacle.center, SPHERE.center)
    _, q = ma.joint_trajectory_arrays(demo, NAMES)
    assert within_limits(q)
    ma.joint_trajectory_demo(demo, MODEL)  # the tuner takes it
    status = wait_until(
        lambda: rec.latest_status() if rec.latest_status().get("demos_saved") == "1" else None,
        10.0,
        "the status after the demo",
    )
    assert {
        key: status[key]
        for key in (
            "dropped/missing_joints",
            "dropped/non_finite",
            "dropped/out_of_limits",
            "dropped/wrong_length",
            "dropped/malformed",
            "bad_scenes",
            "segmenter/gap",
            "write_failures",
            "state",
        )
    } == {
        "dropped/missing_joints": "2",
        "dropped/non_finite": "1",
        "dropped/out_of_limits": "1",
        "dropped/wrong_length": "0",
        "dropped/malformed": "0",
        "bad_scenes": "1",
        "segmenter/gap": "0",
        "write_failures": "0",
        "state": "idle",
    }
    log = rec.output_log()
    assert "header.frame_id is 'camera', but expected_frame is 'world'" in log
    assert (
        "dropped a JointState (out_of_limits, 1 so far)" in log
        and "lwr_a1_joint = 3.0671 rad is 0.1000 rad beyond" in log
    )
    assert rec.terminate() == 0


@pytest.mark.ros
def test_trigger_services_record_between_start_and_stop(recorder_factory: Callable[..., Recorder]) -> None:
    rec = recorder_factory(auto_segment=False, storage="sqlite3")
    q1 = Q0 + np.array([0.0, 0.3, 0.3, 0.0, 0.0, 0.0, 0.3])
    response = rec.call(rec.stop_client)
    assert not response.success and response.message == "not recording"
    rec.send(rest(Q0, 0.3) + motion(Q0, q1, 0.6) + rest(q1, 0.5))  # no auto segmentation: nothing
    rec.wait_taken()
    assert rec.call(rec.start_client).success
    again = rec.call(rec.start_client)
    assert not again.success and "already recording" in again.message
    rec.send(motion(q1, Q0, 0.6) + rest(Q0, 0.1))
    rec.wait_taken()
    response = rec.call(rec.stop_client)
    assert response.success and "saved to" in response.message and "demo_0001" in response.message
    (demo,) = rec.get_demos(1)
    wait_until(lambda: rec.latest_status().get("demos_saved") == "1", 10.0, "the status after the demo")
    assert rec.demos.empty()  # the one saved demo is the one announced
    _, q = ma.joint_trajectory_arrays(demo, NAMES)
    np.testing.assert_allclose(q[0], q1, atol=2e-3)  # from the first sample after start
    np.testing.assert_allclose(q[-1], Q0, atol=1e-9)
    assert_matches_bags([demo], rec.output)
    assert (rec.output / "demo_0001" / "demo_0001.db3").is_file()


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_stopping_the_node_saves_a_manual_recording_in_progress(
    recorder_factory: Callable[..., Recorder], sig: int
) -> None:
    rec = recorder_factory(auto_segment=False)
    q1 = Q0 + np.array([0.2, 0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
    rec.send(rest(Q0, 0.2))
    rec.wait_taken()
    assert rec.call(rec.start_client).success
    rec.send(motion(Q0, q1, 0.6))  # still recording: stop_recording never comes
    rec.wait_taken()
    assert rec.latest_status()["segment_samples"] == "60"  # the whole motion
    rec.proc.send_signal(sig)
    assert rec.proc.wait(timeout=15.0) == 0, rec.output_log()
    log = rec.output_log()
    assert "stopping during a manual recording" in log and "saving it" in log, log
    bagged, errors = read_demo_bags(rec.output)  # the bag was closed: readable after the process ended
    assert errors == [] and [b.key.split("/")[0] for b in bagged] == ["demo_0001"]
    _, q = ma.joint_trajectory_arrays(bagged[0].message, NAMES)
    np.testing.assert_allclose(q[0], Q0, atol=2e-3)
    np.testing.assert_allclose(q[-1], q1, atol=1e-9)  # up to the last sample before the signal


@pytest.mark.ros
def test_bad_start_parameters_exit_with_an_error(ros_env: dict[str, str], tmp_path: Path) -> None:
    cmd = [
        sys.executable,
        "-m",
        "dlmioc_ros.nodes.demo_recorder",
        "--ros-args",
        "-p",
        f"output_dir:={tmp_path}",
        "-p",
        "rest_speed:=0.5",
        "-p",
        "move_speed:=0.1",
    ]
    done = subprocess.run(
        cmd, env={**ros_env, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 2
    assert "rest_speed (0.5) must be below move_speed (0.1)" in done.stdout + done.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_announced_demos_survive_sigkill(recorder_factory: Callable[..., Recorder]) -> None:
    rec = recorder_factory()
    targets = [
        Q0 + np.array([0.3, 0.2, 0.0, -0.2, 0.0, 0.1, 0.0]),
        Q0 + np.array([-0.2, 0.0, 0.3, 0.2, 0.0, 0.0, 0.2]),
    ]
    q, stream = Q0, rest(Q0, 0.5)
    for target in targets:
        stream += motion(q, target, 0.6) + rest(target, 0.5)
        q = target
    rec.send(stream)
    published = rec.get_demos(len(targets))  # K = 2 demos announced
    # the third motion is under way when the recorder is killed
    third = motion(q, Q0, 2.0)
    sender = threading.Thread(target=rec.send, args=(third,))
    sender.start()
    wait_until(
        lambda: rec.latest_status().get("state") == "moving", 10.0, "the recorder to record the third motion"
    )
    rec.proc.send_signal(signal.SIGKILL)
    assert rec.proc.wait(timeout=10.0) == -signal.SIGKILL
    sender.join()
    assert rec.demos.empty()
    assert_matches_bags(published, rec.output)
    assert not [p for p in rec.output.iterdir() if p.name.startswith(".")]
