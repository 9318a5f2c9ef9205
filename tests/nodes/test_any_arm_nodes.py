"""A robot that is not bundled, through the nodes, configured by its robot file only.

The 6-DoF arm with a two-finger gripper (``dlmioc_ros/robots/arm6_gripper.yaml``: another
kinematic structure, a base off the world origin, a mimic finger joint) is loaded by each node from
``--ros-args --params-file`` (parsed by rcl, as on a command line): the planner plans the six arm
joints from joint states that also carry the fingers and reaches its goal by FK; the recorder
segments a stream with moving fingers into six-joint demos.
"""

from __future__ import annotations

import queue
import threading
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import PoseStamped  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

import msg_adapters as ma  # noqa: E402
from dlmioc_ros.learning import PlannerSpec  # noqa: E402
from dlmioc_ros.nodes.common import RELIABLE_QOS, SENSOR_QOS, make_executor  # noqa: E402
from dlmioc_ros.nodes.demo_recorder import DemoRecorderNode  # noqa: E402
from dlmioc_ros.nodes.planner import PlannerNode  # noqa: E402
from dlmioc_ros.planning import PlannerOptions  # noqa: E402
from dlmioc_ros.robot.config import RobotConfig  # noqa: E402
from msg_adapters.bags import read_demo_bags  # noqa: E402
from ros_isolation import wait_until  # noqa: E402

ROBOT_FILE = Path(__file__).resolve().parents[2] / "dlmioc_ros" / "robots" / "arm6_gripper.yaml"
ARM6 = tuple(f"arm6_j{i}" for i in range(1, 7))
FINGERS = ("finger_left_joint", "finger_right_joint")
TYPES = ma.rclpy_types()
MODEL = PlannerSpec.from_robot(RobotConfig.from_file(ROBOT_FILE), PlannerOptions()).build_model()
Q0 = np.asarray(MODEL.default_posture)


class RobotGraph:
    """Nodes in a private context whose arguments are ``--ros-args --params-file <robot file>``."""

    def __init__(self) -> None:
        self.context = Context()
        rclpy.init(context=self.context, args=["--ros-args", "--params-file", str(ROBOT_FILE)])
        self.executor = make_executor(self.context)
        self.nodes: list[Node] = []
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def add(self, node: Node) -> Any:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def close(self) -> None:
        self.executor.shutdown(timeout_sec=5.0)
        self.thread.join(timeout=5.0)
        for node in self.nodes:
            node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def graph(ros_env: dict[str, str]) -> Iterator[RobotGraph]:
    made = RobotGraph()
    yield made
    made.close()


def arm_and_fingers(q_arm: np.ndarray, fingers: tuple[float, float]) -> tuple[list[str], list[float]]:
    """Names and positions of a joint state with the fingers first and the arm reversed."""
    names = [*FINGERS, *reversed(ARM6)]
    return names, [*fingers, *np.asarray(q_arm)[::-1].tolist()]


def test_the_planner_plans_only_the_arm_joints_of_the_robot_file_and_reaches_the_goal(graph):
    planner = graph.add(
        PlannerNode(context=graph.context, parameter_overrides=[Parameter("planner_id", value="arm6")])
    )
    assert planner.model.joint_names == ARM6
    assert [name for name, _ in planner.model_config.spec.held_joints] == list(FINGERS)
    assert planner.space.names[:6] == tuple(f"joint_velocity/{n}" for n in ARM6)
    helper = graph.add(Node("helper", context=graph.context))
    got: queue.Queue[JointTrajectory] = queue.Queue()
    helper.create_subscription(JointTrajectory, "planned_trajectory", got.put, RELIABLE_QOS)
    joints = helper.create_publisher(JointState, "joint_states", SENSOR_QOS)
    goals = helper.create_publisher(PoseStamped, "goal_pose", RELIABLE_QOS)
    joint_goals = helper.create_publisher(JointState, "goal_joints", RELIABLE_QOS)
    wait_until(lambda: all(p.get_subscription_count() for p in (joints, goals, joint_goals)), 10.0, "planner")
    q_start = Q0 + np.array([0.1, -0.1, 0.1, 0.2, -0.1, 0.3])
    names, positions = arm_and_fingers(q_start, (0.03, 0.03))
    wait_until(
        lambda: (
            joints.publish(JointState(name=names, position=positions)) or planner.session.q_latest is not None
        ),
        10.0,
        "the joint state with finger joints to be taken",
    )
    np.testing.assert_allclose(planner.session.q_latest, q_start)
    goal = MODEL.end_effector_positions(q_start[None])[0] + np.array([-0.15, 0.2, 0.05])
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in goal)
    msg.pose.orientation.w = 1.0
    goals.publish(msg)
    trajectory = got.get(timeout=30.0)
    assert tuple(trajectory.joint_names) == ARM6  # the fingers are never part of a plan
    _, q = ma.joint_trajectory_arrays(trajectory, ARM6)
    np.testing.assert_allclose(q[0], q_start, atol=1e-9)
    assert np.linalg.norm(MODEL.end_effector_positions(q[-1:])[0] - goal) < 2e-3
    # a joint goal that names the fingers too: they are ignored, the arm goes to its six values
    q_goal = q_start + np.array([0.3, 0.2, -0.2, 0.1, 0.2, -0.3])
    names, positions = arm_and_fingers(q_goal, (0.04, 0.04))
    joint_goals.publish(JointState(name=names, position=positions))
    trajectory = got.get(timeout=30.0)
    assert tuple(trajectory.joint_names) == ARM6
    _, q = ma.joint_trajectory_arrays(trajectory, ARM6)
    np.testing.assert_allclose(q[0], q_start, atol=1e-9)
    assert np.max(np.abs(q[-1] - q_goal)) < 2e-3
    wait_until(lambda: planner.session.counts()["live_plans"] == 2, 10.0, "the second live plan counted")
    assert planner.session.counts()["dropped"] == 0


def test_the_recorder_segments_a_stream_that_also_carries_moving_fingers(graph, tmp_path):
    fast = {"rest_duration": 0.3, "pre_roll": 0.1, "post_roll": 0.1, "max_gap": 1.0, "status_period": 0.2}
    overrides = {"output_dir": str(tmp_path / "demos"), **fast}
    recorder = graph.add(
        DemoRecorderNode(
            context=graph.context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()]
        )
    )
    assert recorder.joint_names == ARM6
    q1 = Q0 + np.array([0.4, -0.2, 0.3, 0.0, 0.2, -0.3])
    hz, stamp_ns = 100.0, 1_700_000_000 * 10**9
    steps = np.arange(1, 81) / 80
    blend = 10 * steps**3 - 15 * steps**4 + 6 * steps**5
    stream = [(Q0, 0.0)] * 60 + [(Q0 + (q1 - Q0) * b, 0.04 * b) for b in blend] + [(q1, 0.04)] * 60
    for q, finger in stream:
        stamp_ns += int(1e9 / hz)
        names, positions = arm_and_fingers(q, (finger, finger))
        msg = JointState(name=names, position=positions)
        msg.header.stamp = TYPES.Time(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)
        recorder._on_joint_state(msg)
    wait_until(lambda: recorder.status_values().get("demos_saved") == 1, 10.0, "the demo to be saved")
    assert recorder.session.dropped.get("out_of_limits", 0) == 0
    bagged, errors = read_demo_bags(tmp_path / "demos")
    assert errors == [] and len(bagged) == 1
    _, q = ma.joint_trajectory_arrays(bagged[0].message, ARM6)
    assert tuple(bagged[0].message.joint_names) == ARM6
    np.testing.assert_allclose(q[0], Q0, atol=1e-6)
    np.testing.assert_allclose(q[-1], q1, atol=1e-6)


def test_empty_list_overrides_mean_the_robot_defaults(ros_env, tmp_path):
    context = Context()
    args = ["--ros-args", "-p", "default_posture:=[]", "-p", "key_points:=[lwr_elbow, lwr_palm]"]
    rclpy.init(context=context, args=[*args, "-p", "key_point_radii:=[]"])
    try:
        node = DemoRecorderNode(
            context=context, parameter_overrides=[Parameter("output_dir", value=str(tmp_path))]
        )
        spec = node_spec(node)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
    assert spec.default_posture == (0.0,) * 7  # mid-range of the LWR's symmetric limits
    assert [kp.radius for kp in spec.key_points] == [0.07, 0.05]


def node_spec(node: Node) -> PlannerSpec:
    from dlmioc_ros.nodes.common import read_model_config

    return read_model_config(node).spec
