"""msg_adapters.requests: plan requests and results round-trip (rclpy and rosbags), bit for bit;
a plan solved from a decoded request equals the in-process plan; bad input raises.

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
from dlmioc_ros.learning import FailedPlan, PlanJob, PlannerSpec, PlanResultLike
from dlmioc_ros.planning import CostWeights, ParameterSpace, PlannerOptions, WarmStart
from dlmioc_ros.planning.parameters import COST_WEIGHT_SCALARS
from dlmioc_ros.planning.scene import Cylinder, GraspObject, JointGoal, PlanningContext, PositionGoal, Sphere
from msg_adapters import AdapterError
from msg_adapters.cdr import write_float64_multiarray

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
JOINTS = ("a1", "a2", "a3", "a4")
N = len(JOINTS)
N_WEIGHTS = 2 * N + len(COST_WEIGHT_SCALARS) + 3  # 22
KEY = "tuner_1_ab/3/17"
WARM_ROWS, WARM_EQ, WARM_INEQ = 6, 3, 7  # a (6, 4) trajectory, 3 goal and 5 × 7 inequality multipliers


@pytest.fixture(scope="module")
def all_types() -> dict[str, ma.MessageTypes]:
    return {"rclpy": ma.rclpy_types(), "rosbags": ma.rosbags_types(TYPESTORE)}


@pytest.fixture(params=("rclpy", "rosbags"))
def types(request: pytest.FixtureRequest, all_types: dict[str, ma.MessageTypes]) -> ma.MessageTypes:
    return all_types[request.param]


def wire_copies(msg: Any) -> list[Any]:
    """``msg``, its CDR round trips read by rosbags and by rclpy, and for a Float64MultiArray its
    serialized bytes as a raw subscription hands them over: rmw's (padding bytes as they come) and
    ``msg_adapters.cdr``'s."""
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
    from_rclpy = deserialize_message(raw, rclpy_cls)
    copies = [msg, from_rosbags, from_rclpy]
    if typename == "std_msgs/msg/Float64MultiArray":
        dims = [(d.label, d.size, d.stride) for d in from_rclpy.layout.dim]
        copies += [raw, write_float64_multiarray(dims, np.asarray(from_rclpy.data))]
    return copies


def raises(match: str):
    return pytest.raises(AdapterError, match=match)


def assert_bits(got: Any, want: Any) -> None:
    """Equal as float64 arrays, bit for bit (np.array_equal, and -0.0 ≠ 0.0)."""
    got_arr, want_arr = np.asarray(got), np.asarray(want, dtype=np.float64)
    assert got_arr.dtype == np.float64
    assert np.array_equal(got_arr, want_arr), (got_arr, want_arr)
    assert got_arr.tobytes() == want_arr.tobytes()


# -- fixtures: weights, contexts, warm starts, jobs ---------------------------------------------


def weights(rng: np.random.Generator | None = None) -> CostWeights:
    """Cost weights with every entry set (random, not round, when ``rng`` is given)."""
    if rng is None:
        return CostWeights(joint_velocity=np.ones(N), joint_acceleration=np.ones(N))
    scalars = dict(zip(COST_WEIGHT_SCALARS, rng.uniform(0, 100, len(COST_WEIGHT_SCALARS))))
    return CostWeights(
        joint_velocity=rng.uniform(0, 5, N),
        joint_acceleration=rng.uniform(0, 0.1, N),
        grasp_surface=rng.normal(size=3),
        **scalars,
    )


def grasp(axis: Any = (0.0, 0.1, 1.0)) -> GraspObject:
    return GraspObject(
        base=[0.5, 0.1, 0.0],
        axis=axis,
        height=0.25,
        profile_heights=np.linspace(0.0, 0.25, 6),
        profile_radii=np.linspace(0.04, 0.03, 6),
        center_of_mass_height=0.1,
    )


def contexts(rng: np.random.Generator) -> dict[str, PlanningContext]:
    q = rng.uniform(-1, 1, N)
    sphere = Sphere(center=rng.normal(size=3), radius=0.07)
    cylinder = Cylinder(center=rng.normal(size=3), axis=rng.normal(size=3), radius=0.05, half_length=0.3)
    rotation = ma.quaternion_to_matrix(rng.normal(size=4))
    return {
        "position": PlanningContext(q_start=q, goal=PositionGoal(position=rng.normal(size=3))),
        "pose_in_frame": PlanningContext(
            q_start=q,
            goal=PositionGoal(position=rng.normal(size=3), frame="tool0", orientation=rotation),
            obstacles=(sphere, cylinder, sphere),
        ),
        "pose_of_ee": PlanningContext(
            q_start=q, goal=PositionGoal(position=rng.normal(size=3), orientation=rotation)
        ),
        "joints": PlanningContext(
            q_start=q, goal=JointGoal(positions=rng.uniform(-1, 1, N)), obstacles=(cylinder,)
        ),
        "grasp_only": PlanningContext(q_start=q, goal=None, grasp_object=grasp(), obstacles=(sphere,)),
        "grasp_and_goal": PlanningContext(
            q_start=q, goal=PositionGoal(position=[0.4, 0.0, 0.3]), grasp_object=grasp()
        ),
        # a learned duration, an awkward float that must come back bit for bit
        "timed": PlanningContext(
            q_start=q, goal=PositionGoal(position=rng.normal(size=3)), duration=1 / 3 + 1e-13
        ),
    }


KINDS = ("position", "pose_in_frame", "pose_of_ee", "joints", "grasp_only", "grasp_and_goal", "timed")


def warm_start(
    rng: np.random.Generator, rows: int = WARM_ROWS, n_eq: int = WARM_EQ, n_ineq: int = WARM_INEQ
) -> WarmStart:
    return WarmStart(
        trajectory=rng.uniform(-2, 2, (rows, N)),
        eq_multipliers=rng.normal(size=n_eq),
        ineq_multipliers=rng.exponential(size=(rows - 1, n_ineq)),
        penalty=300.0 * 10 ** rng.uniform(0, 3),
    )


def job(
    context: PlanningContext,
    rng: np.random.Generator,
    demo: str = "1700000000.000000001:bag_a",
    *,
    warm: WarmStart | None = None,
    cost: CostWeights | None = None,
) -> PlanJob:
    """A job; θ is arbitrary (it is not sent: the weights are)."""
    return PlanJob(demo, 4, context, rng.uniform(0, 10, 3), weights(rng) if cost is None else cost, warm)


def assert_same_weights(got: CostWeights, want: CostWeights) -> None:
    assert isinstance(got, CostWeights)
    assert_bits(got.to_vector(), want.to_vector())
    for name in ("joint_velocity", "joint_acceleration", "grasp_surface"):
        assert_bits(getattr(got, name), getattr(want, name))
    for name in COST_WEIGHT_SCALARS:
        assert type(getattr(got, name)) is float and getattr(got, name) == getattr(want, name)


def assert_same_context(got: PlanningContext, want: PlanningContext) -> None:
    """Every array of the context bit for bit equal, every scalar equal."""
    assert isinstance(got, PlanningContext)
    assert_bits(got.q_start, want.q_start)
    assert got.duration == want.duration  # None stays None: the planner's own duration
    assert type(got.goal) is type(want.goal)
    if isinstance(want.goal, PositionGoal):
        assert_bits(got.goal.position, want.goal.position)
        assert got.goal.frame == want.goal.frame
        if want.goal.orientation is None:
            assert got.goal.orientation is None
        else:
            assert got.goal.orientation.shape == (3, 3)
            assert_bits(got.goal.orientation, want.goal.orientation)
    elif isinstance(want.goal, JointGoal):
        assert_bits(got.goal.positions, want.goal.positions)
    assert len(got.obstacles) == len(want.obstacles)
    for a, b in zip(got.obstacles, want.obstacles):
        assert type(a) is type(b)
        assert_bits(a.center, b.center)
        assert a.radius == b.radius
        if isinstance(b, Cylinder):
            assert_bits(a.axis, b.axis)
            assert a.half_length == b.half_length
    if want.grasp_object is None:
        assert got.grasp_object is None
    else:
        for name in ("base", "axis", "profile_heights", "profile_radii"):
            assert_bits(getattr(got.grasp_object, name), getattr(want.grasp_object, name))
        assert got.grasp_object.height == want.grasp_object.height
        assert got.grasp_object.center_of_mass_height == want.grasp_object.center_of_mass_height


def assert_same_warm(got: WarmStart | None, want: WarmStart | None) -> None:
    if want is None:
        assert got is None
        return
    assert isinstance(got, WarmStart)
    assert_bits(got.trajectory, want.trajectory)
    assert_bits(got.eq_multipliers, np.ravel(want.eq_multipliers))
    assert got.ineq_multipliers.shape == np.shape(want.ineq_multipliers)
    assert_bits(got.ineq_multipliers, want.ineq_multipliers)
    assert type(got.penalty) is float and got.penalty == want.penalty


def labels(msg: Any) -> list[tuple[str, int, int]]:
    return [(d.label, d.size, d.stride) for d in msg.layout.dim]


# -- requests: round trips ---------------------------------------------------------------------


@pytest.mark.parametrize("warm", [False, True], ids=["cold", "warm"])
@pytest.mark.parametrize("kind", KINDS)
def test_request_round_trip(types: ma.MessageTypes, rng: np.random.Generator, kind: str, warm: bool) -> None:
    context = contexts(rng)[kind]
    plan_job = job(context, rng, warm=warm_start(rng) if warm else None)
    msg = ma.encode_plan_request(plan_job, KEY, JOINTS, types)
    for wire in wire_copies(msg):
        got = ma.decode_plan_request(wire, JOINTS)
        assert isinstance(got, ma.PlanRequest)
        assert (got.key, got.demo_key) == (KEY, plan_job.demo_key)
        assert_same_weights(got.weights, plan_job.weights)
        assert_same_context(got.context, context)
        assert_same_warm(got.warm_start, plan_job.warm_start)
        assert ma.peek_request_key(wire) == KEY
        assert ma.peek_request_key(wire, field="result") is None


def test_request_is_bit_exact(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    """Every float of the job comes back bit for bit: normalized cylinder and object axes (not
    normalized again), a rotation that is not axis-aligned, awkward floats, the warm start."""
    raw_axes = rng.normal(size=(40, 3)) * rng.uniform(0.01, 100, (40, 1))
    cylinders = [
        Cylinder(
            center=rng.normal(size=3), axis=a, radius=rng.uniform(0.01, 0.2), half_length=rng.uniform(0.05, 1)
        )
        for a in raw_axes
    ]
    assert (
        sum(not np.array_equal(c.axis, a) for c, a in zip(cylinders, raw_axes)) == 40
    )  # all normalized on construction
    spheres = [Sphere(center=rng.normal(size=3), radius=rng.uniform(0.01, 0.2)) for _ in range(5)]
    rotation = ma.quaternion_to_matrix(rng.normal(size=4))
    assert np.all(np.abs(rotation) > 1e-3) and np.all(np.abs(rotation) < 1 - 1e-3)  # no axis-aligned entry
    obj = grasp(axis=rng.normal(size=3) * 7.3)
    tricky = np.array([0.1 + 0.2, -0.0, 5e-324, np.nextafter(1.0, 2.0)])
    context = PlanningContext(
        q_start=tricky,
        goal=PositionGoal(position=[1 / 3, -2 / 7, np.pi], frame="tool0", orientation=rotation),
        obstacles=tuple(cylinders[:20] + spheres + cylinders[20:]),
        grasp_object=obj,
    )
    cost = CostWeights(
        joint_velocity=np.abs(tricky),
        joint_acceleration=rng.uniform(0, 1e-3, N),
        task_velocity=0.1 + 0.7,
        posture=1e-300,
        grasp_surface=[-0.0, -1 / 3, 2e-310],
        grasp_surface_scale=np.nextafter(2.0, 3.0),
    )
    warm = warm_start(rng)
    warm = WarmStart(
        np.vstack([tricky, warm.trajectory[1:]]),
        np.r_[-0.0, warm.eq_multipliers[1:]],
        warm.ineq_multipliers,
        np.nextafter(300.0, 0.0),
    )
    plan_job = job(context, rng, warm=warm, cost=cost)
    msg = ma.encode_plan_request(plan_job, KEY, JOINTS, types)
    for wire in wire_copies(msg):
        got = ma.decode_plan_request(wire, JOINTS)
        assert_same_weights(got.weights, cost)
        assert_same_context(got.context, context)
        assert_same_warm(got.warm_start, warm)
        # ... and so the decoded job encodes to the very same message
        again = ma.encode_plan_request(
            PlanJob("", 0, got.context, np.zeros(1), got.weights, got.warm_start), KEY, JOINTS, types
        )
        assert labels(again)[2:] == labels(msg)[2:]
        assert_bits(np.asarray(again.data), np.asarray(msg.data))


def test_request_reorders_by_joint_names(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    context = contexts(rng)["joints"]
    plan_job = job(context, rng, warm=warm_start(rng))
    msg = ma.encode_plan_request(plan_job, KEY, JOINTS, types)
    order = [3, 1, 0, 2]
    for wire in wire_copies(msg)[1:]:
        got = ma.decode_plan_request(wire, [JOINTS[i] for i in order])
        assert_bits(got.weights.joint_velocity, plan_job.weights.joint_velocity[order])
        assert_bits(got.weights.joint_acceleration, plan_job.weights.joint_acceleration[order])
        assert_bits(got.weights.to_vector()[2 * N :], plan_job.weights.to_vector()[2 * N :])
        assert_bits(got.context.q_start, context.q_start[order])
        assert_bits(got.context.goal.positions, context.goal.positions[order])
        warm = plan_job.warm_start
        assert_bits(got.warm_start.trajectory, warm.trajectory[:, order])  # columns by joint name
        assert_bits(got.warm_start.eq_multipliers, warm.eq_multipliers)  # multipliers are not per joint
        assert_bits(got.warm_start.ineq_multipliers, warm.ineq_multipliers)
        assert got.warm_start.penalty == warm.penalty


def test_request_fields_in_their_own_joint_orders(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator
) -> None:
    """Each joint field is read by its own label; warm_trajectory columns follow q_start's label."""
    context = contexts(rng)["joints"]
    plan_job = job(context, rng, warm=warm_start(rng))
    msg = editable(ma.encode_plan_request(plan_job, KEY, JOINTS, all_types["rclpy"]))
    q_order, goal_order, w_order = [2, 0, 3, 1], [1, 3, 2, 0], [3, 2, 1, 0]
    _replace("q_start", context.q_start[q_order], f"q_start:{','.join(JOINTS[i] for i in q_order)}")(msg)
    _replace(
        "goal_joints",
        context.goal.positions[goal_order],
        f"goal_joints:{','.join(JOINTS[i] for i in goal_order)}",
    )(msg)
    vector = plan_job.weights.to_vector()
    _replace(
        "weights",
        np.r_[vector[:N][w_order], vector[N : 2 * N][w_order], vector[2 * N :]],
        f"weights:{','.join(JOINTS[i] for i in w_order)}",
    )(msg)
    _replace("warm_trajectory", plan_job.warm_start.trajectory[:, q_order].ravel())(msg)
    got = ma.decode_plan_request(msg, JOINTS)
    assert_same_weights(got.weights, plan_job.weights)
    assert_same_context(got.context, context)
    assert_same_warm(got.warm_start, plan_job.warm_start)


def test_request_layout(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    context = contexts(rng)["pose_in_frame"]
    cold = job(context, rng, demo="")
    msg = ma.encode_plan_request(cold, KEY, JOINTS, all_types["rclpy"])
    names = ",".join(JOINTS)
    assert msg.layout.data_offset == 0
    assert labels(msg) == [
        (f"request:{KEY}", 0, 0),
        ("demo:", 0, 0),
        (f"weights:{names}", N_WEIGHTS, N_WEIGHTS),
        (f"q_start:{names}", 4, 4),
        ("goal_position:tool0", 3, 3),
        ("goal_rotation", 9, 9),
        ("sphere", 4, 4),
        ("cylinder", 8, 8),
        ("sphere", 4, 4),
    ]
    assert len(msg.data) == N_WEIGHTS + 4 + 3 + 9 + 4 + 8 + 4
    data = np.asarray(msg.data)
    assert_bits(data[:N_WEIGHTS], cold.weights.to_vector())
    assert_bits(data[N_WEIGHTS + 7 : N_WEIGHTS + 16], context.goal.orientation.ravel())  # row-major R
    cylinder = context.obstacles[1]
    assert_bits(
        data[N_WEIGHTS + 20 : N_WEIGHTS + 28],
        np.r_[cylinder.center, cylinder.axis, cylinder.radius, cylinder.half_length],
    )
    assert ma.decode_plan_request(msg, JOINTS).demo_key == ""

    warm = warm_start(rng)
    msg = ma.encode_plan_request(job(context, rng, warm=warm), KEY, JOINTS, all_types["rosbags"])
    assert labels(msg)[9:] == [
        (f"warm_trajectory:{WARM_ROWS}", WARM_ROWS * N, WARM_ROWS * N),
        ("warm_eq", WARM_EQ, WARM_EQ),
        (f"warm_ineq:{WARM_ROWS - 1}", (WARM_ROWS - 1) * WARM_INEQ, (WARM_ROWS - 1) * WARM_INEQ),
        ("warm_penalty", 1, 1),
    ]
    assert_bits(msg.data[-1 - (WARM_ROWS - 1) * WARM_INEQ : -1], warm.ineq_multipliers.ravel())  # row-major

    grasp_msg = ma.encode_plan_request(job(contexts(rng)["grasp_only"], rng), KEY, JOINTS, all_types["rclpy"])
    assert [label for label, _, _ in labels(grasp_msg)][-2:] == ["sphere", "grasp_object"]
    assert labels(grasp_msg)[-1][1] == 9 + 2 * 6
    assert list(grasp_msg.data[-21 + 8 : -12]) == [6.0]  # M


def test_a_request_key_may_hold_colons_and_the_demo_key_may_be_empty(
    types: ma.MessageTypes, rng: np.random.Generator
) -> None:
    msg = ma.encode_plan_request(job(contexts(rng)["position"], rng, demo=""), "a:b/1/2", JOINTS, types)
    got = ma.decode_plan_request(wire_copies(msg)[-1], JOINTS)
    assert (got.key, got.demo_key) == ("a:b/1/2", "")
    assert got.context.goal.frame is None and got.context.goal.orientation is None


# -- a real solve: a plan from a decoded request is the in-process plan ---------------------------


# normalizing this axis twice changes its last bits: a reader that normalized again would plan differently
TILTED_AXIS = (-0.8, -0.5, 0.6)


@pytest.fixture(scope="module")
def lwr() -> SimpleNamespace:
    optimizer = PlannerSpec.bundled_lwr(PlannerOptions()).build_optimizer()
    model = optimizer.model
    space = ParameterSpace(model.joint_names)
    q0 = np.array(model.default_posture)
    position, rotation, _ = model.frame_pose(np.array([0.3, 0.4, -0.2, 1.3, 0.2, -0.4, 0.3]), "lwr_palm")
    return SimpleNamespace(
        optimizer=optimizer,
        joints=tuple(model.joint_names),
        first=space.decode(np.full(space.dim, 5.0)),
        second=space.decode(np.random.default_rng(7).uniform(3, 7, space.dim)),
        contexts={
            # nonzero inequality multipliers and a grown penalty at the end
            "position_sphere": PlanningContext(
                q_start=q0,
                goal=PositionGoal([0.45, 0.45, 0.35]),
                obstacles=(Sphere([0.6, 0.25, 0.45], 0.08),),
            ),
            # a rotation that is not axis-aligned, a cylinder axis normalized on construction
            "pose_tilted_cylinder": PlanningContext(
                q_start=q0,
                goal=PositionGoal(position[0], orientation=rotation[0]),
                obstacles=(Cylinder([0.6, 0.25, 0.45], TILTED_AXIS, 0.04, 0.12),),
            ),
        },
    )


@pytest.mark.parametrize("kind", ["position_sphere", "pose_tilted_cylinder"])
def test_a_plan_from_a_decoded_request_equals_the_in_process_plan(
    all_types: dict[str, ma.MessageTypes], lwr: SimpleNamespace, kind: str
) -> None:
    optimizer, joints, context = lwr.optimizer, lwr.joints, lwr.contexts[kind]
    if kind == "pose_tilted_cylinder":
        axis = context.obstacles[0].axis
        assert not np.array_equal(axis / np.linalg.norm(axis), axis)  # see TILTED_AXIS
        assert np.all(np.abs(context.goal.orientation) > 0.1)  # not axis-aligned
    cold = optimizer.solve(context, lwr.first)
    assert cold.success, cold.message
    warm = optimizer.solve(context, lwr.second, warm_start=cold.warm_start)  # in process
    assert warm.success, warm.message
    assert not np.array_equal(
        warm.trajectory, optimizer.solve(context, lwr.second).trajectory
    )  # the warm start matters
    rng = np.random.default_rng(0)
    for name, types in all_types.items():
        # planner → tuner: the cold result with its warm start
        result_msg = ma.encode_plan_result(cold, KEY, "planner_a", joints, types)
        remotes = [ma.decode_plan_result(wire, joints) for wire in wire_copies(result_msg)]
        for remote in remotes:
            assert_bits(remote.trajectory, cold.trajectory)
            assert_same_warm(remote.warm_start, cold.warm_start)
        # tuner → planner: a cold request, and warm ones from the in-process warm start and from
        # the one the tuner received over the wire (read by rclpy)
        cases = (
            (lwr.first, None, cold),
            (lwr.second, cold.warm_start, warm),
            (lwr.second, remotes[-1].warm_start, warm),
        )
        for cost, start, want in cases:
            request_msg = ma.encode_plan_request(job(context, rng, warm=start, cost=cost), KEY, joints, types)
            for wire in wire_copies(request_msg):
                request = ma.decode_plan_request(wire, joints)
                assert_same_warm(request.warm_start, start)
                plan = optimizer.solve(request.context, request.weights, warm_start=request.warm_start)
                assert plan.status == want.status and plan.iterations == want.iterations, name
                assert np.array_equal(plan.trajectory, want.trajectory), name
                assert_same_warm(plan.warm_start, want.warm_start)


# -- requests: malformed input -----------------------------------------------------------------


def editable(msg: Any) -> SimpleNamespace:
    """A plain, mutable copy of a Float64MultiArray request or result."""
    dims = [SimpleNamespace(label=d.label, size=d.size, stride=d.stride) for d in msg.layout.dim]
    return SimpleNamespace(
        layout=SimpleNamespace(dim=dims, data_offset=msg.layout.data_offset), data=list(msg.data)
    )


def _dim(msg: SimpleNamespace, field: str) -> SimpleNamespace:
    return next(d for d in msg.layout.dim if d.label.split(":")[0] == field)


def _set_label(field: str, label: str) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        _dim(msg, field).label = label

    return edit


def _drop_dim(*fields: str) -> Callable[[SimpleNamespace], None]:
    """Remove the fields' dimensions and their data."""

    def edit(msg: SimpleNamespace) -> None:
        dims, data, start = [], [], 0
        for d in msg.layout.dim:
            if d.label.split(":")[0] not in fields:
                dims.append(d)
                data.extend(msg.data[start : start + d.size])
            start += d.size
        msg.layout.dim, msg.data = dims, data

    return edit


def _replace(field: str, values: Any, label: str | None = None) -> Callable[[SimpleNamespace], None]:
    """Replace the (first) field's data (any length: size and stride follow) and maybe its label."""

    def edit(msg: SimpleNamespace) -> None:
        new = [float(v) for v in np.ravel(values)]
        start = 0
        for d in msg.layout.dim:
            if d.label.split(":")[0] == field:
                msg.data[start : start + d.size] = new
                d.size = d.stride = len(new)
                if label is not None:
                    d.label = label
                return
            start += d.size
        raise AssertionError(f"no field {field}")

    return edit


def _nan_in(field: str, index: int = 0, value: float = math.nan) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        start = 0
        for d in msg.layout.dim:
            if d.label.split(":")[0] == field:
                msg.data[start + index] = value
                return
            start += d.size

    return edit


def _append(label: str, values: list[float]) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        msg.layout.dim.append(SimpleNamespace(label=label, size=len(values), stride=len(values)))
        msg.data.extend(values)

    return edit


def _set(path: str, value: Any) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        target = msg
        *head, last = path.split(".")
        for part in head:
            target = getattr(target, part)
        setattr(target, last, value)

    return edit


def _swap(i: int, j: int) -> Callable[[SimpleNamespace], None]:
    """Swap two dimensions (of size 0: the data stays in place)."""

    def edit(msg: SimpleNamespace) -> None:
        dims = msg.layout.dim
        assert dims[i].size == dims[j].size == 0
        dims[i], dims[j] = dims[j], dims[i]

    return edit


def _many_dims(msg: SimpleNamespace) -> None:
    msg.layout.dim.extend(
        SimpleNamespace(label="sphere", size=4, stride=4) for _ in range(ma.requests._MAX_DIMS + 10)
    )


def _duplicate(field: str) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        msg.layout.dim.insert(0, copy.copy(_dim(msg, field)))

    return edit


def _size(field: str, size: int, stride: int | None = None) -> Callable[[SimpleNamespace], None]:
    def edit(msg: SimpleNamespace) -> None:
        dim = _dim(msg, field)
        dim.size, dim.stride = size, size if stride is None else stride

    return edit


_POSE_VALUES = N_WEIGHTS + 4 + 3 + 9 + 4 + 8 + 4  # 54 floats in the "pose_in_frame" request
BAD_REQUESTS = [
    ("unknown field", _append("box:", [1.0]), r"names an unknown field 'box'"),
    ("theta field", _append("theta:a", [1.0]), r"names an unknown field 'theta'"),
    (
        "quaternion field",
        _append("goal_orientation", [0.0, 0.0, 0.0, 1.0]),
        r"names an unknown field 'goal_orientation'",
    ),
    ("fixed size", _replace("sphere", [0.0, 0.0, 0.1]), r"\(sphere\) must have size 4, got 3"),
    ("sizes short of data", _size("sphere", 3), r"dims cover 53 values but data has 54"),
    (
        "rotation size",
        _replace("goal_rotation", [0.0, 0.0, 0.0, 1.0]),
        r"\(goal_rotation\) must have size 9, got 4",
    ),
    ("stride", _size("weights", N_WEIGHTS, stride=N_WEIGHTS + 1), r"size 22 and stride 23 must be equal"),
    (
        "sizes exceed data",
        _size("weights", N_WEIGHTS + 1),
        r"dims need more than the 54 data values \(at dim\[8\] sphere\)",
    ),
    ("duplicate demo", _append("demo:again", []), r"exactly one 'demo' field, got 2"),
    ("extra data", _set("data", [0.0] * (_POSE_VALUES + 1)), r"dims cover 54 values but data has 55"),
    ("missing request", _drop_dim("request"), r"plan request must begin with a 'request' field"),
    ("request not first", _swap(0, 1), r"plan request must begin with a 'request' field"),
    ("missing weights", _drop_dim("weights"), r"exactly one 'weights' field, got 0"),
    ("missing q_start", _drop_dim("q_start"), r"exactly one 'q_start' field, got 0"),
    ("duplicate request", _duplicate("request"), r"plan request message holds 2 requests, expected 1"),
    ("second request", _append("request:other", []), r"plan request message holds 2 requests, expected 1"),
    (
        "duplicate rotation",
        _append("goal_rotation", list(np.eye(3).ravel())),
        r"2 'goal_rotation' fields; at most one",
    ),
    ("weight names", _set_label("weights", "weights:a1,a2,a3,b4"), r"missing \['a4'\], unknown \['b4'\]"),
    (
        "weight count",
        _set_label("weights", "weights:a1,a2,a3"),
        r"\(weights\) has 22 values; 3 joints need 20",
    ),
    ("joint names", _set_label("q_start", "q_start:a1,a2,a3,b4"), r"missing \['a4'\], unknown \['b4'\]"),
    ("joint count", _set_label("q_start", "q_start:a1,a2,a3"), r"\(q_start\) has 4 values for 3 joint names"),
    ("duplicate joint", _set_label("q_start", "q_start:a1,a2,a3,a3"), r"duplicate names \['a3'\]"),
    ("empty names", _set_label("weights", "weights:"), r"must list the names after ':'"),
    ("NaN", _nan_in("q_start", 1), r"\(q_start\) data .* contains NaN or inf"),
    ("inf rotation", _nan_in("goal_rotation", 4, math.inf), r"\(goal_rotation\) data .* contains NaN or inf"),
    (
        "negative weight",
        _nan_in("weights", 5, -1.0),
        r"no valid planning context: CostWeights.joint_acceleration must be >= 0",
    ),
    ("data offset", _set("layout.data_offset", 2), r"data_offset must be 0, got 2"),
    ("no dims", _set("layout.dim", []), r"plan request has no dimensions"),
    ("too many dims", _many_dims, r"dimensions, more than the cap of"),
    ("too much data", _set("data", [0.0] * (ma.requests._MAX_VALUES + 1)), r"more than the cap of"),
    ("rotation alone", _drop_dim("goal_position"), r"goal_rotation without goal_position"),
    (
        "not a rotation",
        _replace("goal_rotation", 2 * np.eye(3)),
        r"no valid planning context: .*must be a rotation matrix",
    ),
    ("reflection", _replace("goal_rotation", np.diag([1.0, 1.0, -1.0])), r"must be a rotation matrix"),
    (
        "two goals",
        _append(f"goal_joints:{','.join(JOINTS)}", [0.0] * 4),
        r"both goal_position and goal_joints",
    ),
    ("meta on sphere", _set_label("sphere", "sphere:big"), r"field 'sphere' takes no meta"),
    (
        "meta on rotation",
        _set_label("goal_rotation", "goal_rotation:xyz"),
        r"field 'goal_rotation' takes no meta",
    ),
    (
        "negative radius",
        _replace("sphere", [0.0, 0.0, 0.0, -0.1]),
        r"no valid planning context: Sphere.radius must be finite and > 0",
    ),
    (
        "zero axis",
        _replace("cylinder", [0.0] * 6 + [0.1, 0.1]),
        r"no valid planning context: Cylinder.axis must be a non-zero",
    ),
    (
        "bad frame",
        _set_label("goal_position", "goal_position:a=b"),
        r"goal_position frame 'a=b' must not contain",
    ),
    ("bad key", _set_label("request", "request:a;b"), r"request key 'a;b' must not contain \[';'\]"),
    ("empty key", _set_label("request", "request:"), r"request key must not be empty"),
    ("label type", _set_label("weights", None), r"label must be a string"),  # type: ignore[arg-type]
]


@pytest.mark.parametrize(("edit", "match"), [b[1:] for b in BAD_REQUESTS], ids=[b[0] for b in BAD_REQUESTS])
def test_malformed_requests(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator, edit, match: str
) -> None:
    context = contexts(rng)["pose_in_frame"]
    msg = editable(ma.encode_plan_request(job(context, rng), KEY, JOINTS, all_types["rclpy"]))
    assert len(msg.data) == _POSE_VALUES
    ma.decode_plan_request(msg, JOINTS)  # the unedited copy is fine
    edit(msg)
    with raises(match):
        ma.decode_plan_request(msg, JOINTS)


_WARM_TRAJ, _WARM_INEQ_VALUES = WARM_ROWS * N, (WARM_ROWS - 1) * WARM_INEQ
BAD_WARM_STARTS = [
    (
        "multipliers without trajectory",
        _drop_dim("warm_trajectory"),
        r"warm-start multipliers without warm_trajectory",
    ),
    (
        "penalty alone",
        _drop_dim("warm_trajectory", "warm_eq", "warm_ineq"),
        r"warm-start multipliers without warm_trajectory",
    ),
    ("trajectory without eq", _drop_dim("warm_eq"), r"lacks \['warm_eq'\] of its warm start"),
    (
        "trajectory alone",
        _drop_dim("warm_eq", "warm_ineq", "warm_penalty"),
        r"lacks \['warm_eq', 'warm_ineq', 'warm_penalty'\]",
    ),
    (
        "row meta not a number",
        _set_label("warm_trajectory", "warm_trajectory:six"),
        r"meta must be the number of rows, got 'six'",
    ),
    (
        "row meta missing",
        _set_label("warm_trajectory", "warm_trajectory"),
        r"meta must be the number of rows, got ''",
    ),
    (
        "row meta zero",
        _set_label("warm_trajectory", "warm_trajectory:0"),
        r"row count must be an integer in \[1, 1001\], got '0'",
    ),
    (
        "row meta padded",
        _set_label("warm_trajectory", "warm_trajectory:06"),
        r"row count must be an integer .* got '06'",
    ),
    (
        "row meta signed",
        _set_label("warm_trajectory", "warm_trajectory:+6"),
        r"row count must be an integer .* got '\+6'",
    ),
    (
        "row meta float",
        _set_label("warm_trajectory", "warm_trajectory:6.0"),
        r"meta must be the number of rows, got '6.0'",
    ),
    (
        "too many rows",
        _set_label("warm_trajectory", "warm_trajectory:1002"),
        r"row count must be an integer in \[1, 1001\]",
    ),
    (
        "wrong row count",
        _set_label("warm_trajectory", "warm_trajectory:5"),
        r"has 24 values for 5 rows of 4 joints",
    ),
    (
        "trajectory not rows of n",
        _replace("warm_trajectory", np.zeros(_WARM_TRAJ - 1)),
        r"has 23 values for 6 rows of 4 joints",
    ),
    (
        "ineq meta",
        _set_label("warm_ineq", "warm_ineq:x"),
        r"\(warm_ineq\) meta must be the number of rows, got 'x'",
    ),
    ("ineq meta zero", _set_label("warm_ineq", "warm_ineq:0"), r"\(warm_ineq\) row count must be an integer"),
    (
        "ineq not divisible",
        _set_label("warm_ineq", "warm_ineq:4"),
        r"\(warm_ineq\) has 35 values, not 4 rows",
    ),
    (
        "ineq values cut",
        _replace("warm_ineq", np.zeros(_WARM_INEQ_VALUES - 1)),
        r"\(warm_ineq\) has 34 values, not 5 rows",
    ),
    ("penalty zero", _replace("warm_penalty", [0.0]), r"warm_penalty must be > 0, got 0.0"),
    ("penalty negative zero", _replace("warm_penalty", [-0.0]), r"warm_penalty must be > 0, got -0.0"),
    ("penalty negative", _replace("warm_penalty", [-300.0]), r"warm_penalty must be > 0, got -300.0"),
    ("penalty size", _replace("warm_penalty", [300.0, 1.0]), r"\(warm_penalty\) must have size 1, got 2"),
    ("NaN trajectory", _nan_in("warm_trajectory", 7), r"\(warm_trajectory\) data .* contains NaN or inf"),
    ("NaN eq", _nan_in("warm_eq", 2), r"\(warm_eq\) data .* contains NaN or inf"),
    ("inf ineq", _nan_in("warm_ineq", 11, -math.inf), r"\(warm_ineq\) data .* contains NaN or inf"),
    ("NaN penalty", _nan_in("warm_penalty"), r"\(warm_penalty\) data .* contains NaN or inf"),
    ("inf penalty", _nan_in("warm_penalty", 0, math.inf), r"\(warm_penalty\) data .* contains NaN or inf"),
    ("duplicate eq", _append("warm_eq", [1.0]), r"2 'warm_eq' fields; at most one is allowed"),
    (
        "duplicate trajectory",
        _append("warm_trajectory:1", [0.0] * N),
        r"2 'warm_trajectory' fields; at most one",
    ),
    ("meta on eq", _set_label("warm_eq", "warm_eq:3"), r"field 'warm_eq' takes no meta"),
    ("meta on penalty", _set_label("warm_penalty", "warm_penalty:mu"), r"field 'warm_penalty' takes no meta"),
]


@pytest.mark.parametrize(
    ("edit", "match"), [b[1:] for b in BAD_WARM_STARTS], ids=[b[0] for b in BAD_WARM_STARTS]
)
def test_malformed_warm_starts(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator, edit, match: str
) -> None:
    msg = editable(
        ma.encode_plan_request(
            job(contexts(rng)["position"], rng, warm=warm_start(rng)), KEY, JOINTS, all_types["rclpy"]
        )
    )
    assert ma.decode_plan_request(msg, JOINTS).warm_start is not None  # the unedited copy is fine
    edit(msg)
    with raises(match):
        ma.decode_plan_request(msg, JOINTS)


def test_a_warm_start_may_have_no_multipliers(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    """A grasp-only context has no goal constraint (m_e = 0); a warm start without inequalities
    (m_i = 0) keeps its T rows."""
    warm = warm_start(rng, n_eq=0, n_ineq=0)
    msg = ma.encode_plan_request(job(contexts(rng)["grasp_only"], rng, warm=warm), KEY, JOINTS, types)
    assert labels(msg)[-3:] == [
        ("warm_eq", 0, 0),
        (f"warm_ineq:{WARM_ROWS - 1}", 0, 0),
        ("warm_penalty", 1, 1),
    ]
    for wire in wire_copies(msg):
        got = ma.decode_plan_request(wire, JOINTS).warm_start
        assert got.eq_multipliers.shape == (0,) and got.ineq_multipliers.shape == (WARM_ROWS - 1, 0)
        assert_same_warm(got, warm)


def test_warm_rows_must_agree(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    msg = editable(
        ma.encode_plan_request(
            job(contexts(rng)["position"], rng, warm=warm_start(rng)), KEY, JOINTS, all_types["rclpy"]
        )
    )
    _replace("warm_ineq", np.ones(2 * WARM_INEQ), "warm_ineq:2")(msg)  # 2 rows for a 6-row trajectory
    with raises(r"warm_ineq"):
        ma.decode_plan_request(msg, JOINTS)


def test_malformed_grasp_and_goals(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    types = all_types["rclpy"]
    msg = editable(ma.encode_plan_request(job(contexts(rng)["grasp_only"], rng), KEY, JOINTS, types))
    grasp_at = sum(d.size for d in msg.layout.dim[:-1])
    bad_m = copy.deepcopy(msg)
    bad_m.data[grasp_at + 8] = 5.0
    with raises(r"with M = 5 it needs 19"):
        ma.decode_plan_request(bad_m, JOINTS)
    bad_m.data[grasp_at + 8] = 2.5
    with raises(r"profile size M must be an integer"):
        ma.decode_plan_request(bad_m, JOINTS)
    bad_m.data[grasp_at + 8] = -1.0
    with raises(r"profile size M must be an integer in \[0, 10000\]"):
        ma.decode_plan_request(bad_m, JOINTS)
    short = copy.deepcopy(msg)
    _replace("grasp_object", np.zeros(8))(short)
    with raises(r"needs at least 9 values, got 8"):
        ma.decode_plan_request(short, JOINTS)
    few = copy.deepcopy(msg)
    _replace("grasp_object", np.r_[grasp().base, grasp().axis, 0.25, 0.1, 3, [0.0, 0.1, 0.2], [0.04] * 3])(
        few
    )
    with raises(r"no valid planning context: GraspObject.profile_heights needs at least 4 samples"):
        ma.decode_plan_request(few, JOINTS)
    no_goal = copy.deepcopy(msg)
    _drop_dim("grasp_object")(no_goal)
    with raises(r"no valid planning context: PlanningContext needs a goal or a grasp_object"):
        ma.decode_plan_request(no_goal, JOINTS)
    joint_goal = editable(ma.encode_plan_request(job(contexts(rng)["joints"], rng), KEY, JOINTS, types))
    _set_label("goal_joints", "goal_joints:a1,a2,a3,x")(joint_goal)
    with raises(r"\(goal_joints\) label names another set: missing \['a4'\], unknown \['x'\]"):
        ma.decode_plan_request(joint_goal, JOINTS)
    assert ma.peek_request_key(SimpleNamespace()) is None
    assert (
        ma.peek_request_key(
            SimpleNamespace(layout=SimpleNamespace(dim=[SimpleNamespace(label="request:a=b")]))
        )
        is None
    )
    assert ma.peek_request_key(msg) == KEY
    broken = copy.deepcopy(msg)
    _nan_in("q_start")(broken)
    assert ma.peek_request_key(broken) == KEY  # a planner can still reject it by key


def test_request_builder_errors(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    types = all_types["rosbags"]
    plan_job = job(contexts(rng)["position"], rng)
    for key, match in (
        (";x", r"must not contain \[';'\]"),
        ("k=1", r"must not contain \['='\]"),
        ("", "must not be empty"),
        ("x" * 300, "more than the cap of 256"),
        (3, "must be a string"),
        ("a\nb", r"must not contain \['\\n'\]"),
    ):
        with raises(match):
            ma.encode_plan_request(plan_job, key, JOINTS, types)
    with raises(r"PlanJob.weights must be CostWeights for 3 joints"):
        ma.encode_plan_request(plan_job, KEY, JOINTS[:3], types)
    with raises(r"PlanJob.weights must be CostWeights for 4 joints"):
        ma.encode_plan_request(PlanJob("d", 0, plan_job.context, plan_job.theta, None), KEY, JOINTS, types)  # type: ignore[arg-type]
    cost5 = CostWeights(joint_velocity=np.ones(5), joint_acceleration=np.ones(5))
    with raises(r"PlanJob.context.q_start must have shape \(5,\)"):
        ma.encode_plan_request(
            PlanJob("d", 0, plan_job.context, plan_job.theta, cost5), KEY, ["a", "b", "c", "d", "e"], types
        )
    with raises(r"joint_names must not contain commas"):
        ma.encode_plan_request(plan_job, KEY, ["a,b", "c", "d", "e"], types)
    with raises(r"joint_names has duplicate names \['a1'\]"):
        ma.encode_plan_request(plan_job, KEY, ["a1", "a1", "a3", "a4"], types)
    with raises(r"PlanJob.context must be a PlanningContext"):
        ma.encode_plan_request(PlanJob("d", 0, None, plan_job.theta, weights()), KEY, JOINTS, types)  # type: ignore[arg-type]
    with raises(r"PlanJob.demo_key 'a;b' must not contain"):
        ma.encode_plan_request(
            PlanJob("a;b", 0, plan_job.context, plan_job.theta, weights()), KEY, JOINTS, types
        )
    framed = PlanningContext(q_start=np.zeros(N), goal=PositionGoal(position=np.zeros(3), frame="a;b"))
    with raises(r"PositionGoal.frame 'a;b' must not contain"):
        ma.encode_plan_request(PlanJob("d", 0, framed, plan_job.theta, weights()), KEY, JOINTS, types)
    assert ma.check_request_key("t/1/2") == "t/1/2"


def test_request_builder_rejects_bad_warm_starts(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator
) -> None:
    types = all_types["rclpy"]
    context = contexts(rng)["position"]
    good = warm_start(rng)

    def encode(**change: Any) -> Any:
        return ma.encode_plan_request(
            job(context, rng, warm=WarmStart(**{**vars(good), **change})), KEY, JOINTS, types
        )

    with raises(r"WarmStart.trajectory must have shape \(R, 4\) with R ≤ 1001, got \(6, 3\)"):
        encode(trajectory=good.trajectory[:, :3])
    with raises(r"WarmStart.trajectory must have shape \(R, 4\) .* got \(1002, 4\)"):
        encode(trajectory=np.zeros((1002, N)))
    with raises(r"WarmStart.trajectory must have shape .* got \(24,\)"):
        encode(trajectory=good.trajectory.ravel())
    with raises(r"WarmStart.ineq_multipliers must have shape \(T, m_i\), got \(35,\)"):
        encode(ineq_multipliers=good.ineq_multipliers.ravel())
    bad = good.trajectory.copy()
    bad[2, 1] = math.nan
    with raises(r"WarmStart.trajectory .* contains NaN or inf"):
        encode(trajectory=bad)
    with raises(r"WarmStart.eq_multipliers .* contains NaN or inf"):
        encode(eq_multipliers=np.array([0.0, math.inf, 1.0]))
    with raises(r"WarmStart.penalty .* contains NaN or inf"):
        encode(penalty=math.nan)


def test_request_builder_rejects_a_penalty_the_reader_rejects(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator
) -> None:
    good = warm_start(rng)
    zero = WarmStart(good.trajectory, good.eq_multipliers, good.ineq_multipliers, 0.0)
    with raises(r"penalty"):
        ma.encode_plan_request(
            job(contexts(rng)["position"], rng, warm=zero), KEY, JOINTS, all_types["rclpy"]
        )


# -- results -----------------------------------------------------------------------------------


def plan_result(
    rng: np.random.Generator,
    *,
    success: bool = True,
    status: str = "converged",
    message: str = "ok",
    warm: bool = False,
) -> SimpleNamespace:
    """A PlanResultLike with a (T+1, n) trajectory (T = 20), optionally with its warm start."""
    trajectory = rng.uniform(-1, 1, (21, N))
    start = (
        WarmStart(trajectory.copy(), rng.normal(size=3), rng.exponential(size=(20, 9)), 3e4) if warm else None
    )
    return SimpleNamespace(
        trajectory=trajectory,
        dt=0.1 / 3,
        success=success,
        status=status,
        message=message,
        max_violation=3.5e-5 if success else 0.25,
        solve_time=0.0123,
        warm_start=start,
    )


@pytest.mark.parametrize("warm", [False, True], ids=["no_warm_start", "warm_start"])
def test_result_round_trip(types: ma.MessageTypes, rng: np.random.Generator, warm: bool) -> None:
    result = plan_result(rng, message="done; goal=reached: ok\nnext line", warm=warm)
    msg = ma.encode_plan_result(result, KEY, "planner_a", JOINTS, types)
    for wire in wire_copies(msg):
        got = ma.decode_plan_result(wire, JOINTS)
        assert isinstance(got, PlanResultLike) and isinstance(got, ma.RemotePlanResult)
        assert_bits(got.trajectory, result.trajectory)
        assert not got.trajectory.flags.writeable
        assert (got.dt, got.success, got.status, got.max_violation, got.solve_time) == (
            result.dt,
            True,
            "converged",
            3.5e-5,
            0.0123,
        )
        assert (got.request_key, got.planner_id) == (KEY, "planner_a")
        assert got.message == "done; goal=reached: ok next line"
        assert_same_warm(got.warm_start, result.warm_start)
        if warm:
            got.warm_start.trajectory[0, 0] = 9.0  # its own copy: the read-only trajectory is untouched
            assert got.trajectory[0, 0] == result.trajectory[0, 0]
        assert ma.peek_request_key(wire, field="result") == KEY
        assert ma.peek_request_key(wire) is None


def test_result_layout(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    result = plan_result(rng, warm=True)
    msg = ma.encode_plan_result(result, KEY, "planner_a", JOINTS, all_types["rclpy"])
    assert msg.layout.data_offset == 0
    assert labels(msg) == [
        (f"result:{KEY}", 0, 0),
        ("planner:planner_a", 0, 0),
        ("status:converged", 0, 0),
        ("message:ok", 0, 0),
        ("summary", 4, 4),
        (f"trajectory:{','.join(JOINTS)}", 84, 84),
        ("warm_eq", 3, 3),
        ("warm_ineq:20", 180, 180),
        ("warm_penalty", 1, 1),
    ]
    assert_bits(msg.data[:4], [1.0, 3.5e-5, 0.0123, 0.1 / 3])
    assert_bits(msg.data[4:88], result.trajectory.ravel())  # row-major, no separate warm trajectory
    assert len(msg.data) == 4 + 84 + 3 + 180 + 1


def test_failed_results_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    failed = plan_result(
        rng, success=False, status="unreachable_goal", message="goal is 2.1 m away", warm=True
    )
    got = ma.decode_plan_result(
        wire_copies(ma.encode_plan_result(failed, KEY, "p", JOINTS, types))[1], JOINTS
    )
    assert (got.success, got.status, got.max_violation) == (False, "unreachable_goal", 0.25)
    assert_bits(got.trajectory, failed.trajectory)  # a failed plan keeps its trajectory ...
    assert_same_warm(got.warm_start, failed.warm_start)  # ... and its warm start
    crash = FailedPlan(status="exception", message="LinAlgError: " + "x" * 5000)
    msg = ma.encode_plan_result(crash, KEY, "p", JOINTS, types)
    assert [label.split(":")[0] for label, _, _ in labels(msg)] == [
        "result",
        "planner",
        "status",
        "message",
        "summary",
    ]
    assert list(msg.data) == [
        0.0,
        np.finfo(float).max,
        0.0,
        0.0,
    ]  # inf violation travels as the largest float
    for wire in wire_copies(msg):
        got = ma.decode_plan_result(wire, JOINTS)
        assert (
            got.trajectory is None
            and got.warm_start is None
            and math.isnan(got.dt)
            and got.max_violation == math.inf
        )
        assert (got.success, got.status, len(got.message)) == (
            False,
            "exception",
            ma.requests.MAX_MESSAGE_LENGTH,
        )
    for status in ("rejected", "busy"):
        handed_back = SimpleNamespace(
            trajectory=None,
            dt=math.nan,
            success=False,
            status=status,
            message="",
            max_violation=math.inf,
            solve_time=0.0,
        )  # no warm_start attribute at all
        got = ma.decode_plan_result(
            wire_copies(ma.encode_plan_result(handed_back, KEY, "p", JOINTS, types))[2], JOINTS
        )
        assert (got.status, got.message, got.trajectory, got.warm_start) == (status, "", None, None)


def test_result_reorders_joints(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    result = plan_result(rng, warm=True)
    msg = ma.encode_plan_result(result, KEY, "p", JOINTS, types)
    order = [2, 0, 3, 1]
    for wire in wire_copies(msg):
        got = ma.decode_plan_result(wire, [JOINTS[i] for i in order])
        assert_bits(got.trajectory, result.trajectory[:, order])
        assert_bits(
            got.warm_start.trajectory, result.warm_start.trajectory[:, order]
        )  # columns by joint name
        assert_bits(got.warm_start.eq_multipliers, result.warm_start.eq_multipliers)
        assert_bits(got.warm_start.ineq_multipliers, result.warm_start.ineq_multipliers)
        assert got.warm_start.penalty == result.warm_start.penalty


BAD_RESULTS = [
    ("missing result", _drop_dim("result"), r"plan result must begin with a 'result' field"),
    ("second result", _append("result:other", []), r"plan result message holds 2 results, expected 1"),
    ("result not first", _swap(0, 1), r"plan result must begin with a 'result' field"),
    ("missing planner", _drop_dim("planner"), r"exactly one 'planner' field, got 0"),
    ("missing status", _drop_dim("status"), r"exactly one 'status' field, got 0"),
    ("missing message", _drop_dim("message"), r"exactly one 'message' field, got 0"),
    ("missing summary", _drop_dim("summary"), r"exactly one 'summary' field, got 0"),
    ("duplicate status", _append("status:busy", []), r"exactly one 'status' field, got 2"),
    (
        "duplicate trajectory",
        _append(f"trajectory:{','.join(JOINTS)}", [0.0] * N),
        r"2 'trajectory' fields; at most one",
    ),
    ("a request field", _append(f"request:{KEY}", []), r"names an unknown field 'request'"),
    ("summary size", _replace("summary", [1.0, 0.0, 0.0]), r"\(summary\) must have size 4, got 3"),
    ("meta on summary", _set_label("summary", "summary:x"), r"field 'summary' takes no meta"),
    ("success 2", _nan_in("summary", 0, 2.0), r"success must be 0 or 1, got 2.0"),
    ("success 0.5", _nan_in("summary", 0, 0.5), r"success must be 0 or 1, got 0.5"),
    ("negative violation", _nan_in("summary", 1, -1e-9), r"violation and solve time must be ≥ 0"),
    ("negative solve time", _nan_in("summary", 2, -1.0), r"violation and solve time must be ≥ 0"),
    ("NaN violation", _nan_in("summary", 1), r"\(summary\) data .* contains NaN or inf"),
    ("inf violation", _nan_in("summary", 1, math.inf), r"\(summary\) data .* contains NaN or inf"),
    ("zero dt", _nan_in("summary", 3, 0.0), r"has a trajectory but dt 0.0"),
    ("negative dt", _nan_in("summary", 3, -0.1), r"has a trajectory but dt -0.1"),
    ("bad key", _set_label("result", "result:a;b"), r"request key 'a;b' must not contain"),
    ("empty key", _set_label("result", "result:"), r"request key must not be empty"),
    ("empty planner", _set_label("planner", "planner:"), r"plan result planner must not be empty"),
    ("bad status", _set_label("status", "status:a=b"), r"plan result status 'a=b' must not contain"),
    ("empty status", _set_label("status", "status"), r"plan result status must not be empty"),
    (
        "success without trajectory",
        _drop_dim("trajectory", "warm_eq", "warm_ineq", "warm_penalty"),
        r"claims success but carries no trajectory",
    ),
    (
        "trajectory joint names",
        _set_label("trajectory", "trajectory:a1,a2,a3,b4"),
        r"missing \['a4'\], unknown \['b4'\]",
    ),
    (
        "trajectory duplicate joint",
        _set_label("trajectory", "trajectory:a1,a1,a3,a4"),
        r"duplicate names \['a1'\]",
    ),
    ("trajectory no names", _set_label("trajectory", "trajectory"), r"must list the names after ':'"),
    (
        "trajectory not rows of n",
        _replace("trajectory", np.zeros(83)),
        r"\(trajectory\) has 83 values, not rows of 4 joints",
    ),
    ("trajectory empty", _replace("trajectory", []), r"\(trajectory\) has 0 values, not rows of 4 joints"),
    ("NaN trajectory", _nan_in("trajectory", 13), r"\(trajectory\) data .* contains NaN or inf"),
    (
        "warm start cut",
        _drop_dim("warm_ineq"),
        r"has a trajectory but lacks \['warm_ineq'\] of its warm start",
    ),
    ("warm rows", _set_label("warm_ineq", "warm_ineq:7"), r"\(warm_ineq\) has 180 values, not 7 rows"),
    ("warm penalty", _replace("warm_penalty", [0.0]), r"warm_penalty must be > 0, got 0.0"),
    ("warm NaN", _nan_in("warm_eq", 1), r"\(warm_eq\) data .* contains NaN or inf"),
    (
        "warm trajectory field",
        _append("warm_trajectory:1", [0.0] * N),
        r"names an unknown field 'warm_trajectory'",
    ),
    ("data offset", _set("layout.data_offset", 1), r"data_offset must be 0, got 1"),
    ("no dims", _set("layout.dim", []), r"plan result has no dimensions"),
    ("extra data", lambda msg: msg.data.append(0.0), r"dims cover 272 values but data has 273"),
]


@pytest.mark.parametrize(("edit", "match"), [b[1:] for b in BAD_RESULTS], ids=[b[0] for b in BAD_RESULTS])
def test_malformed_results(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator, edit, match: str
) -> None:
    msg = editable(ma.encode_plan_result(plan_result(rng, warm=True), KEY, "p", JOINTS, all_types["rclpy"]))
    assert ma.decode_plan_result(msg, JOINTS).warm_start is not None  # the unedited copy is fine
    edit(msg)
    with raises(match):
        ma.decode_plan_result(msg, JOINTS)


def test_malformed_results_of_other_kinds(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator
) -> None:
    types = all_types["rclpy"]
    msg = ma.encode_plan_result(plan_result(rng), KEY, "p", JOINTS, types)
    with raises(r"missing \['b1'\], unknown \['a1'\]"):
        ma.decode_plan_result(msg, ["b1", "a2", "a3", "a4"])
    with raises(r"missing \['a1'\], unknown \[\]|another set"):
        ma.decode_plan_result(msg, ["a1", "a2", "a3", "a4", "a5"][1:4])
    failed = editable(
        ma.encode_plan_result(FailedPlan(status="exception", message="boom"), KEY, "p", JOINTS, types)
    )
    _append("warm_penalty", [1.0])(failed)
    with raises(r"has warm-start multipliers without a trajectory"):
        ma.decode_plan_result(failed, JOINTS)
    request = ma.encode_plan_request(job(contexts(rng)["position"], rng), KEY, JOINTS, types)
    with raises(r"names an unknown field 'request'"):
        ma.decode_plan_result(request, JOINTS)
    with raises(r"names an unknown field 'result'"):
        ma.decode_plan_request(msg, JOINTS)
    with raises(r"plan result.*layout"):
        ma.decode_plan_result(SimpleNamespace(data=[]), JOINTS)
    assert ma.peek_request_key(SimpleNamespace(), field="result") is None


def test_result_builder_errors(all_types: dict[str, ma.MessageTypes], rng: np.random.Generator) -> None:
    types = all_types["rosbags"]
    result = plan_result(rng, warm=True)

    def encode(names: Any = JOINTS, **change: Any) -> Any:
        return ma.encode_plan_result(SimpleNamespace(**{**vars(result), **change}), KEY, "p", names, types)

    with raises(r"planner id 'a;b' must not contain"):
        ma.encode_plan_result(result, KEY, "a;b", JOINTS, types)
    with raises(r"planner id must not be empty"):
        ma.encode_plan_result(result, KEY, "", JOINTS, types)
    with raises(r"request key 'k=v' must not contain"):
        ma.encode_plan_result(result, "k=v", "p", JOINTS, types)
    with raises(r"status 'a=b' must not contain"):
        encode(status="a=b")
    with raises(r"dt must be finite and > 0 with a trajectory, got nan"):
        encode(dt=math.nan)
    with raises(r"dt must be finite and > 0 with a trajectory, got 0.0"):
        encode(dt=0.0)
    bad = result.trajectory.copy()
    bad[4, 2] = math.inf
    with raises(r"result trajectory .* contains NaN or inf .*joints/names \['a3'\]"):
        encode(trajectory=bad)
    with raises(r"result trajectory must have shape \(N, 3\), got \(21, 4\)"):
        encode(names=JOINTS[:3])
    with raises(r"result trajectory must have shape \(N, 4\), got \(84,\)"):
        encode(trajectory=result.trajectory.ravel())
    with raises(r"a successful result needs its trajectory"):
        encode(trajectory=None, warm_start=None)
    with raises(r"max_violation must be ≥ 0 and solve_time finite ≥ 0"):
        encode(max_violation=math.nan)
    with raises(r"max_violation must be ≥ 0 and solve_time finite ≥ 0"):
        encode(max_violation=-1.0)
    with raises(r"max_violation must be ≥ 0 and solve_time finite ≥ 0"):
        encode(solve_time=math.inf)
    with raises(r"WarmStart.ineq_multipliers must have shape \(T, m_i\)"):
        encode(warm_start=WarmStart(result.trajectory, np.zeros(3), np.zeros(20), 1.0))
    with raises(r"WarmStart.eq_multipliers .* contains NaN or inf"):
        encode(warm_start=WarmStart(result.trajectory, np.array([math.nan]), np.zeros((20, 2)), 1.0))
    with raises(r"joint_names must not contain commas"):
        encode(names=["a,1", "a2", "a3", "a4"])


# -- batches: several records back to back in one message ----------------------------------------


def test_request_batch_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    ctx = contexts(rng)
    jobs = [
        (f"t/1/{i}", job(ctx[kind], rng, warm=warm_start(rng) if i % 2 else None))
        for i, kind in enumerate(KINDS)
    ]
    msg = ma.encode_plan_requests(jobs, JOINTS, types)
    assert [label for label, _, _ in labels(msg)].count("warm_penalty") == 3
    for wire in wire_copies(msg):
        decoded = ma.decode_plan_requests(wire, JOINTS)
        assert [d.key for d in decoded] == [key for key, _ in jobs]
        for got, (_, want) in zip(decoded, jobs):
            assert isinstance(got, ma.PlanRequest)
            assert_same_weights(got.weights, want.weights)
            assert_same_context(got.context, want.context)  # obstacles stay with their own record
            assert_same_warm(got.warm_start, want.warm_start)
        with raises(rf"plan request message holds {len(KINDS)} requests, expected 1"):
            ma.decode_plan_request(wire, JOINTS)
    single = ma.encode_plan_request(jobs[1][1], jobs[1][0], JOINTS, types)
    assert labels(single) == labels(ma.encode_plan_requests(jobs[1:2], JOINTS, types))
    with raises(r"holds 1..64 requests"):
        ma.encode_plan_requests([], JOINTS, types)
    with raises(r"request key 'a;b' must not contain"):  # one bad job spoils the message it would go in
        ma.encode_plan_requests([jobs[0], ("a;b", jobs[1][1])], JOINTS, types)


def test_a_bad_request_record_spoils_only_itself(
    all_types: dict[str, ma.MessageTypes], rng: np.random.Generator
) -> None:
    ctx = contexts(rng)
    jobs = [
        ("t/1/0", job(ctx["position"], rng)),
        ("t/1/1", job(ctx["joints"], rng, warm=warm_start(rng))),
        ("t/1/2", job(ctx["pose_in_frame"], rng)),
    ]
    msg = editable(ma.encode_plan_requests(jobs, JOINTS, all_types["rclpy"]))
    starts = [k for k, d in enumerate(msg.layout.dim) if d.label.startswith("request:")]
    second = SimpleNamespace(layout=SimpleNamespace(dim=msg.layout.dim[starts[1] : starts[2]]))
    _replace("warm_penalty", [0.0])(msg)  # the second record's only warm start
    decoded = ma.decode_plan_requests(msg, JOINTS)
    assert [type(d) for d in decoded] == [ma.PlanRequest, ma.RecordError, ma.PlanRequest]
    assert (decoded[1].key, decoded[1].planner_id) == ("t/1/1", "")
    assert "warm_penalty must be > 0" in str(decoded[1].error) and isinstance(decoded[1].error, AdapterError)
    assert_same_context(decoded[2].context, jobs[2][1].context)
    assert ma.peek_request_key(second) == "t/1/1"
    msg.layout.dim[starts[2]].label = "request:x=y"
    assert ma.decode_plan_requests(msg, JOINTS)[2].key is None  # no readable key
    msg.layout.dim[starts[2]].label = "box"
    with raises(r"names an unknown field 'box'"):  # the message as a whole is malformed
        ma.decode_plan_requests(msg, JOINTS)


def test_result_batch_round_trip(types: ma.MessageTypes, rng: np.random.Generator) -> None:
    answers = [
        ("t/1/0", plan_result(rng, warm=True)),
        ("t/1/1", FailedPlan(status="exception", message="boom")),
        ("t/1/2", plan_result(rng, success=False, status="iteration_limit")),
        (
            "t/1/3",
            SimpleNamespace(
                trajectory=None,
                dt=math.nan,
                success=False,
                status="busy",
                message="queue full",
                max_violation=math.inf,
                solve_time=0.0,
            ),
        ),
    ]
    msg = ma.encode_plan_results(answers, "planner_a", JOINTS, types)
    for wire in wire_copies(msg):
        decoded = ma.decode_plan_results(wire, JOINTS)
        assert [(d.request_key, d.planner_id, d.status) for d in decoded] == [
            ("t/1/0", "planner_a", "converged"),
            ("t/1/1", "planner_a", "exception"),
            ("t/1/2", "planner_a", "iteration_limit"),
            ("t/1/3", "planner_a", "busy"),
        ]
        assert_bits(decoded[0].trajectory, answers[0][1].trajectory)
        assert_same_warm(decoded[0].warm_start, answers[0][1].warm_start)
        assert decoded[1].trajectory is None and decoded[1].max_violation == math.inf
        assert_bits(decoded[2].trajectory, answers[2][1].trajectory) and decoded[2].warm_start is None
        with raises(r"plan result message holds 4 results, expected 1"):
            ma.decode_plan_result(wire, JOINTS)
    with raises(r"holds 1..64 results"):
        ma.encode_plan_results([], "p", JOINTS, types)
    bad = editable(msg)
    _nan_in("trajectory", 3)(bad)  # the first record's
    decoded = ma.decode_plan_results(bad, JOINTS)
    assert isinstance(decoded[0], ma.RecordError) and (decoded[0].key, decoded[0].planner_id) == (
        "t/1/0",
        "planner_a",
    )
    assert [d.request_key for d in decoded[1:]] == ["t/1/1", "t/1/2", "t/1/3"]


def test_a_batch_the_builder_makes_is_decodable(all_types: dict[str, ma.MessageTypes]) -> None:
    joints = [f"lwr_a{i}_joint" for i in range(1, 8)]
    crashes = [
        (f"tuner_abcdef12/17/{i}", FailedPlan(status="exception", message="LinAlgError: " + "x" * 2000))
        for i in range(16)
    ]
    msg = ma.encode_plan_results(
        crashes, "planner_host_1", joints, all_types["rclpy"]
    )  # 16 = default max_in_flight
    assert len(ma.decode_plan_results(msg, joints)) == 16
