"""Evaluation requests (tuner → planner) and their results (planner → tuner) as standard messages.

A tuner generation is a batch of :class:`~dlmioc_ros.learning.PlanJob`\\ s; a remote planner node
gets each job as one request and answers with one result.  Request and result are correlated by a
**request key** (the tuner uses ``"<tuner id>/<batch counter>/<job index>"``): a non-empty string of
at most :data:`MAX_KEY_LENGTH` printable characters without ``';'`` and ``'='``.

Request: ``std_msgs/Float64MultiArray``
---------------------------------------
``layout.data_offset = 0``; one ``MultiArrayDimension`` per field, in the order of ``data``.  A
dimension's ``label`` is ``"<field>:<meta>"`` (``"<field>"`` alone where there is no meta, the
first ``':'`` separates), ``size = stride`` = the number of floats of that field in ``data``; the
sizes add up to ``len(data)``.  Fields:

=====================  ====================================  ==================  ==========
field                  meta                                  floats              count
=====================  ====================================  ==================  ==========
``request``            the request key                       0                   exactly 1
``demo``               the demo key (warm-start cache key)   0                   exactly 1
``theta``              comma-joined θ names                  d                   exactly 1
``q_start``            comma-joined joint names              n (rad)             exactly 1
``goal_position``      frame that must reach it ('' = EE)    3 (m, world)        ≤ 1
``goal_orientation``   —                                     4 (x, y, z, w)      ≤ 1, needs goal_position
``goal_joints``        comma-joined joint names              n (rad)             ≤ 1, not with goal_position
``sphere``             —                                     4: cx cy cz r       any
``cylinder``           —                                     8: c(3) axis(3) r h any (h = half length)
``grasp_object``       —                                     9 + 2M (see below)  ≤ 1
=====================  ====================================  ==================  ==========

``grasp_object`` data: base (3), axis (3), height, centre-of-mass height, M, profile heights (M),
profile radii (M).  A context needs a goal or a grasp object.  θ and joint values are reordered
by name to the reader's ``theta_names`` / ``joint_names``; a different name set is an error.

Result: ``trajectory_msgs/JointTrajectory``
-------------------------------------------
The plan's (T+1) positions at ``time_from_start = k·dt`` (finite-difference velocities and
accelerations, as :func:`~msg_adapters.trajectory_to_joint_trajectory` makes them); a failed plan
still carries its trajectory when it has one, no points when it has none (a solver exception).
``header.frame_id`` is the **result tag**::

    key=<request key>;status=<status>;success=<0|1>;violation=<float repr>;solve_time=<float repr>;
    dt=<float repr>;planner=<planner id>;message=<free text>

(one line; ``message`` is last and may contain anything, it is cut to :data:`MAX_MESSAGE_LENGTH`
characters; the other values contain neither ``';'`` nor ``'='``).  ``dt`` is carried exactly in
the tag because ``time_from_start`` is rounded to nanoseconds.  The tag's order is fixed.

Readers take any message with the right field names (rclpy or rosbags); builders take a
:class:`~msg_adapters.MessageTypes`.  Everything malformed raises :class:`AdapterError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dlmioc_ros.planning.scene import (
    Cylinder,
    GraspObject,
    JointGoal,
    PlanningContext,
    PlanningError,
    PositionGoal,
    Sphere,
)
from msg_adapters.errors import (
    MAX_JOINTS,
    MAX_MARKERS,
    MAX_PARAMETERS,
    AdapterError,
    _check_finite,
    _float_vector,
    _get,
    _names,
    _preview,
)
from msg_adapters.geometry import matrix_to_quaternion, quaternion_to_matrix
from msg_adapters.joints import joint_trajectory_arrays, trajectory_to_joint_trajectory
from msg_adapters.types import MessageTypes

if TYPE_CHECKING:  # the learning package is not needed at run time (duck typing)
    from dlmioc_ros.learning.evaluators import PlanJob, PlanResultLike

__all__ = [
    "MAX_KEY_LENGTH",
    "MAX_MESSAGE_LENGTH",
    "MAX_PROFILE_SAMPLES",
    "REQUEST_FIELDS",
    "RemotePlanResult",
    "check_request_key",
    "decode_plan_request",
    "decode_plan_result",
    "encode_plan_request",
    "encode_plan_result",
    "parse_result_tag",
    "peek_request_key",
    "result_tag",
]

MAX_KEY_LENGTH = 256
"""Longest request key, demo key, planner id or status accepted."""

MAX_MESSAGE_LENGTH = 1_000
"""A result message longer than this is cut (the tag is a frame id, not a log)."""

MAX_PROFILE_SAMPLES = 10_000
"""Most profile samples M of a grasp object in a request."""

_MAX_DIMS = 2 * MAX_MARKERS + 8
_MAX_VALUES = 8 * MAX_MARKERS + MAX_PARAMETERS + 2 * MAX_JOINTS + 2 * MAX_PROFILE_SAMPLES + 32
_MAX_LABEL = 4 * MAX_KEY_LENGTH + 64 * (MAX_PARAMETERS + 2 * MAX_JOINTS)

REQUEST_FIELDS: dict[str, int | None] = {
    "request": 0,
    "demo": 0,
    "theta": None,  # d
    "q_start": None,  # n
    "goal_position": 3,
    "goal_orientation": 4,
    "goal_joints": None,  # n
    "sphere": 4,
    "cylinder": 8,
    "grasp_object": None,  # 9 + 2M
}
"""Request field name → fixed float count (``None``: depends on names / content)."""

_ONCE = ("request", "demo", "theta", "q_start")
_AT_MOST_ONCE = ("goal_position", "goal_orientation", "goal_joints", "grasp_object")
_NO_META = ("goal_orientation", "sphere", "cylinder", "grasp_object")
_TAG_FIELDS = ("key", "status", "success", "violation", "solve_time", "dt", "planner")
_SEP = ","


# -- keys and names ----------------------------------------------------------------------------


def _token(value: Any, where: str, *, allow_empty: bool = False) -> str:
    """A short printable string without ';' and '=' (request key, demo key, status, planner id)."""
    if not isinstance(value, str):
        raise AdapterError(f"{where} must be a string, got {type(value).__name__}")
    if not value and not allow_empty:
        raise AdapterError(f"{where} must not be empty")
    if len(value) > MAX_KEY_LENGTH:
        raise AdapterError(f"{where} has {len(value)} characters, more than the cap of {MAX_KEY_LENGTH}")
    bad = sorted({c for c in value if c in ";=" or not c.isprintable()})
    if bad:
        raise AdapterError(f"{where} {value!r} must not contain {bad} (';', '=' and control characters are reserved)")
    return value


def check_request_key(key: Any) -> str:
    """``key`` if it is a valid request key (non-empty, ≤ 256 printable characters, no ';' or '='),
    else AdapterError."""
    return _token(key, "request key")


def _name_list(names: Sequence[str], where: str, maximum: int) -> list[str]:
    out = _names(names, where, maximum=maximum)
    bad = [n for n in out if _SEP in n or n != n.strip()]
    if bad:
        raise AdapterError(f"{where} must not contain commas or surrounding spaces: {bad[:5]}")
    return out


def _reorder(values: np.ndarray, got: list[str], wanted: list[str], where: str) -> np.ndarray:
    """``values`` (in ``got`` order) reordered to ``wanted``; AdapterError for another name set."""
    if set(got) != set(wanted):
        missing = [n for n in wanted if n not in set(got)]
        unknown = [n for n in got if n not in set(wanted)]
        raise AdapterError(f"{where} names another set: missing {_preview(missing)}, unknown {_preview(unknown)}")
    position = {name: i for i, name in enumerate(got)}
    return values[[position[name] for name in wanted]]


# -- requests ----------------------------------------------------------------------------------


def _vec(values: Any, size: int, where: str) -> np.ndarray:
    arr = _float_vector(values, where)
    if arr.shape != (size,):
        raise AdapterError(f"{where} must have shape ({size},), got {arr.shape}")
    _check_finite(arr, where)
    return arr


def encode_plan_request(
    job: "PlanJob",
    request_key: str,
    theta_names: Sequence[str],
    joint_names: Sequence[str],
    types: MessageTypes,
) -> Any:
    """The ``Float64MultiArray`` request of one plan job (schema in the module docstring).

    Args:
        job: the job (its ``demo_key``, ``theta`` and ``context`` are sent; ``weights`` and
            ``warm_start`` are not: the planner decodes θ with its own ``ParameterSpace`` and
            warm-starts from its own cache).
        request_key: correlation key, echoed in the result tag.
        theta_names: the d θ names, in ``job.theta`` order.
        joint_names: the n joint names, in the order of the context's joint arrays.
        types: message classes.
    """
    key = check_request_key(request_key)
    demo = _token(job.demo_key, "PlanJob.demo_key", allow_empty=True)
    t_names = _name_list(theta_names, "theta_names", MAX_PARAMETERS)
    j_names = _name_list(joint_names, "joint_names", MAX_JOINTS)
    context = job.context
    if not isinstance(context, PlanningContext):
        raise AdapterError(f"PlanJob.context must be a PlanningContext, got {type(context).__name__}")
    n = len(j_names)
    fields: list[tuple[str, np.ndarray]] = [
        (f"request:{key}", np.zeros(0)),
        (f"demo:{demo}", np.zeros(0)),
        (f"theta:{_SEP.join(t_names)}", _vec(job.theta, len(t_names), "PlanJob.theta")),
        (f"q_start:{_SEP.join(j_names)}", _vec(context.q_start, n, "PlanJob.context.q_start")),
    ]
    goal = context.goal
    if isinstance(goal, PositionGoal):
        frame = "" if goal.frame is None else _token(goal.frame, "PositionGoal.frame")
        fields.append((f"goal_position:{frame}", np.asarray(goal.position, dtype=np.float64)))
        if goal.orientation is not None:
            fields.append(("goal_orientation", matrix_to_quaternion(goal.orientation)))
    elif isinstance(goal, JointGoal):
        fields.append((f"goal_joints:{_SEP.join(j_names)}", _vec(goal.positions, n, "JointGoal.positions")))
    if len(context.obstacles) > MAX_MARKERS:
        raise AdapterError(f"PlanJob.context has {len(context.obstacles)} obstacles, more than the cap of {MAX_MARKERS}")
    for obstacle in context.obstacles:
        if isinstance(obstacle, Sphere):
            fields.append(("sphere", np.r_[obstacle.center, obstacle.radius]))
        else:
            fields.append(("cylinder", np.r_[obstacle.center, obstacle.axis, obstacle.radius, obstacle.half_length]))
    grasp = context.grasp_object
    if grasp is not None:
        m = grasp.profile_heights.shape[0]
        if m > MAX_PROFILE_SAMPLES:
            raise AdapterError(f"GraspObject has {m} profile samples, more than the cap of {MAX_PROFILE_SAMPLES}")
        values = np.r_[grasp.base, grasp.axis, grasp.height, grasp.center_of_mass_height, m,
                       grasp.profile_heights, grasp.profile_radii]
        fields.append(("grasp_object", values))
    dims = [types.MultiArrayDimension(label=label, size=int(v.shape[0]), stride=int(v.shape[0])) for label, v in fields]
    data = np.concatenate([v for _, v in fields]).astype(np.float64)
    return types.Float64MultiArray(layout=types.MultiArrayLayout(dim=dims, data_offset=0), data=data)


def _split_label(label: Any, where: str) -> tuple[str, str]:
    if not isinstance(label, str):
        raise AdapterError(f"{where}.label must be a string, got {type(label).__name__}")
    field, _, meta = label.partition(":")
    if field not in REQUEST_FIELDS:
        raise AdapterError(f"{where}.label {label[:80]!r} names an unknown field {field!r}; known {list(REQUEST_FIELDS)}")
    if field in _NO_META and meta:
        raise AdapterError(f"{where}: field {field!r} takes no meta, got {meta[:80]!r}")
    return field, meta


def _label_names(meta: str, where: str, maximum: int) -> list[str]:
    if not meta:
        raise AdapterError(f"{where} must list the names after ':'")
    return _name_list([part.strip() for part in meta.split(_SEP)], where, maximum)


def decode_plan_request(
    msg: Any, theta_names: Sequence[str], joint_names: Sequence[str]
) -> tuple[str, str, np.ndarray, PlanningContext]:
    """``(request_key, demo_key, theta, context)`` of a request, θ and joints in the given orders.

    Raises:
        AdapterError: an unknown field, a field missing or repeated, sizes/strides disagreeing
            with the data or the names, another θ or joint name set, NaN/inf, more dimensions or
            values than the caps, or values that make no valid context (a negative radius, a
            zero axis, an orientation without a position goal, no goal and no grasp object).
    """
    t_wanted = _name_list(theta_names, "theta_names", MAX_PARAMETERS)
    j_wanted = _name_list(joint_names, "joint_names", MAX_JOINTS)
    layout = _get(msg, "layout", "plan request")
    dims = list(_get(layout, "dim", "plan request.layout"))
    if not dims:
        raise AdapterError("plan request has no dimensions")
    if len(dims) > _MAX_DIMS:
        raise AdapterError(f"plan request has {len(dims)} dimensions, more than the cap of {_MAX_DIMS}")
    offset = int(_get(layout, "data_offset", "plan request.layout"))
    if offset != 0:
        raise AdapterError(f"plan request layout.data_offset must be 0, got {offset}")
    data = _float_vector(_get(msg, "data", "plan request"), "plan request data", max_len=_MAX_VALUES)
    parsed: list[tuple[str, str, np.ndarray, str]] = []
    cursor = 0
    label_chars = 0
    for k, dim in enumerate(dims):
        where = f"plan request dim[{k}]"
        label = _get(dim, "label", where)
        label_chars += len(label) if isinstance(label, str) else 0
        if label_chars > _MAX_LABEL:
            raise AdapterError(f"plan request labels exceed {_MAX_LABEL} characters")
        field, meta = _split_label(label, where)
        size, stride = int(_get(dim, "size", where)), int(_get(dim, "stride", where))
        if size != stride or size < 0:
            raise AdapterError(f"{where} ({field}) size {size} and stride {stride} must be equal and ≥ 0")
        fixed = REQUEST_FIELDS[field]
        if fixed is not None and size != fixed:
            raise AdapterError(f"{where} ({field}) must have size {fixed}, got {size}")
        if cursor + size > data.shape[0]:
            raise AdapterError(f"plan request dims need more than the {data.shape[0]} data values (at dim[{k}] {field})")
        values = data[cursor:cursor + size]
        cursor += size
        _check_finite(values, f"{where} ({field}) data")
        parsed.append((field, meta, values, where))
    if cursor != data.shape[0]:
        raise AdapterError(f"plan request dims cover {cursor} values but data has {data.shape[0]}")
    counts = {name: sum(1 for p in parsed if p[0] == name) for name in REQUEST_FIELDS}
    for name in _ONCE:
        if counts[name] != 1:
            raise AdapterError(f"plan request needs exactly one {name!r} field, got {counts[name]}")
    for name in _AT_MOST_ONCE:
        if counts[name] > 1:
            raise AdapterError(f"plan request has {counts[name]} {name!r} fields; at most one is allowed")
    if counts["goal_orientation"] and not counts["goal_position"]:
        raise AdapterError("plan request has goal_orientation without goal_position")
    if counts["goal_position"] and counts["goal_joints"]:
        raise AdapterError("plan request has both goal_position and goal_joints")
    first = {p[0]: p for p in parsed}
    key = check_request_key(first["request"][1])
    demo = _token(first["demo"][1], "plan request demo key", allow_empty=True)

    _, meta, values, where = first["theta"]
    got = _label_names(meta, f"{where} (theta) label", MAX_PARAMETERS)
    if values.shape[0] != len(got):
        raise AdapterError(f"{where} (theta) has {values.shape[0]} values for {len(got)} names")
    theta = _reorder(values, got, t_wanted, f"{where} (theta) label")

    def joint_values(field: str) -> np.ndarray:
        _, meta, values, where = first[field]
        got = _label_names(meta, f"{where} ({field}) label", MAX_JOINTS)
        if values.shape[0] != len(got):
            raise AdapterError(f"{where} ({field}) has {values.shape[0]} values for {len(got)} joint names")
        return _reorder(values, got, j_wanted, f"{where} ({field}) label")

    try:
        q_start = joint_values("q_start")
        goal: PositionGoal | JointGoal | None = None
        if counts["goal_position"]:
            _, frame, position, _ = first["goal_position"]
            frame = _token(frame, "goal_position frame", allow_empty=True)
            rotation = None
            if counts["goal_orientation"]:
                quaternion = first["goal_orientation"][2]
                if float(np.linalg.norm(quaternion)) < 1e-9:
                    raise AdapterError("plan request goal_orientation has zero norm")
                rotation = quaternion_to_matrix(quaternion)
            goal = PositionGoal(position=position.copy(), frame=frame or None, orientation=rotation)
        elif counts["goal_joints"]:
            goal = JointGoal(positions=joint_values("goal_joints"))
        obstacles: list[Sphere | Cylinder] = []
        for field, _, values, _ in parsed:
            if field == "sphere":
                obstacles.append(Sphere(center=values[:3].copy(), radius=float(values[3])))
            elif field == "cylinder":
                obstacles.append(Cylinder(center=values[:3].copy(), axis=values[3:6].copy(),
                                          radius=float(values[6]), half_length=float(values[7])))
        grasp = _grasp_object(first["grasp_object"]) if counts["grasp_object"] else None
        context = PlanningContext(q_start=q_start, goal=goal, obstacles=tuple(obstacles), grasp_object=grasp)
    except PlanningError as err:
        raise AdapterError(f"plan request {key!r} makes no valid planning context: {err}") from err
    return key, demo, theta, context


def peek_request_key(msg: Any) -> str | None:
    """The request key of a (possibly malformed) request, or ``None`` if it has no valid one.

    Lets a planner answer a request it cannot decode with a ``rejected`` result instead of
    leaving the tuner to time out.
    """
    try:
        dims = list(msg.layout.dim)
    except (AttributeError, TypeError):
        return None
    for dim in dims[:_MAX_DIMS]:
        label = getattr(dim, "label", None)
        if isinstance(label, str) and label.startswith("request:"):
            try:
                return check_request_key(label[len("request:"):])
            except AdapterError:
                return None
    return None


def _grasp_object(entry: tuple[str, str, np.ndarray, str]) -> GraspObject:
    _, _, values, where = entry
    if values.shape[0] < 9:
        raise AdapterError(f"{where} (grasp_object) needs at least 9 values, got {values.shape[0]}")
    m_value = float(values[8])
    m = int(m_value)
    if m != m_value or not 0 <= m <= MAX_PROFILE_SAMPLES:
        raise AdapterError(f"{where} (grasp_object) profile size M must be an integer in [0, {MAX_PROFILE_SAMPLES}], got {m_value!r}")
    if values.shape[0] != 9 + 2 * m:
        raise AdapterError(f"{where} (grasp_object) has {values.shape[0]} values; with M = {m} it needs {9 + 2 * m}")
    return GraspObject(
        base=values[0:3].copy(),
        axis=values[3:6].copy(),
        height=float(values[6]),
        center_of_mass_height=float(values[7]),
        profile_heights=values[9:9 + m].copy(),
        profile_radii=values[9 + m:].copy(),
    )


# -- results -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class RemotePlanResult:
    """A plan result received from a planner node (satisfies ``learning.PlanResultLike``).

    Attributes:
        trajectory: (T+1, n) joint positions in rad (read-only), model joint order, or ``None``.
        dt: time step in s (NaN without a trajectory).
        success: the planner judged the plan successful.
        status: the planner's status (``converged``, ``unreachable_goal``, ``exception``, …).
        message: the planner's explanation (cut to ``MAX_MESSAGE_LENGTH``).
        max_violation: worst constraint violation (inf if unknown).
        solve_time: seconds the planner spent solving.
        warm_start: always ``None`` (warm starts stay in the planner's own cache).
        request_key: the request this answers.
        planner_id: the planner that solved it.
    """

    trajectory: np.ndarray | None
    dt: float
    success: bool
    status: str
    message: str
    max_violation: float
    solve_time: float
    warm_start: None = None
    request_key: str = ""
    planner_id: str = ""


def _float_text(value: Any, where: str) -> str:
    try:
        return repr(float(value))
    except (TypeError, ValueError) as err:
        raise AdapterError(f"{where} must be a number, got {value!r}") from err


def result_tag(
    *,
    request_key: str,
    status: str,
    success: bool,
    max_violation: float,
    solve_time: float,
    dt: float,
    planner_id: str,
    message: str = "",
) -> str:
    """The result tag (``header.frame_id`` of a result, see the module docstring)."""
    values = {
        "key": check_request_key(request_key),
        "status": _token(status, "status"),
        "success": "1" if bool(success) else "0",
        "violation": _float_text(max_violation, "max_violation"),
        "solve_time": _float_text(solve_time, "solve_time"),
        "dt": _float_text(dt, "dt"),
        "planner": _token(planner_id, "planner id"),
    }
    text = message if isinstance(message, str) else str(message)
    text = "".join(c if c.isprintable() else " " for c in text[:MAX_MESSAGE_LENGTH])
    return ";".join(f"{k}={v}" for k, v in values.items()) + f";message={text}"


def parse_result_tag(tag: Any) -> dict[str, Any]:
    """The values of a result tag: ``key``, ``status``, ``planner``, ``message`` (str), ``success``
    (bool), ``violation``, ``solve_time``, ``dt`` (float); AdapterError if malformed."""
    if not isinstance(tag, str):
        raise AdapterError(f"result tag must be a string, got {type(tag).__name__}")
    head, sep, message = tag.partition(";message=")
    if not sep:
        raise AdapterError(f"result tag {tag[:120]!r} lacks the final ';message=' field")
    parts = head.split(";")
    if len(parts) > len(_TAG_FIELDS) or len(head) > len(_TAG_FIELDS) * (MAX_KEY_LENGTH + 16):
        raise AdapterError(f"result tag {tag[:120]!r} has too many fields")
    pairs = [part.partition("=") for part in parts]
    names = tuple(p[0] for p in pairs)
    if names != _TAG_FIELDS or any(not p[1] for p in pairs):
        raise AdapterError(f"result tag fields are {list(names)}, expected {list(_TAG_FIELDS)} then message")
    raw = {p[0]: p[2] for p in pairs}
    out: dict[str, Any] = {
        "key": check_request_key(raw["key"]),
        "status": _token(raw["status"], "result tag status"),
        "planner": _token(raw["planner"], "result tag planner"),
        "message": message,
    }
    if raw["success"] not in ("0", "1"):
        raise AdapterError(f"result tag success must be 0 or 1, got {raw['success']!r}")
    out["success"] = raw["success"] == "1"
    for name in ("violation", "solve_time", "dt"):
        try:
            out[name] = float(raw[name])
        except ValueError as err:
            raise AdapterError(f"result tag {name} must be a float, got {raw[name]!r}") from err
    if not (math.isfinite(out["solve_time"]) and out["solve_time"] >= 0):
        raise AdapterError(f"result tag solve_time must be finite and ≥ 0, got {out['solve_time']!r}")
    if math.isnan(out["violation"]) or out["violation"] < 0:
        raise AdapterError(f"result tag violation must be ≥ 0 (inf allowed), got {out['violation']!r}")
    return out


def encode_plan_result(
    result: "PlanResultLike",
    request_key: str,
    planner_id: str,
    joint_names: Sequence[str],
    types: MessageTypes,
) -> Any:
    """The ``JointTrajectory`` result of a solve (``planning.PlanResult`` or ``learning.FailedPlan``).

    Raises:
        AdapterError: a bad key / planner id / status, or a trajectory that is not (N, n) finite
            with N ≥ 1 and a finite dt > 0 (the planner should send such a plan without trajectory).
    """
    names = _name_list(joint_names, "joint_names", MAX_JOINTS)
    trajectory = result.trajectory
    dt = float(result.dt)
    if trajectory is not None and not (math.isfinite(dt) and dt > 0):
        raise AdapterError(f"result dt must be finite and > 0 with a trajectory, got {dt!r}")
    tag = result_tag(
        request_key=request_key,
        status=result.status,
        success=result.success,
        max_violation=result.max_violation,
        solve_time=result.solve_time,
        dt=dt,
        planner_id=planner_id,
        message=result.message,
    )
    if trajectory is None:
        return types.JointTrajectory(header=types.Header(stamp=types.Time(sec=0, nanosec=0), frame_id=tag),
                                     joint_names=list(names), points=[])
    return trajectory_to_joint_trajectory(trajectory, dt, names, types, frame_id=tag)


def decode_plan_result(msg: Any, joint_names: Sequence[str]) -> RemotePlanResult:
    """A :class:`RemotePlanResult` of a result message, joints reordered to ``joint_names``.

    Raises:
        AdapterError: a malformed tag, joint names of another arm, ragged/NaN points, or point
            times that are not k·dt (within 1 µs).
    """
    header = _get(msg, "header", "plan result")
    tag = parse_result_tag(_get(header, "frame_id", "plan result.header"))
    points = list(_get(msg, "points", "plan result"))
    trajectory = None
    dt = tag["dt"]
    if points:
        times, trajectory = joint_trajectory_arrays(msg, joint_names)
        if not (math.isfinite(dt) and dt > 0):
            raise AdapterError(f"plan result {tag['key']!r} has points but dt {dt!r}")
        error = float(np.max(np.abs(times - dt * np.arange(times.shape[0]))))
        if error > 1e-6:
            raise AdapterError(f"plan result {tag['key']!r} point times are not k·dt for dt = {dt!r} s (off by {error:.3g} s)")
        trajectory.setflags(write=False)
    else:
        _name_list(_get(msg, "joint_names", "plan result"), "plan result joint_names", MAX_JOINTS)
        if tag["success"]:
            raise AdapterError(f"plan result {tag['key']!r} claims success but carries no trajectory")
    return RemotePlanResult(
        trajectory=trajectory,
        dt=dt,
        success=tag["success"],
        status=tag["status"],
        message=tag["message"],
        max_violation=tag["violation"],
        solve_time=tag["solve_time"],
        request_key=tag["key"],
        planner_id=tag["planner"],
    )
