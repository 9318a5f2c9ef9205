"""demo_recorder as a real process: streamed joint states → bagged and published demos, SIGKILL safety.

Every test starts the real entry point (``python -m dlmioc_ros.nodes.demo_recorder``) in the
test's isolated ROS domain, with a helper node in a private context of the test process that
publishes JointStates (stamped with synthetic times, at twice real time), listens on
``demos/trajectory`` and ``demo_recorder/status`` and calls the Trigger services.  The helper
waits for the recorder's subscriptions, publishers and services before sending anything.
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
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.parameter_client import AsyncParameterClient  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

import msg_adapters as ma  # noqa: E402
from dlmioc_ros.nodes.common import LATCHED_QOS, RELIABLE_QOS  # noqa: E402
from dlmioc_ros.planning import Sphere  # noqa: E402
from dlmioc_ros.processes import node_command, stop_node_process  # noqa: E402
from dlmioc_ros.recording import read_demo_bags  # noqa: E402
from dlmioc_ros.robot import LWR_DEFAULT_POSTURE  # noqa: E402
from ros_isolation import wait_until  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TYPES = ma.rclpy_types()
NAMES = tuple(f"lwr_a{i}_joint" for i in range(1, 8))
Q0 = np.array(LWR_DEFAULT_POSTURE)
HZ = 100.0
SPEEDUP = 2.0  # stamps advance 10 ms per sample, samples go out every 5 ms
SPHERE = Sphere(center=[0.6, 0.25, 0.45], radius=0.08)
# Short rests and rolls keep the streams brief; a generous max_gap absorbs scheduling hiccups.
FAST = {"rest_duration": 0.3, "pre_roll": 0.1, "post_roll": 0.1, "max_gap": 1.0, "status_period": 0.2}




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
        self.proc = subprocess.Popen(cmd, env={**env, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"},
                                     stdout=self.log, stderr=subprocess.STDOUT, cwd=ROOT)
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node("recorder_test_helper", context=self.context)
        self.demos: queue.Queue[JointTrajectory] = queue.Queue()
        self.status: list[dict[str, str]] = []
        self.demo_sub = self.node.create_subscription(JointTrajectory, "demos/trajectory", self.demos.put, RELIABLE_QOS)
        self.status_sub = self.node.create_subscription(DiagnosticArray, "demo_recorder/status", self._on_status, RELIABLE_QOS)
        # a reliable publisher, as a robot driver's: matches the recorder's best-effort subscription
        self.joints = self.node.create_publisher(JointState, "joint_states",
                                                 QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.scene = self.node.create_publisher(MarkerArray, "scene", LATCHED_QOS)
        self.start_client = self.node.create_client(Trigger, "demo_recorder/start_recording")
        self.stop_client = self.node.create_client(Trigger, "demo_recorder/stop_recording")
        self.params = AsyncParameterClient(self.node, "demo_recorder")
        self.executor = SingleThreadedExecutor(context=self.context)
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
            return (self.joints.get_subscription_count() > 0 and self.scene.get_subscription_count() > 0
                    and self.demo_sub.get_publisher_count() > 0 and self.status_sub.get_publisher_count() > 0
                    and self.start_client.service_is_ready() and self.stop_client.service_is_ready())
        wait_until(ready, timeout, "the recorder's topics and services")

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

    def send_raw(self, msg: JointState) -> None:
        self.stamp_ns += int(1e9 / HZ)
        msg.header.stamp.sec, msg.header.stamp.nanosec = self.stamp_ns // 10**9, self.stamp_ns % 10**9
        self.joints.publish(msg)

    def call(self, client: Any) -> Trigger.Response:
        future = client.call_async(Trigger.Request())
        wait_until(future.done, 10.0, "a Trigger response")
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


def check_against_stream(msg: JointTrajectory, sent: dict[int, np.ndarray], start: np.ndarray, end: np.ndarray) -> None:
    """The demo's stamp is one of the sent samples' and it runs from rest at ``start`` to rest at ``end``."""
    stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
    assert stamp in sent
    _, q = ma.joint_trajectory_arrays(msg, NAMES)
    np.testing.assert_allclose(q[0], sent[stamp], atol=1e-12)
    np.testing.assert_allclose(q[0], start, atol=1e-3)
    np.testing.assert_allclose(q[-1], end, atol=1e-3)


# -- tests ----------------------------------------------------------------------------------------


@pytest.mark.ros
def test_streamed_motions_become_bagged_and_published_demos(recorder_factory: Callable[..., Recorder]) -> None:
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
    assert rec.demos.empty()
    assert_matches_bags(published, rec.output)
    bagged, _ = read_demo_bags(rec.output)
    assert all(len(ma.marker_array_obstacles(b.scene)) == 1 for b in bagged)

    def drops_counted() -> dict[str, str] | None:
        s = rec.latest_status()
        return s if s.get("demos_saved") == "2" and int(s.get("dropped/wrong_length", 0)) >= 1 else None
    status = wait_until(drops_counted, 10.0, "the status to count the bad joint states")
    assert int(status["dropped/non_finite"]) >= 1 and int(status["dropped/missing_joints"]) >= 1
    assert status["state"] == "idle" and status["write_failures"] == "0"
    log = rec.output_log()
    assert "demo 1 saved to" in log and "demo 2 saved to" in log and "dropped a JointState (missing_joints, 1 so far)" in log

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
def test_trigger_services_record_between_start_and_stop(recorder_factory: Callable[..., Recorder]) -> None:
    rec = recorder_factory(auto_segment=False, storage="sqlite3")
    q1 = Q0 + np.array([0.0, 0.3, 0.3, 0.0, 0.0, 0.0, 0.3])
    response = rec.call(rec.stop_client)
    assert not response.success and response.message == "not recording"
    rec.send(rest(Q0, 0.3) + motion(Q0, q1, 0.6) + rest(q1, 0.5))  # no auto segmentation: nothing
    assert rec.call(rec.start_client).success
    again = rec.call(rec.start_client)
    assert not again.success and "already recording" in again.message
    rec.send(motion(q1, Q0, 0.6) + rest(Q0, 0.1))
    response = rec.call(rec.stop_client)
    assert response.success and "saved to" in response.message and "demo_0001" in response.message
    (demo,) = rec.get_demos(1)
    assert rec.demos.empty()
    _, q = ma.joint_trajectory_arrays(demo, NAMES)
    np.testing.assert_allclose(q[0], q1, atol=2e-3)  # from the first sample after start
    np.testing.assert_allclose(q[-1], Q0, atol=1e-9)
    assert_matches_bags([demo], rec.output)
    assert (rec.output / "demo_0001" / "demo_0001.db3").is_file()


@pytest.mark.ros
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_stopping_the_node_saves_a_manual_recording_in_progress(recorder_factory: Callable[..., Recorder], sig: int) -> None:
    rec = recorder_factory(auto_segment=False)
    q1 = Q0 + np.array([0.2, 0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
    rec.send(rest(Q0, 0.2))
    assert rec.call(rec.start_client).success
    rec.send(motion(Q0, q1, 0.6))  # still recording: stop_recording never comes
    wait_until(lambda: int(rec.latest_status().get("segment_samples", 0)) >= 60, 10.0, "the recorder to have the whole motion")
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
    cmd = [sys.executable, "-m", "dlmioc_ros.nodes.demo_recorder", "--ros-args",
           "-p", f"output_dir:={tmp_path}", "-p", "rest_speed:=0.5", "-p", "move_speed:=0.1"]
    done = subprocess.run(cmd, env={**ros_env, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert "rest_speed (0.5) must be below move_speed (0.1)" in done.stdout + done.stderr


@pytest.mark.ros
@pytest.mark.slow
def test_announced_demos_survive_sigkill(recorder_factory: Callable[..., Recorder]) -> None:
    rec = recorder_factory()
    targets = [Q0 + np.array([0.3, 0.2, 0.0, -0.2, 0.0, 0.1, 0.0]), Q0 + np.array([-0.2, 0.0, 0.3, 0.2, 0.0, 0.0, 0.2])]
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
    wait_until(lambda: rec.latest_status().get("state") == "moving", 10.0, "the recorder to record the third motion")
    rec.proc.send_signal(signal.SIGKILL)
    assert rec.proc.wait(timeout=10.0) == -signal.SIGKILL
    sender.join()
    assert rec.demos.empty()
    assert_matches_bags(published, rec.output)
    assert not [p for p in rec.output.iterdir() if p.name.startswith(".")]
