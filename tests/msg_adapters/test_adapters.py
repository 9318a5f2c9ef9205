"""msg_adapters: round trips with rclpy and rosbags classes, joint order by name, bad input.

No ROS graph: messages are built in-process, serialized to CDR by the library that built them and
deserialized by BOTH libraries (rosbags typestore and ``rclpy.serialization``), so every builder
is shown to produce a valid message and every reader to accept both kinds.
"""

from __future__ import annotations

import importlib
import math
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

import msg_adapters as ma
from dlmioc_ros.learning.timing import DurationModel
from dlmioc_ros.planning.scene import Cylinder, GraspObject, PositionGoal, Sphere
from msg_adapters import AdapterError
from msg_adapters.geometry import ADD, DELETE, DELETEALL, LINE_STRIP, SPHERE

ROOT = Path(__file__).resolve().parents[2]
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
FLAVORS = ("rclpy", "rosbags")
ARM = ("a1", "a2", "a3", "a4", "a5")


@pytest.fixture(scope="module")
def all_types() -> dict[str, ma.MessageTypes]:
    return {"rclpy": ma.rclpy_types(), "rosbags": ma.rosbags_types(TYPESTORE)}


@pytest.fixture(params=FLAVORS)
def types(request: pytest.FixtureRequest, all_types: dict[str, ma.MessageTypes]) -> ma.MessageTypes:
    return all_types[request.param]


def wire_copies(msg: Any) -> list[Any]:
    """``msg`` plus its CDR round trips through rosbags and through rclpy (either library serializes)."""
    from rclpy.serialization import deserialize_message, serialize_message

    if hasattr(type(msg), "__msgtype__"):  # a rosbags dataclass
        typename = msg.__msgtype__
        raw = bytes(TYPESTORE.serialize_cdr(msg, typename))
    else:
        typename = f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"
        raw = serialize_message(msg)
    package, _, name = typename.split("/")
    rclpy_cls = getattr(importlib.import_module(f"{package}.msg"), name)
    return [msg, rosbags_deserialize(raw, typename), deserialize_message(raw, rclpy_cls)]


def rosbags_deserialize(raw: bytes, typename: str) -> Any:
    """``TYPESTORE.deserialize_cdr`` that tolerates trailing bytes after the CDR payload.

    ``rclpy.serialization.serialize_message`` (Jazzy, rmw_fastrtps) returns a buffer longer than
    the payload when the message has empty float64 sequences (e.g. JointState.effort = []): up to
    a few bytes per such sequence, not always zero.  rosbags' ``deserialize_cdr`` rejects more
    than 3 trailing bytes ("CDR message size mismatch"), so decode with the message definition's
    own function and check only that the payload fits.
    """
    assert raw[:4] == b"\x00\x01\x00\x00", raw[:4]  # little-endian CDR
    msgdef = TYPESTORE.get_msgdef(typename)
    msg, end = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, TYPESTORE)
    assert end <= len(raw) - 4
    return msg


def raises(match: str):
    return pytest.raises(AdapterError, match=match)


# -- types and stamps --------------------------------------------------------------------------


def test_importing_the_package_needs_no_ros() -> None:
    code = (
        "import sys, msg_adapters; "
        "bad = [m for m in sys.modules if m.split('.')[0] in "
        "('rclpy', 'rosbags', 'trajectory_msgs', 'sensor_msgs', 'std_msgs')]; "
        "assert not bad, bad"
    )
    subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, check=True, env=dict(os.environ, PYTHONPATH=str(ROOT))
    )


_BUILD_ALL = """
import numpy as np, msg_adapters as ma
from dlmioc_ros.planning.scene import Cylinder, GraspObject, PositionGoal, Sphere
t = ma.rclpy_types()
ma.trajectory_to_joint_trajectory(np.zeros((3, 2)), 0.1, ["a", "b"], t, stamp=1.5)
ma.positions_to_joint_state(np.zeros(2), ["a", "b"], t, velocities=np.zeros(2))
ma.points_to_path(np.zeros((2, 3)), "world", t)
ma.point_to_point_stamped(np.zeros(3), "world", t)
ma.position_goal_to_pose_stamped(PositionGoal(position=np.zeros(3), orientation=np.eye(3)), "world", t)
ma.obstacles_to_marker_array(
    [Sphere(center=np.zeros(3), radius=0.1), \
Cylinder(center=np.zeros(3), axis=[1, 0, 0], radius=0.1, half_length=0.2)],
    "world", t)
ma.scene_to_marker_array(
    [Sphere(center=np.zeros(3), radius=0.1)], "world", t,
    grasp_object=GraspObject(base=np.zeros(3), axis=[0, 1, 1], height=0.2, \
profile_heights=[0, 0.1, 0.15, 0.2],
                             profile_radii=[0.03, 0.04, 0.02, 0.02], center_of_mass_height=0.08))
ma.theta_to_multiarray(np.ones(2), ["a", "b"], t)
ma.diagnostics("x", {"a": 1.0}, t, level=2)
"""


def test_rclpy_builders_pass_rclpy_field_checks() -> None:
    # Jazzy's generated classes check field types only with ROS_PYTHON_CHECK_FIELDS=1 (read at
    # import), and without the check an int in a byte field serializes to garbage silently.
    env = dict(os.environ, ROS_PYTHON_CHECK_FIELDS="1", PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-c", _BUILD_ALL], cwd=ROOT, check=True, env=env)


def test_types_namespaces(all_types: dict[str, ma.MessageTypes]) -> None:
    assert all_types["rclpy"].byte(2) == b"\x02"
    assert all_types["rosbags"].byte(2) == 2
    assert all_types["rosbags"].Marker.__msgtype__ == "visualization_msgs/msg/Marker"
    with raises(r"typestore lacks message types \['builtin_interfaces/msg/Time'"):
        ma.rosbags_types(SimpleNamespace(types={}))
    with raises(r"byte field value must be in \[0, 255\], got 256"):
        all_types["rclpy"].byte(256)


@pytest.mark.parametrize("seconds", [0.0, 1e-9, 0.5, 1.25, 12345.000000001, 0.9999999996, 2.0**31 - 1])
def test_time_round_trip(types: ma.MessageTypes, seconds: float) -> None:
    stamp = ma.seconds_to_time(seconds, types)
    assert 0 <= stamp.nanosec < 1_000_000_000
    for copy in wire_copies(stamp):
        assert ma.time_to_seconds(copy) == pytest.approx(seconds, abs=1e-9)
    assert ma.seconds_to_time(0.9999999996, types).sec == 1  # rounding carries into sec


@pytest.mark.parametrize("seconds", [-2.75, -1e-9, 0.0, 3.5])
def test_duration_round_trip(types: ma.MessageTypes, seconds: float) -> None:
    duration = ma.seconds_to_duration(seconds, types)
    assert 0 <= duration.nanosec < 1_000_000_000
    for copy in wire_copies(duration):
        assert ma.duration_to_seconds(copy) == pytest.approx(seconds, abs=1e-9)
    assert (ma.seconds_to_duration(-0.25, types).sec, ma.seconds_to_duration(-0.25, types).nanosec) == (
        -1,
        750_000_000,
    )


def test_stamp_errors(types: ma.MessageTypes) -> None:
    with raises(r"stamp must be ≥ 0 s, got -1.0"):
        ma.seconds_to_time(-1.0, types)
    with raises(r"stamp must be finite, got nan"):
        ma.seconds_to_time(float("nan"), types)
    with raises(r"does not fit an int32 sec field"):
        ma.seconds_to_duration(2.0**31, types)
    with raises(r"stamp.nanosec must be in \[0, 1e9\), got 1000000000"):
        ma.time_to_seconds(SimpleNamespace(sec=1, nanosec=1_000_000_000))
    with raises(r"stamp.sec must be ≥ 0 for a Time, got -3"):
        ma.time_to_seconds(SimpleNamespace(sec=-3, nanosec=0))
    with raises(r"has no field 'nanosec'"):
        ma.duration_to_seconds(SimpleNamespace(sec=1))
    header = ma.make_header("world", types, ma.seconds_to_time(4.5, types))  # a Time is copied
    assert (header.frame_id, header.stamp.sec, header.stamp.nanosec) == ("world", 4, 500_000_000)


# -- JointState --------------------------------------------------------------------------------


def test_joint_state_maps_by_name(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    q = rng.uniform(-1, 1, len(ARM))
    order = rng.permutation(len(ARM))
    names = [ARM[i] for i in order] + ["gripper"]
    msg = ma.positions_to_joint_state(np.r_[q[order], 0.04], names, types, stamp=3.0, velocities=np.zeros(6))
    for copy in wire_copies(msg):
        np.testing.assert_array_equal(ma.joint_state_positions(copy, ARM), q)
    with raises(r"JointState.name has joints \['gripper'\] that the model does not know"):
        ma.joint_state_positions(msg, ARM, allow_extra=False)


def test_joint_state_with_the_lwr_model(types: ma.MessageTypes) -> None:
    from dlmioc_ros.robot.model import default_lwr_model

    model = default_lwr_model()
    q = 0.5 * (model.lower + model.upper)
    names = list(reversed(model.joint_names))
    msg = ma.positions_to_joint_state(q[::-1], names, types)
    got = ma.joint_state_positions(wire_copies(msg)[1], model.joint_names)
    np.testing.assert_array_equal(got, q)
    ma.check_joint_limits(got, model.joint_names, model.lower, model.upper)
    high = got.copy()
    high[2] = model.upper[2] + 0.1
    with raises(rf"leave the joint limits .* for joints \['{model.joint_names[2]}'\]"):
        ma.check_joint_limits(high, model.joint_names, model.lower, model.upper, tolerance=1e-3)


def joint_state(**fields: Any) -> SimpleNamespace:
    base = dict(name=["a1", "a2"], position=[0.1, 0.2], velocity=[], effort=[])
    base.update(fields)
    return SimpleNamespace(**base)


@pytest.mark.parametrize(
    ("fields", "wanted", "match"),
    [
        ({}, ("a1", "a2", "a3"), r"JointState.name lacks joints \['a3'\]; it has \['a1', 'a2'\]"),
        ({"name": ["a1", "a1"]}, ("a1",), r"JointState.name has duplicate names \['a1'\]"),
        (
            {"position": [0.1]},
            ("a1",),
            r"JointState.position has shape \(1,\) but JointState.name has 2 joints",
        ),
        ({"position": [0.1, float("nan")]}, ("a1", "a2"), r"JointState.position .*NaN or inf.*\['a2'\]"),
        ({"position": [0.1, float("inf")]}, ("a2",), r"NaN or inf.*\['a2'\]"),
        (
            {"velocity": [1.0]},
            ("a1",),
            r"JointState.velocity has shape \(1,\); it must be empty or match the 2",
        ),
        ({"name": ["a1", ""]}, ("a1",), r"JointState.name contains an empty name"),
        ({"name": [], "position": []}, ("a1",), r"JointState.name is empty"),
        (
            {"name": [f"j{i}" for i in range(65)], "position": [0.0] * 65},
            ("j1",),
            r"JointState.name has 65 entries, more than the cap of 64",
        ),
        ({"position": [[0.1, 0.2]]}, ("a1",), r"JointState.position must be 1-D, got shape \(1, 2\)"),
        ({}, ("a1", "a1"), r"joint_names \(requested\) has duplicate names \['a1'\]"),
    ],
)
def test_joint_state_errors(fields: dict[str, Any], wanted: tuple[str, ...], match: str) -> None:
    with raises(match):
        ma.joint_state_positions(joint_state(**fields), wanted)


def test_joint_state_ignores_nan_in_extra_joints() -> None:
    msg = joint_state(name=["a1", "gripper"], position=[0.3, float("nan")])
    np.testing.assert_array_equal(ma.joint_state_positions(msg, ("a1",)), [0.3])
    with raises(r"position has shape \(2,\) but there are 3 joint_names \['a', 'b', 'c'\]"):
        ma.positions_to_joint_state(np.zeros(2), ["a", "b", "c"], ma.rosbags_types(TYPESTORE))


# -- JointTrajectory ---------------------------------------------------------------------------


def test_trajectory_round_trip_in_model_order(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    n_steps, dt = 30, 0.05
    positions = np.cumsum(rng.normal(0, 0.01, (n_steps + 1, len(ARM))), axis=0)  # PlanResult.trajectory shape
    order = rng.permutation(len(ARM))
    msg = ma.trajectory_to_joint_trajectory(
        positions[:, order], dt, [ARM[i] for i in order], types, stamp=7.25
    )
    assert [p.time_from_start.nanosec for p in msg.points[:3]] == [0, 50_000_000, 100_000_000]
    for copy in wire_copies(msg):
        times, got = ma.joint_trajectory_arrays(copy, ARM)
        np.testing.assert_allclose(times, dt * np.arange(n_steps + 1), atol=1e-9)
        np.testing.assert_array_equal(got, positions)
        assert ma.time_to_seconds(copy.header.stamp) == 7.25
        assert list(copy.joint_names) == [ARM[i] for i in order]


def test_trajectory_derivatives_are_exact_for_quadratics(types: ma.MessageTypes) -> None:
    times = np.array([0.0, 0.1, 0.25, 0.3, 0.5, 0.9])  # non-uniform steps
    positions = np.stack([times**2, 3.0 * times - times**2], axis=1)
    msg = ma.trajectory_to_joint_trajectory(positions, times, ["x", "y"], types, rest_ends=False)
    vel = np.array([p.velocities for p in msg.points])
    acc = np.array([p.accelerations for p in msg.points])
    np.testing.assert_allclose(vel[1:-1], np.stack([2 * times, 3.0 - 2 * times], axis=1)[1:-1], atol=1e-12)
    np.testing.assert_allclose(acc, np.tile([2.0, -2.0], (len(times), 1)), atol=1e-9)
    rest = ma.trajectory_to_joint_trajectory(positions, times, ["x", "y"], types)
    for point in (rest.points[0], rest.points[-1]):
        assert list(point.velocities) == [0.0, 0.0] and list(point.accelerations) == [0.0, 0.0]
    single = ma.trajectory_to_joint_trajectory(positions[:1], 0.1, ["x", "y"], types)
    assert len(single.points) == 1 and list(single.points[0].velocities) == [0.0, 0.0]
    np.testing.assert_allclose(
        ma.joint_trajectory_arrays(wire_copies(msg)[2], ["y", "x"])[1], positions[:, ::-1]
    )


def fake_trajectory(
    times: list[float], rows: list[list[float]], names: tuple[str, ...] = ("a1", "a2")
) -> SimpleNamespace:
    points = [
        SimpleNamespace(
            positions=row,
            velocities=[],
            accelerations=[],
            effort=[],
            time_from_start=SimpleNamespace(
                sec=int(np.floor(t)), nanosec=int(round((t - np.floor(t)) * 1e9))
            ),
        )
        for t, row in zip(times, rows)
    ]
    return SimpleNamespace(joint_names=list(names), points=points)


@pytest.mark.parametrize(
    ("msg", "match"),
    [
        (
            fake_trajectory([0.0, 0.5, 0.5], [[0, 0]] * 3),
            r"must increase strictly: points\[2\] at 0.5 s follows points\[1\] at 0.5 s",
        ),
        (
            fake_trajectory([0.0, 0.5, 0.2], [[0, 0]] * 3),
            r"points\[2\] at 0.2 s follows points\[1\] at 0.5 s",
        ),
        (fake_trajectory([-1.0, 0.5], [[0, 0]] * 2), r"points\[0\].time_from_start must be ≥ 0"),
        (
            fake_trajectory([0.0, 0.5], [[0, 0], [0]]),
            r"points\[1\].positions has shape \(1,\), expected \(2,\)",
        ),
        (
            fake_trajectory([0.0, 0.5], [[0, 0], [0, float("nan")]]),
            r"NaN or inf .*\['a2'\]; first at index \(1, 1\)",
        ),
        (fake_trajectory([], []), r"JointTrajectory.points is empty"),
        (
            fake_trajectory([0.0], [[0, 0, 0]], ("a1", "a2", "hand")),
            r"has joints \['hand'\] that the model does not know",
        ),
        (fake_trajectory([0.0], [[0]], ("a1",)), r"JointTrajectory.joint_names lacks joints \['a2'\]"),
        (fake_trajectory([0.0], [[0, 0]], ("a1", "a1")), r"joint_names has duplicate names \['a1'\]"),
        (
            SimpleNamespace(joint_names=["a1", "a2"], points=[None] * (ma.MAX_POINTS + 1)),
            r"has 100001 entries, more than the cap of 100000",
        ),
        (SimpleNamespace(joint_names=["a1", "a2"]), r"has no field 'points'"),
    ],
)
def test_joint_trajectory_errors(msg: Any, match: str) -> None:
    with raises(match):
        ma.joint_trajectory_arrays(msg, ("a1", "a2"))


def test_joint_trajectory_velocities_length_checked() -> None:
    msg = fake_trajectory([0.0], [[0, 0]])
    msg.points[0].velocities = [1.0]
    with raises(r"points\[0\].velocities has 1 entries; it must be empty or 2"):
        ma.joint_trajectory_arrays(msg, ("a1", "a2"))
    ok = fake_trajectory([0.0, 1.0], [[0, 0], [1, 2]], ("a2", "hand"))
    assert ma.joint_trajectory_arrays(ok, ("a2",), allow_extra=True)[1].tolist() == [[0.0], [1.0]]


@pytest.mark.parametrize(
    ("positions", "timing", "names", "match"),
    [
        (np.zeros((3, 2)), 0.0, ["a", "b"], r"dt must be finite and > 0 s, got 0.0"),
        (np.zeros((3, 2)), float("nan"), ["a", "b"], r"dt must be finite and > 0 s, got nan"),
        (np.zeros((3, 2)), [0.0, 0.2, 0.1], ["a", "b"], r"times must increase strictly: times\[2\] = 0.1"),
        (np.zeros((3, 2)), [0.0, 0.1], ["a", "b"], r"times has shape \(2,\), positions have 3 rows"),
        (np.zeros((3, 2)), [0.0, 1e-10, 2e-10], ["a", "b"], r"round to the same nanosecond"),
        (np.zeros((3, 2)), 0.1, ["a", "b", "c"], r"positions has shape \(3, 2\) but there are 3 joint_names"),
        (np.zeros((0, 2)), 0.1, ["a", "b"], r"positions \(rows\) is empty"),
        (np.zeros(3), 0.1, ["a", "b"], r"positions must have shape \(N, n\), got \(3,\)"),
        (np.array([[0.0, 0.0], [0.0, np.inf]]), 0.1, ["a", "b"], r"positions .*NaN or inf.*\['b'\]"),
        (np.zeros((2, 2)), 0.1, ["a", "a"], r"joint_names has duplicate names \['a'\]"),
    ],
)
def test_trajectory_builder_errors(
    all_types: dict[str, ma.MessageTypes], positions: np.ndarray, timing: Any, names: list[str], match: str
) -> None:
    with raises(match):
        ma.trajectory_to_joint_trajectory(positions, timing, names, all_types["rosbags"])


# -- Path, PointStamped, PoseStamped -----------------------------------------------------------


def test_path_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    points = rng.uniform(-1, 1, (25, 3))
    msg = ma.points_to_path(points, "world", types, stamp=1.5)
    for copy in wire_copies(msg):
        np.testing.assert_array_equal(ma.path_points(copy, expected_frame="world"), points)
        assert copy.poses[3].header.frame_id == "world" and copy.poses[3].pose.orientation.w == 1.0
    with raises(r"Path.header.frame_id is 'world', expected 'map'"):
        ma.path_points(msg, expected_frame="map")
    msg.poses[4].header.frame_id = "tool0"
    with raises(r"Path.poses\[4\].header.frame_id is 'tool0' but Path.header.frame_id is 'world'"):
        ma.path_points(msg)
    msg.poses[4].header.frame_id = ""
    msg.poses[2].pose.position.y = float("nan")
    with raises(
        r"Path.poses positions \(shape \(25, 3\)\) contains NaN or inf at 1 entries; first at index \(2, 1\)"
    ):
        ma.path_points(msg)


def test_path_errors(types: ma.MessageTypes) -> None:
    with raises(r"Path.poses is empty"):
        ma.path_points(types.Path(header=ma.make_header("world", types), poses=[]))
    with raises(r"points must have shape \(N, 3\), got \(4, 2\)"):
        ma.points_to_path(np.zeros((4, 2)), "world", types)
    with raises(r"points is empty"):
        ma.points_to_path(np.zeros((0, 3)), "world", types)
    with raises(r"points .*NaN or inf"):
        ma.points_to_path(np.array([[0.0, np.nan, 0.0]]), "world", types)
    with raises(r"frame_id must be a string"):
        ma.points_to_path(np.zeros((1, 3)), None, types)  # type: ignore[arg-type]


def test_point_stamped_round_trip(types: ma.MessageTypes) -> None:
    msg = ma.point_to_point_stamped(np.array([0.4, -0.1, 0.9]), "world", types)
    for copy in wire_copies(msg):
        np.testing.assert_array_equal(ma.point_stamped_array(copy, expected_frame="world"), [0.4, -0.1, 0.9])
    msg.point.z = float("inf")
    with raises(r"PointStamped.point .*NaN or inf.*first at index 2"):
        ma.point_stamped_array(msg)
    with raises(r"point must have shape \(N, 3\), got \(1, 2\)"):
        ma.point_to_point_stamped(np.zeros(2), "world", types)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_pose_goal_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    for rotation in [random_rotation(rng) for _ in range(5)] + [
        np.diag([1.0, -1.0, -1.0]),
        np.diag([-1.0, -1.0, 1.0]),
    ]:
        goal = PositionGoal(position=rng.uniform(-1, 1, 3), frame="tool0", orientation=rotation)
        msg = ma.position_goal_to_pose_stamped(goal, "world", types)
        for copy in wire_copies(msg):
            back = ma.pose_goal(copy, use_orientation=True, frame="tool0", expected_frame="world")
            np.testing.assert_allclose(back.orientation, rotation, atol=1e-12)
            np.testing.assert_array_equal(back.position, goal.position)
            assert back.frame == "tool0"
    # the quaternion is normalized; without use_orientation it is not read
    msg.pose.orientation.x, msg.pose.orientation.y, msg.pose.orientation.z, msg.pose.orientation.w = (
        0.0,
        0.0,
        0.0,
        2.0,
    )
    np.testing.assert_allclose(ma.pose_goal(msg, use_orientation=True).orientation, np.eye(3))
    msg.pose.orientation.w = 0.0
    assert ma.pose_goal(msg, use_orientation=False).orientation is None
    with raises(r"PoseStamped.pose.orientation has zero norm \(x, y, z, w\) = \(0.0, 0.0, 0.0, 0.0\)"):
        ma.pose_goal(msg, use_orientation=True)
    msg.pose.orientation.w = float("nan")
    with raises(r"PoseStamped.pose.orientation .*NaN or inf"):
        ma.pose_goal(msg, use_orientation=True)
    msg.pose.position.x = float("nan")
    with raises(r"PoseStamped.pose.position .*NaN or inf.*first at index 0"):
        ma.pose_goal(msg, use_orientation=False)
    with raises(r"PoseStamped.header.frame_id is 'world', expected 'base'"):
        ma.pose_goal(msg, use_orientation=False, expected_frame="base")


def test_quaternion_matrix_helpers(rng: np.random.Generator) -> None:
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        back = ma.matrix_to_quaternion(ma.quaternion_to_matrix(q))
        np.testing.assert_allclose(back, q * np.sign(q[3]), atol=1e-12)
    with raises(r"quaternion has zero norm"):
        ma.quaternion_to_matrix(np.zeros(4))


# -- MarkerArray -------------------------------------------------------------------------------


def assert_same_obstacles(got: tuple[Any, ...], want: list[Any]) -> None:
    assert len(got) == len(want)
    for a, b in zip(got, want):
        assert type(a) is type(b)
        np.testing.assert_allclose(a.center, b.center, atol=1e-12)
        assert a.radius == pytest.approx(b.radius, abs=1e-12)
        if isinstance(b, Cylinder):
            np.testing.assert_allclose(a.axis, b.axis, atol=1e-12)
            assert a.half_length == pytest.approx(b.half_length, abs=1e-12)


def test_marker_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    obstacles = [
        Sphere(center=[0.5, 0.1, 0.4], radius=0.08),
        Cylinder(center=[0.3, -0.2, 0.2], axis=[0, 0, 1], radius=0.05, half_length=0.2),
        Cylinder(center=[0.1, 0.2, 0.3], axis=[0, 0, -1], radius=0.04, half_length=0.1),
        Cylinder(center=[0.0, 0.0, 0.5], axis=rng.normal(size=3), radius=0.03, half_length=0.3),
        Sphere(center=[-0.5, 0.0, 1.0], radius=0.2),
    ]
    msg = ma.obstacles_to_marker_array(obstacles, "world", types, stamp=2.0)
    assert msg.markers[0].action == 3 and [m.type for m in msg.markers[1:]] == [2, 3, 3, 3, 2]
    for copy in wire_copies(msg):
        assert_same_obstacles(ma.marker_array_obstacles(copy, expected_frame="world"), obstacles)
    assert ma.marker_array_obstacles(ma.obstacles_to_marker_array([], "world", types)) == ()


def test_marker_semantics(types: ma.MessageTypes) -> None:
    a = Sphere(center=[1.0, 0.0, 0.0], radius=0.1)
    b = Sphere(center=[2.0, 0.0, 0.0], radius=0.1)
    c = Sphere(center=[3.0, 0.0, 0.0], radius=0.1)
    first = ma.obstacles_to_marker_array([a, b], "world", types, namespace="old").markers
    second = ma.obstacles_to_marker_array([c], "world", types, namespace="new", clear_previous=False).markers
    # DELETEALL of namespace 'old' (first[0]) only clears 'old'; an empty-ns DELETEALL clears everything
    array = types.MarkerArray(markers=first[1:] + second + [first[0]])
    assert_same_obstacles(ma.marker_array_obstacles(array), [c])
    clear_all = ma.obstacles_to_marker_array([], "world", types, namespace="").markers
    array = types.MarkerArray(markers=first[1:] + second + clear_all + second)
    assert_same_obstacles(ma.marker_array_obstacles(array), [c])
    # DELETE removes the earlier (ns, id); a re-ADD replaces it
    delete = ma.obstacles_to_marker_array([a], "world", types, namespace="old", clear_previous=False).markers[
        0
    ]
    delete.action = 2
    array = types.MarkerArray(markers=first[1:] + [delete])
    assert_same_obstacles(ma.marker_array_obstacles(array), [b])
    readd = ma.obstacles_to_marker_array([c], "world", types, namespace="old", clear_previous=False).markers[
        0
    ]
    array = types.MarkerArray(markers=first[1:] + [readd])
    assert_same_obstacles(ma.marker_array_obstacles(array), [b, c])


def one_marker(types: ma.MessageTypes, obstacle: Any) -> Any:
    return ma.obstacles_to_marker_array([obstacle], "world", types, clear_previous=False).markers[0]


def test_marker_cylinder_reading(types: ma.MessageTypes) -> None:
    marker = one_marker(types, Cylinder(center=[0, 0, 0], axis=[0, 0, 1], radius=0.1, half_length=0.5))
    s = np.sqrt(0.5)
    marker.pose.orientation.x, marker.pose.orientation.w = s, s  # +90° about x: z -> -y
    marker.scale.x, marker.scale.y, marker.scale.z = 0.1, 0.3, 0.8  # elliptic section: bounding radius
    (cyl,) = ma.marker_array_obstacles(types.MarkerArray(markers=[marker]))
    np.testing.assert_allclose(cyl.axis, [0, -1, 0], atol=1e-12)
    assert (cyl.radius, cyl.half_length) == pytest.approx((0.15, 0.4))


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            {"type": 1},
            r"markers\[0\] \(ns 'obstacles', id 0\) has unsupported type 1 \(CUBE\); "
            r"only SPHERE \(2\) and CYLINDER \(3\)",
        ),
        ({"type": 7}, r"unsupported type 7 \(SPHERE_LIST\)"),
        ({"action": 1}, r"has unknown action 1; expected ADD 0, DELETE 2, DELETEALL 3"),
        ({"scale.x": -0.2}, r"scale must be > 0 on every axis, got \(x, y, z\) = \(-0.2, 0.2, 0.2\)"),
        ({"scale.z": 0.0}, r"scale must be > 0 on every axis"),
        ({"scale.y": 0.3}, r"is an ellipsoid, scale \(x, y, z\) = \(0.2, 0.3, 0.2\)"),
        ({"scale.y": float("nan")}, r"markers\[0\].scale .*NaN or inf"),
        ({"pose.position.z": float("inf")}, r"markers\[0\].pose.position .*NaN or inf"),
        ({"header.frame_id": "map"}, r"header.frame_id is 'map', but expected_frame is 'world'"),
    ],
)
def test_sphere_marker_errors(types: ma.MessageTypes, edit: dict[str, Any], match: str) -> None:
    marker = one_marker(types, Sphere(center=[0, 0, 0], radius=0.1))
    for path, value in edit.items():
        *parents, leaf = path.split(".")
        target = marker
        for part in parents:
            target = getattr(target, part)
        setattr(target, leaf, value)
    with raises(match):
        ma.marker_array_obstacles(types.MarkerArray(markers=[marker]), expected_frame="world")


def test_cylinder_and_array_marker_errors(types: ma.MessageTypes) -> None:
    cyl = one_marker(types, Cylinder(center=[0, 0, 0], axis=[0, 0, 1], radius=0.1, half_length=0.5))
    cyl.pose.orientation.w = 0.0
    with raises(r"markers\[0\].pose.orientation has zero norm"):
        ma.marker_array_obstacles(types.MarkerArray(markers=[cyl]))
    a = one_marker(types, Sphere(center=[0, 0, 0], radius=0.1))
    b = one_marker(types, Sphere(center=[1, 0, 0], radius=0.1))
    b.header.frame_id, b.id = "map", 1
    with raises(
        r"markers\[1\] \(ns 'obstacles', id 1\) header.frame_id is 'map', but markers\[0\] is 'world'"
    ):
        ma.marker_array_obstacles(types.MarkerArray(markers=[a, b]))
    with raises(r"MarkerArray.markers has 10001 entries, more than the cap of 10000"):
        ma.marker_array_obstacles(SimpleNamespace(markers=[None] * 10_001))
    with raises(r"obstacles\[1\] must be a Sphere or Cylinder, got str"):
        ma.obstacles_to_marker_array([Sphere(center=[0, 0, 0], radius=1.0), "box"], "world", types)
    with raises(r"color must be 4 values \(r, g, b, a\) in \[0, 1\]"):
        ma.obstacles_to_marker_array([], "world", types, color=(1.0, 0.0, 0.0, 2.0))


# -- MarkerArray: the grasp object -------------------------------------------------------------

GRASP_HEIGHTS = [0.0, 0.04, 0.11, 0.19, 0.24]
GRASP_RADII = [0.041, 0.0455, 0.0302, 0.0218, 0.0265]


def make_grasp_object(axis: Any = (0.2, -0.3, 0.9), **changes: Any) -> GraspObject:
    """A bottle-like object with a tilted axis (normalized by GraspObject) and an uneven profile."""
    fields: dict[str, Any] = dict(
        base=[0.61, -0.13, 0.047],
        axis=axis,
        height=0.24,
        profile_heights=GRASP_HEIGHTS,
        profile_radii=GRASP_RADII,
        center_of_mass_height=0.093,
    )
    fields.update(changes)
    return GraspObject(**fields)


def assert_same_grasp_object(got: Any, want: GraspObject) -> None:
    assert isinstance(got, GraspObject)
    np.testing.assert_allclose(got.base, want.base, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.axis, want.axis, rtol=0, atol=1e-12)
    assert got.height == pytest.approx(want.height, abs=1e-12)
    assert got.center_of_mass_height == pytest.approx(want.center_of_mass_height, abs=1e-12)
    assert got.profile_heights.shape == want.profile_heights.shape
    np.testing.assert_allclose(got.profile_heights, want.profile_heights, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.profile_radii, want.profile_radii, rtol=0, atol=1e-12)


SCENE_OBSTACLES = [
    Sphere(center=[0.45, 0.2, 0.35], radius=0.07),
    Cylinder(center=[0.3, -0.25, 0.2], axis=[0.1, 0.7, 0.7], radius=0.035, half_length=0.18),
]


@pytest.mark.parametrize(
    "axis", [(0.2, -0.3, 0.9), (-0.8, 0.5, -0.3), (0.0, 0.0, 1.0), (0.0, 0.0, -1.0), (0.0, 1.0, 0.0)]
)
def test_scene_round_trip(types: ma.MessageTypes, axis: tuple[float, float, float]) -> None:
    grasp = make_grasp_object(axis=axis)
    msg = ma.scene_to_marker_array(SCENE_OBSTACLES, "world", types, grasp_object=grasp, stamp=3.5)
    assert [(m.ns, m.action) for m in msg.markers] == [
        ("obstacles", DELETEALL),
        ("obstacles", ADD),
        ("obstacles", ADD),
        (ma.GRASP_OBJECT_NS, DELETEALL),
        (ma.GRASP_OBJECT_NS, ADD),
    ]
    assert ma.GRASP_OBJECT_NS == "grasp_object"
    marker = msg.markers[-1]
    assert (marker.type, marker.id, marker.header.frame_id) == (LINE_STRIP, 0, "world")
    assert ma.time_to_seconds(marker.header.stamp) == pytest.approx(3.5)
    assert marker.text == "height=0.24;center_of_mass_height=0.093"
    position = marker.pose.position
    np.testing.assert_allclose([position.x, position.y, position.z], grasp.base, rtol=0, atol=0)
    o = marker.pose.orientation
    np.testing.assert_allclose(
        ma.quaternion_to_matrix(np.array([o.x, o.y, o.z, o.w]))[:, 2], grasp.axis, atol=1e-12
    )
    np.testing.assert_allclose(
        [[p.x, p.y, p.z] for p in marker.points],
        np.c_[GRASP_RADII, np.zeros(5), GRASP_HEIGHTS],
        rtol=0,
        atol=0,
    )
    for copy in wire_copies(msg):
        scene = ma.marker_array_scene(copy, expected_frame="world")
        assert isinstance(scene, ma.SceneContents)
        assert_same_obstacles(scene.obstacles, SCENE_OBSTACLES)
        assert_same_grasp_object(scene.grasp_object, grasp)


def test_scene_grasp_object_reading(types: ma.MessageTypes) -> None:
    # radius = √(x² + y²) in the marker frame; the quaternion is normalized on reading
    marker = ma.grasp_object_marker(make_grasp_object(axis=(0, 0, 1)), "world", types, ident=4)
    marker.points[2].x, marker.points[2].y = -0.03, 0.04
    s = np.sqrt(0.5)
    o = marker.pose.orientation
    o.x, o.y, o.z, o.w = 3 * s, 0.0, 0.0, 3 * s  # +90° about x (scaled by 3): z -> -y
    got = ma.marker_array_scene(types.MarkerArray(markers=[marker])).grasp_object
    np.testing.assert_allclose(got.axis, [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(got.profile_radii, [0.041, 0.0455, 0.05, 0.0218, 0.0265], rtol=0, atol=1e-12)
    # whitespace and empty items in the text are tolerated
    marker.text = " center_of_mass_height = 0.1 ; ;height=0.3;"
    got = ma.marker_array_scene(types.MarkerArray(markers=[marker])).grasp_object
    assert (got.height, got.center_of_mass_height) == (0.3, 0.1)


def test_scene_obstacles_and_clearing(types: ma.MessageTypes) -> None:
    grasp = make_grasp_object()
    with_grasp = ma.scene_to_marker_array(SCENE_OBSTACLES, "world", types, grasp_object=grasp)
    assert_same_obstacles(ma.marker_array_obstacles(with_grasp, expected_frame="world"), SCENE_OBSTACLES)
    other = Sphere(center=[-0.2, 0.4, 0.9], radius=0.11)
    without = ma.scene_to_marker_array([other], "world", types)
    assert [m.ns for m in without.markers] == ["obstacles", "obstacles", ma.GRASP_OBJECT_NS]
    # processed in order, the later array replaces both the obstacles and the grasp object
    later = ma.marker_array_scene(types.MarkerArray(markers=with_grasp.markers + without.markers))
    assert_same_obstacles(later.obstacles, [other])
    assert later.grasp_object is None
    earlier = ma.marker_array_scene(types.MarkerArray(markers=without.markers + with_grasp.markers))
    assert_same_obstacles(earlier.obstacles, SCENE_OBSTACLES)
    assert_same_grasp_object(earlier.grasp_object, grasp)
    # obstacles_to_marker_array only clears its own namespace: the grasp object survives
    obstacles_only = ma.obstacles_to_marker_array([other], "world", types).markers
    kept = ma.marker_array_scene(types.MarkerArray(markers=with_grasp.markers + obstacles_only))
    assert_same_obstacles(kept.obstacles, [other])
    assert_same_grasp_object(kept.grasp_object, grasp)
    empty = ma.marker_array_scene(ma.scene_to_marker_array([], "world", types))
    assert empty == ma.SceneContents(obstacles=(), grasp_object=None)


def test_scene_grasp_object_delete_and_replace(types: ma.MessageTypes) -> None:
    first = make_grasp_object()
    second = make_grasp_object(axis=(0, 0, 1), base=[0.1, 0.2, 0.0], height=0.3, center_of_mass_height=0.2)
    m0 = ma.grasp_object_marker(first, "world", types)
    sphere = one_marker(types, Sphere(center=[1.0, 0.0, 0.0], radius=0.1))

    def scene(*markers: Any) -> ma.SceneContents:
        return ma.marker_array_scene(types.MarkerArray(markers=list(markers)), expected_frame="world")

    def edited(marker: Any, **fields: Any) -> Any:
        out = ma.grasp_object_marker(first, "world", types, ident=marker.id)
        for name, value in fields.items():
            setattr(out, name, value)
        return out

    nothing = scene(sphere, edited(m0, action=DELETE))  # a DELETE of a marker never added is fine
    assert nothing.grasp_object is None and len(nothing.obstacles) == 1
    assert scene(m0, edited(m0, action=DELETE)) == ma.SceneContents(obstacles=(), grasp_object=None)
    assert_same_grasp_object(scene(m0, edited(m0, action=DELETE, id=1)).grasp_object, first)  # other id: kept
    gone = scene(m0, sphere, edited(m0, action=DELETEALL, id=9))  # DELETEALL of the grasp namespace
    assert gone.grasp_object is None
    assert_same_obstacles(gone.obstacles, [Sphere(center=[1.0, 0.0, 0.0], radius=0.1)])
    all_clear = ma.obstacles_to_marker_array([], "world", types, namespace="").markers  # empty ns: everything
    assert scene(m0, sphere, *all_clear) == ma.SceneContents(obstacles=(), grasp_object=None)
    # two live grasp objects raise; a DELETE of one of them or a re-ADD with the same id is fine
    m1 = ma.grasp_object_marker(second, "world", types, ident=1)
    with raises(r"the scene has 2 grasp objects \(ids \[0, 1\]\); one at most"):
        scene(m0, m1)
    with raises(r"2 grasp objects"):
        ma.marker_array_obstacles(types.MarkerArray(markers=[sphere, m0, m1]))
    assert_same_grasp_object(scene(m0, m1, edited(m0, action=DELETE)).grasp_object, second)
    replaced = scene(m0, sphere, ma.grasp_object_marker(second, "world", types, ident=0))
    assert_same_grasp_object(replaced.grasp_object, second)
    assert len(replaced.obstacles) == 1


def _set_point(index: int, axis: str, value: float):
    return lambda m: setattr(m.points[index], axis, value)


def _swap_heights(m: Any) -> None:
    m.points[1].z, m.points[2].z = m.points[2].z, m.points[1].z


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (
            lambda m: setattr(m, "type", SPHERE),
            r"markers\[0\] \(ns 'grasp_object', id 0\) has type 2 \(SPHERE\); "
            r"a grasp object is a LINE_STRIP \(4\)",
        ),
        (lambda m: setattr(m, "type", 5), r"has type 5 \(LINE_LIST\); a grasp object is a LINE_STRIP"),
        (lambda m: setattr(m, "points", m.points[:3]), r"markers\[0\].points needs ≥ 4 entries, got 3"),
        (lambda m: setattr(m, "points", []), r"markers\[0\].points needs ≥ 4 entries, got 0"),
        (
            _swap_heights,
            r"\(ns 'grasp_object', id 0\) is not a valid grasp object: "
            r".*profile_heights must increase strictly",
        ),
        (_set_point(2, "z", 0.04), r"profile_heights must increase strictly"),  # repeated height
        (_set_point(0, "z", -0.01), r"profile_heights must increase strictly within \[0, height\]"),
        (_set_point(2, "x", 0.0), r"is not a valid grasp object: GraspObject.profile_radii must be > 0"),
        (_set_point(1, "z", float("nan")), r"markers\[0\].points\[1\] \(shape \(3,\)\) contains NaN or inf"),
        (_set_point(3, "y", float("inf")), r"markers\[0\].points\[3\] .*NaN or inf"),
        (
            lambda m: setattr(m, "text", "height=0.24"),
            r"markers\[0\].text lacks center_of_mass_height \(e.g. 'height=0.25;center_of_mass_height=0.1'\)",
        ),
        (lambda m: setattr(m, "text", ""), r"text lacks height, center_of_mass_height"),
        (
            lambda m: setattr(m, "text", "height=0.24;center_of_mass_height=0.09;mass=0.3"),
            r"text item 'mass=0.3' is not one of height=<m>, center_of_mass_height=<m>",
        ),
        (
            lambda m: setattr(m, "text", "height 0.24;center_of_mass_height=0.09"),
            r"text item 'height 0.24' is not one of",
        ),
        (
            lambda m: setattr(m, "text", "height=tall;center_of_mass_height=0.09"),
            r"text height must be a number in metres, got 'tall'",
        ),
        (
            lambda m: setattr(m, "text", "height=0.24;center_of_mass_height=nan"),
            r"text center_of_mass_height must be finite, got 'nan'",
        ),
        (
            lambda m: setattr(m, "text", "height=0.24;height=0.25;center_of_mass_height=0.1"),
            r"text gives height twice",
        ),
        (
            lambda m: setattr(m, "text", "height=0.24;center_of_mass_height=0.3"),
            r"is not a valid grasp object: "
            r"GraspObject.center_of_mass_height must lie in \[0, height\], got 0.3",
        ),
        (
            lambda m: setattr(m, "text", "height=0.2;center_of_mass_height=0.1"),  # profile reaches 0.24 m
            r"profile_heights must increase strictly within \[0, height\]",
        ),
        (
            lambda m: setattr(m, "text", "height=0;center_of_mass_height=0"),
            r"GraspObject.height must be finite and > 0, got 0.0",
        ),
        (lambda m: setattr(m.pose.orientation, "w", 0.0), r"markers\[0\].pose.orientation has zero norm"),
        (
            lambda m: setattr(m.header, "frame_id", "map"),
            r"header.frame_id is 'map', but expected_frame is 'world'",
        ),
        (lambda m: setattr(m, "action", 1), r"has unknown action 1"),
    ],
)
def test_grasp_object_marker_errors(types: ma.MessageTypes, edit: Any, match: str) -> None:
    marker = ma.grasp_object_marker(make_grasp_object(axis=(0, 0, 1)), "world", types)
    ma.marker_array_scene(
        types.MarkerArray(markers=[marker]), expected_frame="world"
    )  # valid before the edit
    edit(marker)
    array = types.MarkerArray(markers=[marker])
    with raises(match):
        ma.marker_array_scene(array, expected_frame="world")
    with raises(match):  # marker_array_obstacles checks the grasp object too
        ma.marker_array_obstacles(array, expected_frame="world")


def test_grasp_object_builder_errors(types: ma.MessageTypes) -> None:
    with raises(r"grasp_object must be a GraspObject, got str"):
        ma.grasp_object_marker("cup", "world", types)
    with raises(r"grasp_object must be a GraspObject, got Sphere"):
        ma.scene_to_marker_array([], "world", types, grasp_object=Sphere(center=[0, 0, 0], radius=0.1))
    with raises(r"color must be 4 values"):
        ma.grasp_object_marker(make_grasp_object(), "world", types, color=(0.0, 0.0, 0.0))
    with raises(r"frame_id must be a string, got int"):
        ma.grasp_object_marker(make_grasp_object(), 0, types)


# -- θ as Float64MultiArray --------------------------------------------------------------------

THETA_NAMES = ("joint_velocity/a1", "joint_velocity/a2", "task_velocity", "goal_orientation")


def test_theta_round_trip_and_reorder(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    theta = rng.uniform(0, 10, len(THETA_NAMES))
    msg = ma.theta_to_multiarray(theta, THETA_NAMES, types)
    dim = msg.layout.dim[0]
    assert (dim.label, dim.size, dim.stride) == (",".join(THETA_NAMES), 4, 4)
    order = [2, 0, 3, 1]
    shuffled = ma.theta_to_multiarray(theta[order], [THETA_NAMES[i] for i in order], types)
    for copy in wire_copies(msg) + wire_copies(shuffled):
        np.testing.assert_array_equal(ma.multiarray_theta(copy, THETA_NAMES), theta)


def fake_multiarray(label: str = "a,b", data: list[float] | None = None, **layout: Any) -> SimpleNamespace:
    data = [1.0, 2.0] if data is None else data
    dims = layout.pop("dims", None)
    if dims is None:
        dims = [
            SimpleNamespace(
                label=label, size=layout.pop("size", len(data)), stride=layout.pop("stride", len(data))
            )
        ]
    return SimpleNamespace(
        layout=SimpleNamespace(dim=dims, data_offset=layout.pop("data_offset", 0)), data=data
    )


@pytest.mark.parametrize(
    ("msg", "match"),
    [
        (fake_multiarray("a,c"), r"another parameter set: missing \['b'\], unknown \['c'\]"),
        (fake_multiarray("a,b,c", [1.0, 2.0, 3.0]), r"missing \[\], unknown \['c'\]"),
        (fake_multiarray("a,a"), r"label has duplicate names \['a'\]"),
        (fake_multiarray("", []), r"label must list the parameter names"),
        (
            fake_multiarray("a,b", [1.0]),
            r"data has shape \(1,\), dim\[0\] size 1, stride 1, and the label names 2",
        ),
        (fake_multiarray("a,b", size=3), r"dim\[0\] size 3, stride 2"),
        (fake_multiarray("a,b", [1.0, float("nan")]), r"Float64MultiArray.data .*NaN or inf.*\['b'\]"),
        (fake_multiarray(dims=[]), r"must hold θ and at most a duration model, got 0 dimensions"),
        (fake_multiarray(data_offset=1), r"data_offset must be 0, got 1"),
        (
            fake_multiarray(data=[0.0] * 4097, label=",".join(f"p{i}" for i in range(4097))),
            r"more than the cap of 4096",
        ),
    ],
)
def test_multiarray_theta_errors(msg: Any, match: str) -> None:
    with raises(match):
        ma.multiarray_theta(msg, ("a", "b"))


def test_theta_carries_its_duration_model(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    theta = rng.uniform(0, 10, len(THETA_NAMES))
    timing = DurationModel(intercept=0.6 + 1e-13, slope=2.5, low=0.4, high=6.0, demos=12, spread=0.01)
    msg = ma.theta_to_multiarray(theta, THETA_NAMES, types, timing=timing)
    assert [(d.label, d.size) for d in msg.layout.dim][1] == (
        "duration_model:intercept,slope,low,high,demos,spread",
        6,
    )
    for copy in wire_copies(msg):
        got_theta, got_timing = ma.theta_message(copy, THETA_NAMES)
        np.testing.assert_array_equal(got_theta, theta)
        assert got_timing == timing  # bit for bit: the planner times live goals as the tuner scored
    plain = ma.theta_to_multiarray(theta, THETA_NAMES, types)
    assert ma.multiarray_timing(plain) is None


@pytest.mark.parametrize(
    ("label", "values", "size", "match"),
    [
        ("timing:intercept,slope", [1.0, 2.0], 2, r"dim\[1\].label must be 'duration_model:<fields>'"),
        ("duration_model:intercept,slope", [1.0], 2, r"2 fields, size 2, and 1 values after θ"),
        (
            "duration_model:intercept,slope,low,high,demos",
            [1.0, -2.0, 0.5, 4.0, 3.0],
            5,
            r"slope must be >= 0",
        ),
        ("duration_model:intercept,slope,low,high,demos", [1.0, 2.0, 5.0, 4.0, 3.0], 5, r"low <= high"),
        ("duration_model:intercept,slope,low,high,demos", [1.0, math.nan, 0.5, 4.0, 3.0], 5, r"NaN or inf"),
    ],
)
def test_bad_duration_model_is_refused(label: str, values: list[float], size: int, match: str) -> None:
    timing = SimpleNamespace(label=label, size=size, stride=size)
    msg = fake_multiarray(
        data=[1.0, 2.0, *values], dims=[SimpleNamespace(label="a,b", size=2, stride=2), timing]
    )
    if "after θ" not in match:  # θ itself stays readable
        np.testing.assert_array_equal(ma.multiarray_theta(msg, ("a", "b")), [1.0, 2.0])
    with raises(match):
        ma.multiarray_timing(msg)


def test_theta_builder_errors(types: ma.MessageTypes) -> None:
    with raises(r"names must not contain commas or surrounding spaces: \['a,b'\]"):
        ma.theta_to_multiarray(np.zeros(1), ["a,b"], types)
    with raises(r"theta has shape \(3,\) but there are 2 names"):
        ma.theta_to_multiarray(np.zeros(3), ["a", "b"], types)
    with raises(r"theta .*NaN or inf.*\['b'\]"):
        ma.theta_to_multiarray(np.array([1.0, np.inf]), ["a", "b"], types)
    with raises(r"names is empty"):
        ma.theta_to_multiarray(np.zeros(0), [], types)


# -- DiagnosticArray ---------------------------------------------------------------------------


def test_diagnostics_round_trip(types: ma.MessageTypes) -> None:
    values = {
        "generation": 12,
        "best_loss": 0.123456789012,
        "sigma": np.float64(0.5),
        "failed": float("nan"),
        "ok": True,
    }
    msg = ma.diagnostics(
        "dlmioc/tuner", values, types, level=1, message="slow", hardware_id="cpu0", stamp=9.5
    )
    for copy in wire_copies(msg):
        reading = ma.diagnostic_status(copy, "dlmioc/tuner")
        assert (reading.level, reading.message, reading.hardware_id) == (1, "slow", "cpu0")
        assert reading.values == {
            "generation": "12",
            "best_loss": "0.123456789012",
            "sigma": "0.5",
            "failed": "nan",
            "ok": "True",
        }
        assert float(reading.values["best_loss"]) == values["best_loss"]
    for level in (0, 2, 3):
        copies = wire_copies(ma.diagnostics("x", {}, types, level=level))
        assert [ma.diagnostic_status(c, "x").level for c in copies] == [level] * 3


def test_diagnostics_errors(types: ma.MessageTypes) -> None:
    with raises(r"diagnostics level must be one of .*got 4"):
        ma.diagnostics("x", {}, types, level=4)
    with raises(r"diagnostics level must be one of .*got True"):
        ma.diagnostics("x", {}, types, level=True)
    with raises(r"diagnostics name must be a non-empty string"):
        ma.diagnostics("", {}, types)
    with raises(r"value keys must be non-empty strings, got \[3\]"):
        ma.diagnostics("x", {3: "a"}, types)  # type: ignore[dict-item]
    with raises(r"diagnostics values has 1025 entries, more than the cap of 1024"):
        ma.diagnostics("x", {f"k{i}": i for i in range(1025)}, types)
    msg = ma.diagnostics("x", {"a": 1}, types)
    with raises(r"DiagnosticArray has no status named 'y'; it has \['x'\]"):
        ma.diagnostic_status(msg, "y")
    msg.status[0].values.append(types.KeyValue(key="a", value="2"))
    with raises(r"values has duplicate key 'a'"):
        ma.diagnostic_status(msg, "x")
