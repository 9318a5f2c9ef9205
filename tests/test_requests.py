"""msg_adapters.requests: plan requests and results round-trip (rclpy and rosbags), bad input raises.

No ROS graph: messages are built by either library, serialized to CDR and read back by both.
"""

from __future__ import annotations

import copy
import importlib
import math
from types import SimpleNamespace
from typing import Any, Callable

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

import msg_adapters as ma
from dlmioc_ros.learning.evaluators import FailedPlan, PlanJob, PlanResultLike
from dlmioc_ros.planning import CostWeights
from dlmioc_ros.planning.scene import Cylinder, GraspObject, JointGoal, PlanningContext, PositionGoal, Sphere
from msg_adapters import AdapterError

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
JOINTS = ("a1", "a2", "a3", "a4")
THETA = ("joint_velocity/a1", "task_velocity", "posture")
KEY = "tuner_1_ab/3/17"


@pytest.fixture(scope="module")
def all_types() -> dict[str, ma.MessageTypes]:
    return {"rclpy": ma.rclpy_types(), "rosbags": ma.rosbags_types(TYPESTORE)}


@pytest.fixture(params=("rclpy", "rosbags"))
def types(request: pytest.FixtureRequest, all_types: dict[str, ma.MessageTypes]) -> ma.MessageTypes:
    return all_types[request.param]


def wire_copies(msg: Any) -> list[Any]:
    """``msg`` and its CDR round trips read by rosbags and by rclpy."""
    from rclpy.serialization import deserialize_message, serialize_message

    if hasattr(type(msg), "__msgtype__"):
        typename = msg.__msgtype__
        raw = bytes(TYPESTORE.serialize_cdr(msg, typename))
    else:
        typename = f"{type(msg).__module__.split('.')[0]}/msg/{type(msg).__name__}"
        raw = serialize_message(msg)
    package, _, name = typename.split("/")
    rclpy_cls = getattr(importlib.import_module(f"{package}.msg"), name)
    msgdef = TYPESTORE.get_msgdef(typename)
    # rclpy may append a few padding bytes that rosbags' deserialize_cdr rejects (see test_msg_adapters).
    from_rosbags, end = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, TYPESTORE)
    assert end <= len(raw) - 4
    return [msg, from_rosbags, deserialize_message(raw, rclpy_cls)]


def raises(match: str):
    return pytest.raises(AdapterError, match=match)


def weights() -> CostWeights:
    return CostWeights(joint_velocity=np.ones(len(JOINTS)), joint_acceleration=np.ones(len(JOINTS)))


def grasp() -> GraspObject:
    return GraspObject(
        base=[0.5, 0.1, 0.0], axis=[0.0, 0.1, 1.0], height=0.25,
        profile_heights=np.linspace(0.0, 0.25, 6), profile_radii=np.linspace(0.04, 0.03, 6), center_of_mass_height=0.1,
    )


def contexts(rng: np.random.Generator) -> dict[str, PlanningContext]:
    q = rng.uniform(-1, 1, len(JOINTS))
    sphere = Sphere(center=rng.normal(size=3), radius=0.07)
    cylinder = Cylinder(center=rng.normal(size=3), axis=rng.normal(size=3), radius=0.05, half_length=0.3)
    rotation = ma.quaternion_to_matrix(rng.normal(size=4))
    return {
        "position": PlanningContext(q_start=q, goal=PositionGoal(position=rng.normal(size=3))),
        "pose_in_frame": PlanningContext(
            q_start=q, goal=PositionGoal(position=rng.normal(size=3), frame="tool0", orientation=rotation),
            obstacles=(sphere, cylinder, sphere),
        ),
        "joints": PlanningContext(q_start=q, goal=JointGoal(positions=rng.uniform(-1, 1, len(JOINTS))), obstacles=(cylinder,)),
        "grasp_only": PlanningContext(q_start=q, goal=None, grasp_object=grasp(), obstacles=(sphere,)),
        "grasp_and_goal": PlanningContext(q_start=q, goal=PositionGoal(position=[0.4, 0.0, 0.3]), grasp_object=grasp()),
    }


def job(context: PlanningContext, rng: np.random.Generator, demo: str = "1700000000.000000001:bag_a") -> PlanJob:
    return PlanJob(demo, 4, context, rng.uniform(0, 10, len(THETA)), weights())


def assert_same_context(got: PlanningContext, want: PlanningContext) -> None:
    np.testing.assert_array_equal(got.q_start, want.q_start)
    assert type(got.goal) is type(want.goal)
    if isinstance(want.goal, PositionGoal):
        np.testing.assert_array_equal(got.goal.position, want.goal.position)
        assert got.goal.frame == want.goal.frame
        if want.goal.orientation is None:
            assert got.goal.orientation is None
        else:
            np.testing.assert_allclose(got.goal.orientation, want.goal.orientation, atol=1e-12)
    elif isinstance(want.goal, JointGoal):
        np.testing.assert_array_equal(got.goal.positions, want.goal.positions)
    assert len(got.obstacles) == len(want.obstacles)
    for a, b in zip(got.obstacles, want.obstacles):
        assert type(a) is type(b)
        np.testing.assert_array_equal(a.center, b.center)
        assert a.radius == b.radius
        if isinstance(b, Cylinder):
            np.testing.assert_allclose(a.axis, b.axis, atol=1e-15)
            assert a.half_length == b.half_length
    if want.grasp_object is None:
        assert got.grasp_object is None
    else:
        for name in ("base", "axis", "profile_heights", "profile_radii"):
            np.testing.assert_allclose(getattr(got.grasp_object, name), getattr(want.grasp_object, name), atol=1e-15)
        assert got.grasp_object.height == want.grasp_object.height
        assert got.grasp_object.center_of_mass_height == want.grasp_object.center_of_mass_height


# -- requests: round trips ---------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["position", "pose_in_frame", "joints", "grasp_only", "grasp_and_goal"])
def test_request_round_trip(types: ma.MessageTypes, rng: np.random.Generator, kind: str) -> None:
    context = contexts(rng)[kind]
    plan_job = job(context, rng)
    msg = ma.encode_plan_request(plan_job, KEY, THETA, JOINTS, types)
    for wire in wire_copies(msg):
        key, demo, theta, got = ma.decode_plan_request(wire, THETA, JOINTS)
        assert (key, demo) == (KEY, plan_job.demo_key)
        np.testing.assert_array_equal(theta, plan_job.theta)
        assert_same_context(got, context)
        assert ma.peek_request_key(wire) == KEY


def test_request_reorders_theta_and_joints_by_name(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    context = contexts(rng)["joints"]
    plan_job = job(context, rng)
    msg = ma.encode_plan_request(plan_job, KEY, THETA, JOINTS, types)
    theta_order, joint_order = (2, 0, 1), (3, 1, 0, 2)
    _, _, theta, got = ma.decode_plan_request(
        wire_copies(msg)[2], [THETA[i] for i in theta_order], [JOINTS[i] for i in joint_order]
    )
    np.testing.assert_array_equal(theta, plan_job.theta[list(theta_order)])
    np.testing.assert_array_equal(got.q_start, context.q_start[list(joint_order)])
    np.testing.assert_array_equal(got.goal.positions, context.goal.positions[list(joint_order)])


def test_request_layout(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    msg = ma.encode_plan_request(job(contexts(rng)["pose_in_frame"], rng, demo=""), KEY, THETA, JOINTS, all_types["rclpy"])
    labels = [(d.label, d.size, d.stride) for d in msg.layout.dim]
    assert labels == [
        (f"request:{KEY}", 0, 0), ("demo:", 0, 0), (f"theta:{','.join(THETA)}", 3, 3), (f"q_start:{','.join(JOINTS)}", 4, 4),
        ("goal_position:tool0", 3, 3), ("goal_orientation", 4, 4), ("sphere", 4, 4), ("cylinder", 8, 8), ("sphere", 4, 4),
    ]
    assert len(msg.data) == 3 + 4 + 3 + 4 + 4 + 8 + 4
    assert ma.decode_plan_request(msg, THETA, JOINTS)[1] == ""


# -- requests: malformed input -----------------------------------------------------------------


def editable(msg: Any) -> SimpleNamespace:
    """A plain, mutable copy of a Float64MultiArray request."""
    dims = [SimpleNamespace(label=d.label, size=d.size, stride=d.stride) for d in msg.layout.dim]
    return SimpleNamespace(layout=SimpleNamespace(dim=dims, data_offset=msg.layout.data_offset), data=list(msg.data))


def _dim(msg: SimpleNamespace, field: str) -> SimpleNamespace:
    return next(d for d in msg.layout.dim if d.label.split(":")[0] == field)


def _set_label(field: str, label: str) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        _dim(msg, field).label = label
    return edit


def _drop_dim(field: str) -> Callable[[SimpleNamespace], None]:
    """Remove the field's dimensions and their data."""
    def edit(msg: SimpleNamespace) -> None:
        dims, data, start = [], [], 0
        for d in msg.layout.dim:
            if d.label.split(":")[0] != field:
                dims.append(d)
                data.extend(msg.data[start:start + d.size])
            start += d.size
        msg.layout.dim, msg.data = dims, data
    return edit


def _append(label: str, values: list[float]) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        msg.layout.dim.append(SimpleNamespace(label=label, size=len(values), stride=len(values)))
        msg.data.extend(values)
    return edit


def _sphere_values(values: list[float]) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        start = 0
        for d in msg.layout.dim:
            if d.label == "sphere":
                msg.data[start:start + 4] = values
                return
            start += d.size
    return edit


def _set(path: str, value: Any) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        target = msg
        *head, last = path.split(".")
        for part in head:
            target = getattr(target, part)
        setattr(target, last, value)
    return edit


def _nan_at(index: int) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        msg.data[index] = math.nan
    return edit


def _many_dims(msg: SimpleNamespace) -> None:
    msg.layout.dim.extend(SimpleNamespace(label="sphere", size=4, stride=4) for _ in range(20_010))


def _duplicate(field: str) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        msg.layout.dim.insert(0, copy.copy(_dim(msg, field)))
    return edit


def _size(field: str, size: int, stride: int | None = None) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        dim = _dim(msg, field)
        dim.size, dim.stride = size, size if stride is None else stride
    return edit


BAD_REQUESTS = [
    ("unknown field", _append("box:", [1.0]), r"names an unknown field 'box'"),
    ("fixed size", _size("sphere", 3), r"\(sphere\) must have size 4, got 3"),
    ("stride", _size("theta", 3, stride=4), r"size 3 and stride 4 must be equal"),
    ("sizes exceed data", _size("theta", 4), r"dims need more than the 30 data values \(at dim\[8\] sphere\)"),
    ("duplicate demo", _append("demo:again", []), r"exactly one 'demo' field, got 2"),
    ("extra data", _set("data", [0.0] * 31), r"dims cover 30 values but data has 31"),
    ("missing request", _drop_dim("request"), r"exactly one 'request' field, got 0"),
    ("missing q_start", _drop_dim("q_start"), r"exactly one 'q_start' field, got 0"),
    ("duplicate request", _duplicate("request"), r"exactly one 'request' field, got 2"),
    ("theta names", _set_label("theta", "theta:joint_velocity/a1,task_velocity,orientation"), r"missing \['posture'\], unknown \['orientation'\]"),
    ("theta count", _set_label("theta", "theta:joint_velocity/a1,task_velocity"), r"has 3 values for 2 names"),
    ("joint names", _set_label("q_start", "q_start:a1,a2,a3,b4"), r"missing \['a4'\], unknown \['b4'\]"),
    ("duplicate joint", _set_label("q_start", "q_start:a1,a2,a3,a3"), r"duplicate names \['a3'\]"),
    ("empty names", _set_label("theta", "theta:"), r"must list the names after ':'"),
    ("NaN", _nan_at(5), r"\(q_start\) data .* contains NaN or inf"),
    ("data offset", _set("layout.data_offset", 2), r"data_offset must be 0, got 2"),
    ("no dims", _set("layout.dim", []), r"plan request has no dimensions"),
    ("too many dims", _many_dims, r"dimensions, more than the cap of"),
    ("too much data", _set("data", [0.0] * 200_000), r"more than the cap of"),
    ("orientation alone", _drop_dim("goal_position"), r"goal_orientation without goal_position"),
    ("two goals", _append(f"goal_joints:{','.join(JOINTS)}", [0.0] * 4), r"both goal_position and goal_joints"),
    ("meta on sphere", _set_label("sphere", "sphere:big"), r"field 'sphere' takes no meta"),
    ("negative radius", _sphere_values([0.0, 0.0, 0.0, -0.1]), r"no valid planning context: Sphere.radius must be finite and > 0"),
    ("bad key", _set_label("request", "request:a;b"), r"request key 'a;b' must not contain \[';'\]"),
    ("empty key", _set_label("request", "request:"), r"request key must not be empty"),
    ("label type", _set_label("theta", None), r"label must be a string"),  # type: ignore[arg-type]
]


@pytest.mark.parametrize(("edit", "match"), [b[1:] for b in BAD_REQUESTS], ids=[b[0] for b in BAD_REQUESTS])
def test_malformed_requests(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator, edit, match: str) -> None:
    context = contexts(rng)["pose_in_frame"]
    msg = editable(ma.encode_plan_request(job(context, rng), KEY, THETA, JOINTS, all_types["rclpy"]))
    assert len(msg.data) == 30
    ma.decode_plan_request(msg, THETA, JOINTS)  # the unedited copy is fine
    edit(msg)
    with raises(match):
        ma.decode_plan_request(msg, THETA, JOINTS)


def test_malformed_grasp_and_goals(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    types = all_types["rclpy"]
    msg = editable(ma.encode_plan_request(job(contexts(rng)["grasp_only"], rng), KEY, THETA, JOINTS, types))
    grasp_at = sum(d.size for d in msg.layout.dim[:-1])
    bad_m = copy.deepcopy(msg)
    bad_m.data[grasp_at + 8] = 5.0
    with raises(r"with M = 5 it needs 19"):
        ma.decode_plan_request(bad_m, THETA, JOINTS)
    bad_m.data[grasp_at + 8] = 2.5
    with raises(r"profile size M must be an integer"):
        ma.decode_plan_request(bad_m, THETA, JOINTS)
    no_goal = copy.deepcopy(msg)
    _drop_dim("grasp_object")(no_goal)
    with raises(r"no valid planning context: PlanningContext needs a goal or a grasp_object"):
        ma.decode_plan_request(no_goal, THETA, JOINTS)
    pose = editable(ma.encode_plan_request(job(contexts(rng)["pose_in_frame"], rng), KEY, THETA, JOINTS, types))
    pose.data[10:14] = [0.0, 0.0, 0.0, 0.0]
    with raises(r"goal_orientation has zero norm"):
        ma.decode_plan_request(pose, THETA, JOINTS)
    assert ma.peek_request_key(SimpleNamespace()) is None
    assert ma.peek_request_key(SimpleNamespace(layout=SimpleNamespace(dim=[SimpleNamespace(label="request:a=b")]))) is None


def test_request_builder_errors(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    types = all_types["rosbags"]
    plan_job = job(contexts(rng)["position"], rng)
    for key, match in ((";x", r"must not contain \[';'\]"), ("k=1", r"must not contain \['='\]"), ("", "must not be empty"),
                       ("x" * 300, "more than the cap of 256"), (3, "must be a string")):
        with raises(match):
            ma.encode_plan_request(plan_job, key, THETA, JOINTS, types)
    with raises(r"PlanJob.theta must have shape \(2,\)"):
        ma.encode_plan_request(plan_job, KEY, THETA[:2], JOINTS, types)
    with raises(r"PlanJob.context.q_start must have shape \(3,\)"):
        ma.encode_plan_request(plan_job, KEY, THETA, JOINTS[:3], types)
    with raises(r"theta_names must not contain commas"):
        ma.encode_plan_request(plan_job, KEY, ["a,b", "c", "d"], JOINTS, types)
    nan_job = PlanJob("d", 0, plan_job.context, np.array([1.0, math.nan, 2.0]), weights())
    with raises(r"PlanJob.theta .* contains NaN"):
        ma.encode_plan_request(nan_job, KEY, THETA, JOINTS, types)
    with raises(r"PlanJob.demo_key 'a;b' must not contain"):
        ma.encode_plan_request(PlanJob("a;b", 0, plan_job.context, plan_job.theta, weights()), KEY, THETA, JOINTS, types)
    assert ma.check_request_key("t/1/2") == "t/1/2"


# -- results -----------------------------------------------------------------------------------


def plan_result(rng: np.random.Generator, *, success: bool = True, status: str = "converged", message: str = "ok") -> SimpleNamespace:
    """A PlanResultLike with a (T+1, n) trajectory."""
    return SimpleNamespace(
        trajectory=rng.uniform(-1, 1, (21, len(JOINTS))), dt=0.1 / 3, success=success, status=status, message=message,
        max_violation=3.5e-5 if success else 0.25, solve_time=0.0123, warm_start=None,
    )


def test_result_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    result = plan_result(rng, message="done; goal=reached\nnext line")
    msg = ma.encode_plan_result(result, KEY, "planner_a", JOINTS, types)
    for wire in wire_copies(msg):
        got = ma.decode_plan_result(wire, JOINTS)
        assert isinstance(got, PlanResultLike)
        np.testing.assert_array_equal(got.trajectory, result.trajectory)
        assert not got.trajectory.flags.writeable
        assert (got.dt, got.success, got.status, got.max_violation, got.solve_time) == (result.dt, True, "converged", 3.5e-5, 0.0123)
        assert (got.request_key, got.planner_id, got.warm_start) == (KEY, "planner_a", None)
        assert got.message == "done; goal=reached next line"
    times = [p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points]
    np.testing.assert_allclose(times, result.dt * np.arange(21), atol=1e-9)


def test_failed_results_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    failed = plan_result(rng, success=False, status="unreachable_goal", message="goal is 2.1 m away")
    got = ma.decode_plan_result(wire_copies(ma.encode_plan_result(failed, KEY, "p", JOINTS, types))[1], JOINTS)
    assert (got.success, got.status, got.max_violation) == (False, "unreachable_goal", 0.25)
    np.testing.assert_array_equal(got.trajectory, failed.trajectory)  # a failed plan keeps its trajectory
    crash = FailedPlan(status="exception", message="LinAlgError: " + "x" * 5000)
    msg = ma.encode_plan_result(crash, KEY, "p", JOINTS, types)
    assert list(msg.points) == []
    for wire in wire_copies(msg):
        got = ma.decode_plan_result(wire, JOINTS)
        assert got.trajectory is None and math.isnan(got.dt) and got.max_violation == math.inf
        assert (got.success, got.status, len(got.message)) == (False, "exception", ma.requests.MAX_MESSAGE_LENGTH)


def test_result_reorders_joints(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    result = plan_result(rng)
    msg = ma.encode_plan_result(result, KEY, "p", JOINTS, types)
    order = [2, 0, 3, 1]
    got = ma.decode_plan_result(msg, [JOINTS[i] for i in order])
    np.testing.assert_array_equal(got.trajectory, result.trajectory[:, order])


def _with_tag(msg: Any, tag: str) -> Any:
    out = copy.deepcopy(msg)
    out.header.frame_id = tag
    return out


def test_malformed_results(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    types = all_types["rclpy"]
    msg = ma.encode_plan_result(plan_result(rng), KEY, "p", JOINTS, types)
    tag = msg.header.frame_id
    bad_tags = [
        (tag.replace(";message=ok", ""), r"lacks the final ';message=' field"),
        (tag.replace("status=converged;success=1", "success=1;status=converged"), r"expected \['key', 'status'"),
        (tag.replace("success=1", "success=2"), r"success must be 0 or 1, got '2'"),
        (tag.replace("violation=3.5e-05", "violation=abc"), r"violation must be a float"),
        (tag.replace("violation=3.5e-05", "violation=nan"), r"violation must be ≥ 0"),
        (tag.replace("solve_time=0.0123", "solve_time=-1.0"), r"solve_time must be finite and ≥ 0"),
        (tag.replace(f"key={KEY}", "key="), r"expected \['key'|request key must not be empty"),
        (tag.replace("planner=p", "planner=p;x=1"), r"too many fields|expected \['key'"),
        ("", r"lacks the final ';message='"),
    ]
    for bad, match in bad_tags:
        with raises(match):
            ma.decode_plan_result(_with_tag(msg, bad), JOINTS)
    with raises(r"claims success but carries no trajectory"):
        empty = copy.deepcopy(msg)
        empty.points = []
        ma.decode_plan_result(empty, JOINTS)
    with raises(r"point times are not k·dt"):
        ma.decode_plan_result(_with_tag(msg, tag.replace("dt=0.03333333333333333", "dt=0.05")), JOINTS)
    with raises(r"JointTrajectory.joint_names lacks joints \['b1'\]"):
        ma.decode_plan_result(msg, ["b1", "a2", "a3", "a4"])
    nan = copy.deepcopy(msg)
    nan.points[3].positions[1] = math.nan
    with raises(r"contains NaN or inf .* joints/names \['a2'\]"):
        ma.decode_plan_result(nan, JOINTS)
    with raises(r"result tag must be a string"):
        ma.parse_result_tag(None)


def test_result_builder_errors(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    types = all_types["rosbags"]
    result = plan_result(rng)
    with raises(r"planner id 'a;b' must not contain"):
        ma.encode_plan_result(result, KEY, "a;b", JOINTS, types)
    with raises(r"request key 'k=v' must not contain"):
        ma.encode_plan_result(result, "k=v", "p", JOINTS, types)
    with raises(r"status 'a=b' must not contain"):
        ma.encode_plan_result(SimpleNamespace(**{**vars(result), "status": "a=b"}), KEY, "p", JOINTS, types)
    with raises(r"dt must be finite and > 0 with a trajectory"):
        ma.encode_plan_result(SimpleNamespace(**{**vars(result), "dt": math.nan}), KEY, "p", JOINTS, types)
    bad = result.trajectory.copy()
    bad[4, 2] = math.inf
    with raises(r"positions .* contains NaN or inf"):
        ma.encode_plan_result(SimpleNamespace(**{**vars(result), "trajectory": bad}), KEY, "p", JOINTS, types)
    with raises(r"positions has shape \(21, 4\) but there are 3 joint_names"):
        ma.encode_plan_result(result, KEY, "p", JOINTS[:3], types)
