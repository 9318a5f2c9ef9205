"""msg_adapters.cdr and serialize_plan_requests / serialize_plan_results: the bytes the planner and
the tuner publish are the Float64MultiArray rmw would serialize, any reader gets the same message,
and corrupt bytes raise AdapterError (never another exception).  No ROS graph."""

from __future__ import annotations

import copy
import dataclasses
import struct
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import Float64MultiArray

import msg_adapters as ma
from dlmioc_ros.learning import FailedPlan, PlanJob
from dlmioc_ros.planning import CostWeights, WarmStart
from dlmioc_ros.planning.scene import Cylinder, PlanningContext, PositionGoal, Sphere
from msg_adapters import AdapterError
from msg_adapters.cdr import read_float64_multiarray, write_float64_multiarray

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
JOINTS = ("a1", "a2", "a3")
TYPENAME = "std_msgs/msg/Float64MultiArray"


def rosbags_read(raw: bytes) -> object:
    """rosbags' reading of CDR bytes; like ``deserialize_cdr`` but taking the up to 7 bytes of
    alignment padding rmw (and ``write_float64_multiarray``) put after an empty sequence."""
    msgdef = TYPESTORE.get_msgdef(TYPENAME)
    msg, end = msgdef.deserialize_cdr_le(raw[4:], 0, msgdef.cls, TYPESTORE)
    assert len(raw) - 4 - 8 < end <= len(raw) - 4
    return msg


def rclpy_message(dims: list[tuple[str, int, int]], data: np.ndarray) -> Float64MultiArray:
    types = ma.rclpy_types()
    msg = Float64MultiArray()
    msg.layout.dim = [types.MultiArrayDimension(label=a, size=b, stride=c) for a, b, c in dims]
    msg.data = data.tolist()
    return msg


def as_tuples(msg: object) -> tuple[list[tuple[str, int, int]], int, bytes]:
    layout = msg.layout  # type: ignore[attr-defined]
    dims = [(d.label, int(d.size), int(d.stride)) for d in layout.dim]
    return dims, int(layout.data_offset), np.asarray(msg.data, dtype=np.float64).tobytes()  # type: ignore[attr-defined]


CASES = [
    ([], np.zeros(0)),
    ([("a", 0, 0)], np.zeros(0)),
    ([("ab", 1, 1)], np.array([-0.0])),
    ([("abc", 2, 2), ("", 0, 0)], np.array([1e-310, np.pi])),
    ([("request:t/1/0", 0, 0), ("weights:a1,a2,a3", 5, 5), ("ünï", 0, 0)], np.arange(5) / 3.0),
]


@pytest.mark.parametrize(("dims", "data"), CASES)
def test_written_bytes_are_what_rmw_and_rosbags_read_and_write(
    dims: list[tuple[str, int, int]], data: np.ndarray
) -> None:
    ours = write_float64_multiarray(dims, data)
    rmw = serialize_message(rclpy_message(dims, data))
    assert len(ours) == len(rmw)  # the same layout; rmw leaves its padding bytes uninitialized
    want = (dims, 0, data.tobytes())
    assert as_tuples(deserialize_message(ours, Float64MultiArray)) == want
    assert as_tuples(rosbags_read(ours)) == want
    for raw in (
        ours,
        rmw,
        bytes(TYPESTORE.serialize_cdr(rosbags_read(ours), TYPENAME)),
    ):
        assert as_tuples(read_float64_multiarray(raw)) == want


def test_big_endian_bytes_are_read_too() -> None:
    dims, data = CASES[-1]
    msg = rosbags_read(write_float64_multiarray(dims, data))
    big = bytes(TYPESTORE.serialize_cdr(msg, TYPENAME, little_endian=False))
    assert big[:2] == b"\x00\x00"
    assert as_tuples(read_float64_multiarray(big)) == (dims, 0, data.tobytes())


def test_corrupt_bytes_raise_adapter_errors_only() -> None:
    with pytest.raises(AdapterError, match="1-D"):  # the writer writes what its reader takes
        write_float64_multiarray([("a", 4, 4)], np.zeros((2, 2)))
    raw = write_float64_multiarray(CASES[-1][0], CASES[-1][1])
    for cut in range(len(raw)):  # every truncation
        with pytest.raises(AdapterError):
            read_float64_multiarray(raw[:cut])
    bad = {
        "header": b"\x07\x07" + raw[2:],
        "dimension count": raw[:4] + struct.pack("<I", 10**9) + raw[8:],
        "label length": raw[:8] + struct.pack("<I", 10**6) + raw[12:],
        "trailing bytes": raw + bytes(16),
    }
    for what, corrupt in bad.items():
        with pytest.raises(AdapterError):
            read_float64_multiarray(corrupt)
        assert ma.peek_request_key(corrupt) is None, what
        with pytest.raises(AdapterError):
            ma.decode_plan_requests(corrupt, JOINTS)
    # a label that is not UTF-8, and one without its NUL
    at = raw.index(b"request:")
    with pytest.raises(AdapterError, match="UTF-8"):
        read_float64_multiarray(raw[:at] + b"\xff" + raw[at + 1 :])
    length = struct.unpack_from("<I", raw, at - 4)[0]
    with pytest.raises(AdapterError, match="NUL"):
        read_float64_multiarray(raw[: at + length - 1] + b"x" + raw[at + length :])


def plan_jobs(rng: np.random.Generator) -> list[tuple[str, PlanJob]]:
    weights = CostWeights(joint_velocity=rng.uniform(0, 5, 3), joint_acceleration=rng.uniform(0, 1, 3))
    warm = WarmStart(
        trajectory=rng.uniform(-2, 2, (6, 3)),
        eq_multipliers=rng.normal(size=3),
        ineq_multipliers=rng.exponential(size=(5, 4)),
        penalty=1234.5,
    )
    contexts = [
        PlanningContext(q_start=rng.uniform(-1, 1, 3), goal=PositionGoal(position=rng.normal(size=3))),
        PlanningContext(
            q_start=rng.uniform(-1, 1, 3),
            goal=PositionGoal(position=rng.normal(size=3), frame="tool0"),
            obstacles=(Sphere([0.1, 0.2, 0.3], 0.05), Cylinder([0, 0, 0.5], [0.1, 0, 1], 0.04, 0.2)),
            duration=1 / 3,
        ),
    ]
    return [
        (f"t_1/4/{k}", PlanJob(f"demo_{k % 2}", k, contexts[k % 2], rng.uniform(0, 10, 3), weights, w))
        for k, w in enumerate([None, warm, warm, None])
    ]


def test_serialized_requests_and_results_are_the_encoded_messages(rng: np.random.Generator) -> None:
    jobs = plan_jobs(rng)
    rclpy_types = ma.rclpy_types()
    raw = ma.serialize_plan_requests(jobs, JOINTS)
    assert as_tuples(deserialize_message(raw, Float64MultiArray)) == as_tuples(
        ma.encode_plan_requests(jobs, JOINTS, rclpy_types)
    )
    from_bytes = ma.decode_plan_requests(raw, JOINTS)
    from_message = ma.decode_plan_requests(ma.encode_plan_requests(jobs, JOINTS, rclpy_types), JOINTS)
    assert [r.key for r in from_bytes] == [key for key, _ in jobs]
    for got, want in zip(from_bytes, from_message):
        assert got.demo_key == want.demo_key
        assert got.weights.to_vector().tobytes() == want.weights.to_vector().tobytes()
        assert repr(got.context) == repr(want.context)
        assert (got.warm_start is None) == (want.warm_start is None)
        if got.warm_start is not None:
            assert got.warm_start.ineq_multipliers.tobytes() == want.warm_start.ineq_multipliers.tobytes()
    warm = jobs[1][1].warm_start
    solved = SimpleNamespace(
        trajectory=warm.trajectory,
        dt=0.05,
        success=True,
        status="converged",
        message="job 1",
        max_violation=1e-9,
        solve_time=0.012,
        warm_start=warm,
    )
    answers = [
        (key, solved if k == 1 else FailedPlan(status="infeasible", message=f"job {k}"))
        for k, (key, _) in enumerate(jobs)
    ]
    raw = ma.serialize_plan_results(answers, "planner_a", JOINTS)
    assert as_tuples(deserialize_message(raw, Float64MultiArray)) == as_tuples(
        ma.encode_plan_results(answers, "planner_a", JOINTS, rclpy_types)
    )
    decoded = ma.decode_plan_results(raw, JOINTS)
    assert [(d.request_key, d.planner_id, d.status, d.message) for d in decoded] == [
        (key, "planner_a", "converged" if k == 1 else "infeasible", f"job {k}")
        for k, (key, _) in enumerate(jobs)
    ]
    assert decoded[1].trajectory.tobytes() == warm.trajectory.tobytes()
    assert decoded[1].warm_start.ineq_multipliers.tobytes() == warm.ineq_multipliers.tobytes()
    assert decoded[1].warm_start.penalty == warm.penalty and decoded[0].trajectory is None


def test_contexts_and_warm_starts_met_again_are_encoded_as_the_first_time(rng: np.random.Generator) -> None:
    """The encoder reuses the fields of a context or warm start it has seen (by identity): the
    bytes equal those of fresh copies, and other objects get their own fields."""
    jobs = plan_jobs(rng)  # two contexts and one warm start, each in two jobs
    first = ma.serialize_plan_requests(jobs, JOINTS)
    fresh = [(key, copy.deepcopy(job)) for key, job in jobs]
    assert ma.serialize_plan_requests(fresh, JOINTS) == first == ma.serialize_plan_requests(jobs, JOINTS)
    moved = [
        (
            key,
            dataclasses.replace(
                job, context=dataclasses.replace(job.context, q_start=job.context.q_start + 0.5)
            ),
        )
        for key, job in jobs
    ]
    for got, (_, want) in zip(
        ma.decode_plan_requests(ma.serialize_plan_requests(moved, JOINTS), JOINTS), moved
    ):
        assert got.context.q_start.tobytes() == want.context.q_start.tobytes()
    assert ma.serialize_plan_requests(jobs, JOINTS) == first


def test_the_encoded_fields_cache_is_bounded_and_keeps_the_newest() -> None:
    from msg_adapters.requests import _EncodedFields

    cache = _EncodedFields(size=2)
    made: list[str] = []

    def maker(name: str):
        return lambda: made.append(name) or [(name, np.zeros(0))]

    a, b, c = object(), object(), object()
    first = cache.fields(a, 7, maker("a"))
    assert cache.fields(a, 7, maker("a again")) is first and made == ["a"]  # a hit makes nothing
    cache.fields(a, 8, maker("a/8"))  # another variant is another entry
    cache.fields(b, 7, maker("b"))  # full: the oldest (a/7) goes
    cache.fields(c, 7, maker("c"))
    assert made == ["a", "a/8", "b", "c"]
    cache.fields(a, 7, maker("a made again"))
    assert made[-1] == "a made again"
