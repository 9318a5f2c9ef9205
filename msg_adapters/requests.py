"""The evaluation wire protocol: requests (tuner → planner) and results (planner → tuner).

A tuner generation is a batch of :class:`~dlmioc_ros.learning.PlanJob`\\ s; a remote planner node
gets each job as one request and answers with one result.  **A request carries everything its
plan depends on** — the raw cost weights, the context and the initialization (cold, or an explicit
warm start: trajectory, multipliers and penalty) — so the plan is a pure function of the request
and of the planner's configuration (which its heartbeat announces, see
``dlmioc_ros.nodes.planner``).  Every float travels as a float64, every joint array is mapped by
joint name: a decoded request rebuilds the job's context and weights bit for bit, and a decoded
result the planner's result, warm start included.

Request and result are correlated by a **request key** (the tuner uses
``"<tuner id>/<batch counter>/<job index>"``): a non-empty string of at most
:data:`MAX_KEY_LENGTH` printable characters without ``';'`` and ``'='``.

Both are ``std_msgs/Float64MultiArray`` with ``layout.data_offset = 0`` and one
``MultiArrayDimension`` per field, in the order of ``data``.  A dimension's ``label`` is
``"<field>:<meta>"`` (``"<field>"`` alone where there is no meta; the first ``':'`` separates),
``size = stride`` = the number of floats of that field in ``data``; the sizes add up to
``len(data)``.

Request fields
--------------
=====================  ====================================  ==================  ==========
field                  meta                                  floats              count
=====================  ====================================  ==================  ==========
``request``            the request key                       0                   exactly 1
``demo``               the demo key (for logs)               0                   exactly 1
``weights``            comma-joined joint names              2n + 14 (see below) exactly 1
``q_start``            comma-joined joint names              n (rad)             exactly 1
``goal_position``      frame that must reach it ('' = EE)    3 (m, world)        ≤ 1
``goal_rotation``      —                                     9 (row-major R)     ≤ 1, needs goal_position
``goal_joints``        comma-joined joint names              n (rad)             ≤ 1, not with goal_position
``sphere``             —                                     4: cx cy cz r       any
``cylinder``           —                                     8: c(3) axis(3) r h any (h = half length)
``grasp_object``       —                                     9 + 2M (see below)  ≤ 1
``duration``           —                                     1 (s, rest to rest) ≤ 1 (absent: the planner's)
``warm_trajectory``    number of rows R (= T + 1)            R·n (rad, row-major) ≤ 1
``warm_eq``            —                                     m_e                 ≤ 1, with warm_trajectory
``warm_ineq``          number of rows T                      T·m_i (row-major)   ≤ 1, with warm_trajectory
``warm_penalty``       —                                     1                   ≤ 1, with warm_trajectory
=====================  ====================================  ==================  ==========

``weights`` data: ``CostWeights.to_vector()`` — joint_velocity (n) and joint_acceleration (n) in
the label's joint order, the scalar weights in ``COST_WEIGHT_SCALARS`` order, grasp_surface (3).
``grasp_object`` data: base (3), axis (3), height, centre-of-mass height, M, profile heights (M),
profile radii (M).  ``warm_trajectory`` columns follow the joint order of ``q_start``'s label.  A
request without ``warm_trajectory`` is planned cold.  A context needs a goal or a grasp object.

Result fields
-------------
=====================  ====================================  ==================  ==========
``result``             the request key                       0                   exactly 1
``planner``            the planner id                        0                   exactly 1
``status``             ``converged``, …, or ``rejected`` /    0                   exactly 1
                       ``busy`` (the job is handed back)
``message``            free text (≤ MAX_MESSAGE_LENGTH)      0                   exactly 1
``summary``            —                                     4: success (0/1),   exactly 1
                                                             max violation, solve
                                                             time (s), dt (s)
``trajectory``         comma-joined joint names              (T+1)·n (rad)       ≤ 1
``warm_eq``            —                                     m_e                 ≤ 1, with trajectory
``warm_ineq``          number of rows T                      T·m_i               ≤ 1, with trajectory
``warm_penalty``       —                                     1                   ≤ 1, with trajectory
=====================  ====================================  ==================  ==========

The warm start of a result is its trajectory with the multipliers and penalty (the state the
planner ended in).  A failed plan still carries its trajectory when it has one.

Readers take any message with the right field names (rclpy or rosbags); builders take a
:class:`~msg_adapters.MessageTypes`.  Everything malformed raises :class:`AdapterError`.
"""

from __future__ import annotations

import array
import math
import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, TypeVar

import numpy as np

from dlmioc_ros.planning.optimizer import WarmStart
from dlmioc_ros.planning.parameters import COST_WEIGHT_SCALARS, CostWeights
from dlmioc_ros.planning.scene import (
    Cylinder,
    GraspObject,
    JointGoal,
    PlanningContext,
    PlanningError,
    PositionGoal,
    Sphere,
)
from msg_adapters.cdr import read_float64_multiarray, write_float64_multiarray
from msg_adapters.errors import (
    MAX_JOINTS,
    MAX_MARKERS,
    AdapterError,
    _check_finite,
    _float_vector,
    _get,
    _SEP,
    _joinable_names,
    _reorder,
)
from msg_adapters.types import MessageTypes

if TYPE_CHECKING:  # the learning package is not needed at run time (duck typing)
    from dlmioc_ros.learning.evaluators import PlanJob, PlanResultLike

__all__ = [
    "MAX_KEY_LENGTH",
    "MAX_MESSAGE_LENGTH",
    "MAX_PROFILE_SAMPLES",
    "MAX_RECORDS",
    "REQUEST_FIELDS",
    "RESULT_FIELDS",
    "PlanRequest",
    "RecordError",
    "RemotePlanResult",
    "check_request_key",
    "decode_plan_request",
    "decode_plan_requests",
    "decode_plan_result",
    "decode_plan_results",
    "encode_plan_request",
    "encode_plan_requests",
    "encode_plan_result",
    "encode_plan_results",
    "peek_request_key",
    "serialize_plan_requests",
    "serialize_plan_results",
]

MAX_KEY_LENGTH = 256
"""Longest request key, demo key, planner id or status accepted."""

MAX_MESSAGE_LENGTH = 1_000
"""A result message longer than this is cut."""

MAX_PROFILE_SAMPLES = 10_000
"""Most profile samples M of a grasp object in a request."""

MAX_WARM_ROWS = 1_001
"""Most rows of a warm-start trajectory (horizon ≤ 1000)."""

MAX_INEQUALITIES = 200_000
"""Most inequality rows per step of a warm start (joint limits + key points × obstacles)."""

_N_WEIGHT_EXTRA = len(COST_WEIGHT_SCALARS) + 3
MAX_RECORDS = 64
"""Most requests (or results) in one message: a dispatcher chunk (``DispatchOptions.max_batch``)."""

# Caps of a whole message: one record's worst case (labels, dims) times MAX_RECORDS; values are
# capped at 2**24 floats (128 MiB) — far above any real chunk, low enough to refuse garbage.
_MAX_DIMS = MAX_RECORDS * (2 * MAX_MARKERS + 16)
_MAX_VALUES = 2**24
_MAX_LABEL = MAX_RECORDS * (4 * MAX_KEY_LENGTH + MAX_MESSAGE_LENGTH + 64 * 3 * MAX_JOINTS)

REQUEST_FIELDS: dict[str, int | None] = {
    "request": 0,
    "demo": 0,
    "weights": None,  # 2n + 14
    "q_start": None,  # n
    "goal_position": 3,
    "goal_rotation": 9,
    "goal_joints": None,  # n
    "sphere": 4,
    "cylinder": 8,
    "grasp_object": None,  # 9 + 2M
    "duration": 1,
    "warm_trajectory": None,  # R·n
    "warm_eq": None,
    "warm_ineq": None,
    "warm_penalty": 1,
}
"""Request field name → fixed float count (``None``: depends on names / content)."""

RESULT_FIELDS: dict[str, int | None] = {
    "result": 0,
    "planner": 0,
    "status": 0,
    "message": 0,
    "summary": 4,
    "trajectory": None,
    "warm_eq": None,
    "warm_ineq": None,
    "warm_penalty": 1,
}
"""Result field name → fixed float count (``None``: depends on names / content)."""

_PLANNER_TOKEN = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")
_REQUEST_ONCE = ("request", "demo", "weights", "q_start")
_REQUEST_AT_MOST_ONCE = (
    "goal_position",
    "goal_rotation",
    "goal_joints",
    "grasp_object",
    "duration",
    "warm_trajectory",
    "warm_eq",
    "warm_ineq",
    "warm_penalty",
)
_RESULT_ONCE = ("result", "planner", "status", "message", "summary")
_RESULT_AT_MOST_ONCE = ("trajectory", "warm_eq", "warm_ineq", "warm_penalty")
_NO_META = ("goal_rotation", "sphere", "cylinder", "grasp_object", "warm_eq", "warm_penalty", "summary")
_FREE_TEXT_META = ("message",)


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
        raise AdapterError(
            f"{where} {value!r} must not contain {bad} (';', '=' and control characters are reserved)"
        )
    return value


def check_request_key(key: Any) -> str:
    """``key`` if it is a valid request key (non-empty, ≤ 256 printable characters, no ';' or '='),
    else AdapterError."""
    return _token(key, "request key")


# -- the labelled Float64MultiArray -------------------------------------------------------------


def _vec(values: Any, size: int, where: str) -> np.ndarray:
    arr = _float_vector(values, where)
    if arr.shape != (size,):
        raise AdapterError(f"{where} must have shape ({size},), got {arr.shape}")
    _check_finite(arr, where)
    return arr


def _packed(fields: list[tuple[str, np.ndarray]]) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """The ``(label, size, stride)`` dimensions and the data of a labelled array."""
    # What the builder makes, the reader must accept: check the whole-message caps here too.
    if len(fields) > _MAX_DIMS or sum(len(label) for label, _ in fields) > _MAX_LABEL:
        raise AdapterError(
            f"message would have {len(fields)} fields / too long labels, beyond the readers' caps"
        )
    if sum(int(np.size(v)) for _, v in fields) > _MAX_VALUES:
        raise AdapterError(f"message would carry more than {_MAX_VALUES} values, the readers' cap")
    dims = [(label, int(v.shape[0]), int(v.shape[0])) for label, v in fields]
    data = np.concatenate([np.ravel(v) for _, v in fields]).astype(np.float64, copy=False)
    return dims, data


def _pack(fields: list[tuple[str, np.ndarray]], types: MessageTypes) -> Any:
    dims, data = _packed(fields)
    made = [types.MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims]
    layout = types.MultiArrayLayout(dim=made, data_offset=0)
    values: Any = data
    if types.flavor == "rclpy":  # rclpy's setter copies an array.array at C speed, a numpy array element-wise
        values = array.array("d")
        values.frombytes(data.tobytes())
    return types.Float64MultiArray(layout=layout, data=values)


def _serialized(fields: list[tuple[str, np.ndarray]]) -> bytes:
    """The CDR bytes of ``_pack(fields, ...)``'s message, built without message objects."""
    return write_float64_multiarray(*_packed(fields))


@dataclass(frozen=True)
class _Field:
    name: str
    meta: str
    values: np.ndarray
    where: str
    index: int  # position among the message's dimensions
    finite: bool = False  # known to be finite (the whole message was)


def _parse(msg: Any, what: str, known: dict[str, int | None]) -> list[_Field]:
    """Every field of a labelled array (a message, or its serialized bytes from a raw
    subscription), in message order, checked against the layout and sizes."""
    if isinstance(msg, (bytes, bytearray, memoryview)):
        msg = read_float64_multiarray(msg)
    layout = _get(msg, "layout", what)
    dims = list(_get(layout, "dim", f"{what}.layout"))
    if not dims:
        raise AdapterError(f"{what} has no dimensions")
    if len(dims) > _MAX_DIMS:
        raise AdapterError(f"{what} has {len(dims)} dimensions, more than the cap of {_MAX_DIMS}")
    offset = int(_get(layout, "data_offset", f"{what}.layout"))
    if offset != 0:
        raise AdapterError(f"{what} layout.data_offset must be 0, got {offset}")
    raw = _get(msg, "data", what)
    try:  # rclpy hands float64[] as array.array: a zero-copy view, then one copy below
        data = (
            np.frombuffer(raw, dtype=np.float64)
            if not isinstance(raw, np.ndarray)
            else np.asarray(raw, dtype=np.float64)
        )
    except (TypeError, ValueError, BufferError):
        data = _float_vector(raw, f"{what} data")
    if data.ndim != 1:
        raise AdapterError(f"{what} data must be 1-D, got shape {data.shape}")
    if data.shape[0] > _MAX_VALUES:
        raise AdapterError(f"{what} data has {data.shape[0]} entries, more than the cap of {_MAX_VALUES}")
    data = data.copy()
    # One check for the whole message; only a message with NaN/inf is checked field by field
    # (per record, so that one bad record does not cost the others).
    all_finite = bool(np.isfinite(data).all())
    fields: list[_Field] = []
    cursor = 0
    label_chars = 0
    for k, dim in enumerate(dims):
        where = f"{what} dim[{k}]"
        label = _get(dim, "label", where)
        if not isinstance(label, str):
            raise AdapterError(f"{where}.label must be a string, got {type(label).__name__}")
        label_chars += len(label)
        if label_chars > _MAX_LABEL:
            raise AdapterError(f"{what} labels exceed {_MAX_LABEL} characters")
        name, _, meta = label.partition(":")
        if name not in known:
            raise AdapterError(
                f"{where}.label {label[:80]!r} names an unknown field {name!r}; known {list(known)}"
            )
        size, stride = int(_get(dim, "size", where)), int(_get(dim, "stride", where))
        if size != stride or size < 0:
            raise AdapterError(f"{where} ({name}) size {size} and stride {stride} must be equal and ≥ 0")
        if cursor + size > data.shape[0]:
            raise AdapterError(
                f"{what} dims need more than the {data.shape[0]} data values (at dim[{k}] {name})"
            )
        fields.append(_Field(name, meta, data[cursor : cursor + size], where, k, all_finite))
        cursor += size
    if cursor != data.shape[0]:
        raise AdapterError(f"{what} dims cover {cursor} values but data has {data.shape[0]}")
    return fields


def _records(fields: list[_Field], start: str, what: str) -> list[list[_Field]]:
    """The records of a message: each begins with a ``start`` field (a request or a result)."""
    if not fields or fields[0].name != start:
        raise AdapterError(f"{what} must begin with a {start!r} field")
    records: list[list[_Field]] = []
    for entry in fields:
        if entry.name == start:
            records.append([])
        records[-1].append(entry)
    return records


def _schema(
    record: list[_Field],
    what: str,
    known: dict[str, int | None],
    once: Sequence[str],
    at_most_once: Sequence[str],
) -> dict[str, list[_Field]]:
    """One record's fields by name, checked against the schema (sizes, meta, counts, finite)."""
    fields: dict[str, list[_Field]] = {name: [] for name in known}
    for entry in record:
        if entry.name in _NO_META and entry.meta:
            raise AdapterError(f"{entry.where}: field {entry.name!r} takes no meta, got {entry.meta[:80]!r}")
        fixed = known[entry.name]
        if fixed is not None and entry.values.shape[0] != fixed:
            raise AdapterError(
                f"{entry.where} ({entry.name}) must have size {fixed}, got {entry.values.shape[0]}"
            )
        if not entry.finite:
            _check_finite(entry.values, f"{entry.where} ({entry.name}) data")
        fields[entry.name].append(entry)
    for name in once:
        if len(fields[name]) != 1:
            raise AdapterError(f"{what} needs exactly one {name!r} field, got {len(fields[name])}")
    for name in at_most_once:
        if len(fields[name]) > 1:
            raise AdapterError(f"{what} has {len(fields[name])} {name!r} fields; at most one is allowed")
    return fields


@dataclass(frozen=True)
class RecordError:
    """A record of a batch message that could not be decoded.

    Attributes:
        key: its request key (``None`` if not even that could be read).
        planner_id: the planner id of a result record ('' for requests or if unreadable).
        error: what is wrong with it.
    """

    key: str | None
    planner_id: str
    error: AdapterError


_Decoded = TypeVar("_Decoded")


def _only(decoded: list[_Decoded | RecordError], kind: str) -> _Decoded:
    """The one record of a one-record message (``kind``: request or result), or its AdapterError."""
    if len(decoded) != 1:
        raise AdapterError(f"plan {kind} message holds {len(decoded)} {kind}s, expected 1")
    if isinstance(decoded[0], RecordError):
        raise decoded[0].error
    return decoded[0]


def _decode_records(
    msg: Any, kind: str, known: dict[str, int | None], decode: Callable[[list[_Field]], _Decoded]
) -> list[_Decoded | RecordError]:
    """Every record of a ``plan <kind>`` message decoded; one that fails becomes a RecordError
    with its key and planner id (results only) when they are readable."""
    what = f"plan {kind}"
    out: list[_Decoded | RecordError] = []
    for record in _records(_parse(msg, what, known), kind, what):
        try:
            out.append(decode(record))
        except AdapterError as err:
            planner = next((e.meta for e in record if e.name == "planner"), "")  # requests have none
            out.append(
                RecordError(_record_key(record), planner if _PLANNER_TOKEN.match(planner) else "", err)
            )
    return out


def _record_key(record: list[_Field]) -> str | None:
    try:
        return check_request_key(record[0].meta)
    except AdapterError:
        return None


def _label_names(meta: str, where: str, maximum: int) -> list[str]:
    if not meta:
        raise AdapterError(f"{where} must list the names after ':'")
    cached = _LABEL_CACHE.get((meta, maximum))
    if cached is None:
        cached = tuple(_joinable_names([part.strip() for part in meta.split(_SEP)], where, maximum=maximum))
        if len(_LABEL_CACHE) < 256:  # every record of a run repeats the same joint label
            _LABEL_CACHE[(meta, maximum)] = cached
    return list(cached)


_LABEL_CACHE: dict[tuple[str, int], tuple[str, ...]] = {}


def _rows(meta: str, where: str, maximum: int) -> int:
    try:
        rows = int(meta)
    except ValueError as err:
        raise AdapterError(f"{where} meta must be the number of rows, got {meta[:40]!r}") from err
    if not 1 <= rows <= maximum or str(rows) != meta:
        raise AdapterError(f"{where} row count must be an integer in [1, {maximum}], got {meta[:40]!r}")
    return rows


def _warm_fields(warm: WarmStart, n: int) -> list[tuple[str, np.ndarray]]:
    trajectory = np.asarray(warm.trajectory, dtype=np.float64)
    ineq = np.asarray(warm.ineq_multipliers, dtype=np.float64)
    if trajectory.ndim != 2 or trajectory.shape[1] != n or not 1 <= trajectory.shape[0] <= MAX_WARM_ROWS:
        raise AdapterError(
            f"WarmStart.trajectory must have shape (R, {n}) with R ≤ {MAX_WARM_ROWS}, got {trajectory.shape}"
        )
    if ineq.ndim != 2 or ineq.shape[0] < 1:
        raise AdapterError(f"WarmStart.ineq_multipliers must have shape (T, m_i), got {ineq.shape}")
    eq = np.asarray(warm.eq_multipliers, dtype=np.float64).ravel()
    if ineq.shape[0] != trajectory.shape[0] - 1:
        raise AdapterError(
            f"WarmStart.ineq_multipliers has {ineq.shape[0]} rows for a trajectory of {trajectory.shape[0]} "
            "(needs T and T + 1)"
        )
    for where, arr in (
        ("WarmStart.trajectory", trajectory),
        ("WarmStart.eq_multipliers", eq),
        ("WarmStart.ineq_multipliers", ineq),
        ("WarmStart.penalty", np.array([warm.penalty], dtype=float)),
    ):
        _check_finite(arr, where)
    if not float(warm.penalty) > 0:
        raise AdapterError(f"WarmStart.penalty must be > 0, got {warm.penalty!r}")
    return [
        (f"warm_trajectory:{trajectory.shape[0]}", trajectory.ravel()),
        ("warm_eq", eq),
        (f"warm_ineq:{ineq.shape[0]}", ineq.ravel()),
        ("warm_penalty", np.array([float(warm.penalty)])),
    ]


def _read_warm(fields: dict[str, list[_Field]], trajectory: np.ndarray, what: str) -> WarmStart:
    """The warm start of a message whose trajectory is already decoded (rows × n, reader order)."""
    missing = [name for name in ("warm_eq", "warm_ineq", "warm_penalty") if not fields[name]]
    if missing:
        raise AdapterError(f"{what} has a trajectory but lacks {missing} of its warm start")
    ineq_field = fields["warm_ineq"][0]
    rows = _rows(ineq_field.meta, f"{ineq_field.where} (warm_ineq)", MAX_WARM_ROWS)
    if ineq_field.values.shape[0] % rows or ineq_field.values.shape[0] // rows > MAX_INEQUALITIES:
        raise AdapterError(
            f"{ineq_field.where} (warm_ineq) has {ineq_field.values.shape[0]} values, "
            f"not {rows} rows of ≤ {MAX_INEQUALITIES}"
        )
    if rows != trajectory.shape[0] - 1:
        raise AdapterError(
            f"{ineq_field.where} (warm_ineq) has {rows} rows for a trajectory of {trajectory.shape[0]} "
            "(needs T and T + 1)"
        )
    penalty = float(fields["warm_penalty"][0].values[0])
    if not penalty > 0:
        raise AdapterError(f"{what} warm_penalty must be > 0, got {penalty!r}")
    return WarmStart(
        trajectory=trajectory,
        eq_multipliers=fields["warm_eq"][0].values.copy(),
        ineq_multipliers=ineq_field.values.reshape(rows, -1).copy(),
        penalty=penalty,
    )


def _joint_values(entry: _Field, wanted: list[str]) -> np.ndarray:
    got = _label_names(entry.meta, f"{entry.where} ({entry.name}) label", MAX_JOINTS)
    if entry.values.shape[0] != len(got):
        raise AdapterError(
            f"{entry.where} ({entry.name}) has {entry.values.shape[0]} values for {len(got)} joint names"
        )
    return _reorder(entry.values, got, wanted, f"{entry.where} ({entry.name}) label")


def _joint_matrix(entry: _Field, got: list[str], wanted: list[str]) -> np.ndarray:
    """A row-major (R, n) field whose columns follow ``got``, reordered to ``wanted``."""
    rows = entry.values.shape[0] // len(got) if got else 0
    if rows < 1 or rows * len(got) != entry.values.shape[0] or rows > MAX_WARM_ROWS:
        raise AdapterError(
            f"{entry.where} ({entry.name}) has {entry.values.shape[0]} values, not rows of {len(got)} joints"
        )
    matrix = entry.values.reshape(rows, len(got))
    if got == wanted:
        return matrix.copy()
    position = {name: i for i, name in enumerate(got)}
    return matrix[:, [position[name] for name in wanted]].copy()


# -- requests ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlanRequest:
    """A decoded evaluation request.

    Attributes:
        key: the request key.
        demo_key: the demo the job plans (for logs; '' if none).
        weights: raw cost weights, reader's joint order.
        context: the planning context γ, reader's joint order.
        warm_start: the initialization, or ``None`` = cold.
    """

    key: str
    demo_key: str
    weights: CostWeights
    context: PlanningContext
    warm_start: WarmStart | None


def encode_plan_request(
    job: "PlanJob", request_key: str, joint_names: Sequence[str], types: MessageTypes
) -> Any:
    """The ``Float64MultiArray`` request of one plan job (schema in the module docstring); see
    :func:`encode_plan_requests` for several jobs in one message."""
    return encode_plan_requests([(request_key, job)], joint_names, types)


def encode_plan_requests(
    requests: Sequence[tuple[str, "PlanJob"]], joint_names: Sequence[str], types: MessageTypes
) -> Any:
    """One ``Float64MultiArray`` carrying ``(request key, job)`` records back to back.

    A planner answers such a message with one result message holding a record per request.
    """
    return _pack(_requests_fields(requests, joint_names), types)


def serialize_plan_requests(requests: Sequence[tuple[str, "PlanJob"]], joint_names: Sequence[str]) -> bytes:
    """The serialized (CDR) bytes of :func:`encode_plan_requests`'s message, for
    ``Publisher.publish(bytes)``: the same wire message without building message objects."""
    return _serialized(_requests_fields(requests, joint_names))


def _requests_fields(
    requests: Sequence[tuple[str, "PlanJob"]], joint_names: Sequence[str]
) -> list[tuple[str, np.ndarray]]:
    j_names = _joinable_names(joint_names, "joint_names", maximum=MAX_JOINTS)
    if not 1 <= len(requests) <= MAX_RECORDS:
        raise AdapterError(f"a plan request message holds 1..{MAX_RECORDS} requests, got {len(requests)}")
    fields: list[tuple[str, np.ndarray]] = []
    for key, job in requests:
        fields.extend(_request_fields(job, key, j_names))
    return fields


def _request_fields(job: "PlanJob", request_key: str, j_names: list[str]) -> list[tuple[str, np.ndarray]]:
    """The fields of one request record (schema in the module docstring).

    Args:
        job: the job; its ``demo_key``, ``weights``, ``context`` and ``warm_start`` are sent
            (``theta`` is not: the weights are what the plan depends on).
        request_key: correlation key, echoed in the result.
        joint_names: the n joint names, in the order of the context's and weights' joint arrays.
        types: message classes.
    """
    key = check_request_key(request_key)
    demo = _token(job.demo_key, "PlanJob.demo_key", allow_empty=True)
    context = job.context
    if not isinstance(context, PlanningContext):
        raise AdapterError(f"PlanJob.context must be a PlanningContext, got {type(context).__name__}")
    n = len(j_names)
    label = _SEP.join(j_names)
    weights = job.weights
    if not isinstance(weights, CostWeights) or weights.joint_velocity.shape != (n,):
        raise AdapterError(f"PlanJob.weights must be CostWeights for {n} joints")
    fields: list[tuple[str, np.ndarray]] = [
        (f"request:{key}", np.zeros(0)),
        (f"demo:{demo}", np.zeros(0)),
        (f"weights:{label}", _vec(weights.to_vector(), 2 * n + _N_WEIGHT_EXTRA, "PlanJob.weights")),
    ]
    fields += _ENCODED.fields(context, label, lambda: _context_fields(context, j_names, label))
    if job.warm_start is not None:
        warm = job.warm_start
        fields += _ENCODED.fields(warm, n, lambda: _warm_fields(warm, n))
    return fields


class _EncodedFields:
    """The fields of contexts and warm starts met again, by identity.

    A generation sends each demo's context, and its warm start, with every candidate: ~12 times.
    Both are frozen dataclasses; the context's arrays are read-only, the warm start's are not but
    nothing changes them after the solve that made them (an in-place change would go out stale).
    An entry holds its object, so the id cannot be reused while the entry lives.  Bounded: the
    oldest entry goes when it is full (2048: two entries per demo and generation)."""

    def __init__(self, size: int = 2048) -> None:
        self._size = size
        self._lock = threading.Lock()
        self._items: dict[tuple[int, object], tuple[object, list[tuple[str, np.ndarray]]]] = {}

    def fields(
        self, obj: object, variant: object, make: Callable[[], list[tuple[str, np.ndarray]]]
    ) -> list[tuple[str, np.ndarray]]:
        key = (id(obj), variant)
        hit = self._items.get(key)
        if hit is not None and hit[0] is obj:
            return hit[1]
        made = make()
        with self._lock:  # encoders in several threads (two evaluators in one process)
            if len(self._items) >= self._size:
                self._items.pop(next(iter(self._items)), None)  # the oldest (dicts keep insertion order)
            self._items[key] = (obj, made)
        return made


_ENCODED = _EncodedFields()


def _context_fields(context: PlanningContext, j_names: list[str], label: str) -> list[tuple[str, np.ndarray]]:
    """The context's fields of a request record: start, goal, obstacles, grasp object, duration."""
    n = len(j_names)
    fields: list[tuple[str, np.ndarray]] = [
        (f"q_start:{label}", _vec(context.q_start, n, "PlanJob.context.q_start")),
    ]
    goal = context.goal
    if isinstance(goal, PositionGoal):
        frame = "" if goal.frame is None else _token(goal.frame, "PositionGoal.frame")
        fields.append((f"goal_position:{frame}", np.asarray(goal.position, dtype=np.float64)))
        if goal.orientation is not None:
            fields.append(("goal_rotation", np.asarray(goal.orientation, dtype=np.float64).ravel()))
    elif isinstance(goal, JointGoal):
        fields.append((f"goal_joints:{label}", _vec(goal.positions, n, "JointGoal.positions")))
    if len(context.obstacles) > MAX_MARKERS:
        raise AdapterError(
            f"PlanJob.context has {len(context.obstacles)} obstacles, more than the cap of {MAX_MARKERS}"
        )
    for obstacle in context.obstacles:
        if isinstance(obstacle, Sphere):
            fields.append(("sphere", np.r_[obstacle.center, obstacle.radius]))
        else:
            fields.append(
                ("cylinder", np.r_[obstacle.center, obstacle.axis, obstacle.radius, obstacle.half_length])
            )
    grasp = context.grasp_object
    if grasp is not None:
        m = grasp.profile_heights.shape[0]
        if m > MAX_PROFILE_SAMPLES:
            raise AdapterError(
                f"GraspObject has {m} profile samples, more than the cap of {MAX_PROFILE_SAMPLES}"
            )
        values = np.r_[
            grasp.base,
            grasp.axis,
            grasp.height,
            grasp.center_of_mass_height,
            m,
            grasp.profile_heights,
            grasp.profile_radii,
        ]
        fields.append(("grasp_object", values))
    if context.duration is not None:
        fields.append(("duration", np.array([context.duration], dtype=np.float64)))
    return fields


def decode_plan_request(msg: Any, joint_names: Sequence[str]) -> PlanRequest:
    """The :class:`PlanRequest` of a one-request message (see :func:`decode_plan_requests`)."""
    return _only(decode_plan_requests(msg, joint_names), "request")


def decode_plan_requests(msg: Any, joint_names: Sequence[str]) -> list[PlanRequest | RecordError]:
    """Every request of a message, joints in ``joint_names`` order; a record that cannot be
    decoded becomes a :class:`RecordError` (with its key when readable), the others still count.

    Raises:
        AdapterError: the message as a whole is malformed (layout, sizes, caps, unknown fields,
            no leading ``request`` field).
    """
    j_wanted = _joinable_names(joint_names, "joint_names", maximum=MAX_JOINTS)
    return _decode_records(
        msg, "request", REQUEST_FIELDS, lambda record: _decode_request_record(record, j_wanted)
    )


def _decode_request_record(record: list[_Field], j_wanted: list[str]) -> PlanRequest:
    """One request record.

    Raises:
        AdapterError: an unknown field, a field missing or repeated, sizes/strides disagreeing
            with the data or the names, another joint name set, NaN/inf, more dimensions or
            values than the caps, or values that make no valid context (a negative radius, a
            zero axis, a rotation without a position goal, no goal and no grasp object).
    """
    n = len(j_wanted)
    fields = _schema(record, "plan request", REQUEST_FIELDS, _REQUEST_ONCE, _REQUEST_AT_MOST_ONCE)
    if fields["goal_rotation"] and not fields["goal_position"]:
        raise AdapterError("plan request has goal_rotation without goal_position")
    if fields["goal_position"] and fields["goal_joints"]:
        raise AdapterError("plan request has both goal_position and goal_joints")
    key = check_request_key(fields["request"][0].meta)
    demo = _token(fields["demo"][0].meta, "plan request demo key", allow_empty=True)

    entry = fields["weights"][0]
    got = _label_names(entry.meta, f"{entry.where} (weights) label", MAX_JOINTS)
    if entry.values.shape[0] != 2 * len(got) + _N_WEIGHT_EXTRA:
        raise AdapterError(
            f"{entry.where} (weights) has {entry.values.shape[0]} values; "
            f"{len(got)} joints need {2 * len(got) + _N_WEIGHT_EXTRA}"
        )
    m = len(got)
    velocity = _reorder(entry.values[:m], got, j_wanted, f"{entry.where} (weights) label")
    acceleration = _reorder(entry.values[m : 2 * m], got, j_wanted, f"{entry.where} (weights) label")
    try:
        weights = CostWeights.from_vector(np.r_[velocity, acceleration, entry.values[2 * m :]])
        q_entry = fields["q_start"][0]
        q_start = _joint_values(q_entry, j_wanted)
        goal: PositionGoal | JointGoal | None = None
        if fields["goal_position"]:
            position = fields["goal_position"][0]
            frame = _token(position.meta, "goal_position frame", allow_empty=True)
            rotation = (
                fields["goal_rotation"][0].values.reshape(3, 3).copy() if fields["goal_rotation"] else None
            )
            goal = PositionGoal(position=position.values.copy(), frame=frame or None, orientation=rotation)
        elif fields["goal_joints"]:
            goal = JointGoal(positions=_joint_values(fields["goal_joints"][0], j_wanted))
        placed: list[tuple[int, Sphere | Cylinder]] = []  # the message's order, spheres and cylinders mixed
        for entry in fields["sphere"]:
            placed.append(
                (entry.index, Sphere(center=entry.values[:3].copy(), radius=float(entry.values[3])))
            )
        for entry in fields["cylinder"]:
            v = entry.values
            placed.append(
                (
                    entry.index,
                    Cylinder(
                        center=v[:3].copy(), axis=v[3:6].copy(), radius=float(v[6]), half_length=float(v[7])
                    ),
                )
            )
        obstacles = [obstacle for _, obstacle in sorted(placed, key=lambda item: item[0])]
        grasp = _grasp_object(fields["grasp_object"][0]) if fields["grasp_object"] else None
        duration = float(fields["duration"][0].values[0]) if fields["duration"] else None
        context = PlanningContext(
            q_start=q_start, goal=goal, obstacles=tuple(obstacles), grasp_object=grasp, duration=duration
        )
        warm = None
        if fields["warm_trajectory"]:
            t_entry = fields["warm_trajectory"][0]
            rows = _rows(t_entry.meta, f"{t_entry.where} (warm_trajectory)", MAX_WARM_ROWS)
            q_names = _label_names(q_entry.meta, f"{q_entry.where} (q_start) label", MAX_JOINTS)
            if t_entry.values.shape[0] != rows * n:
                raise AdapterError(
                    f"{t_entry.where} (warm_trajectory) has {t_entry.values.shape[0]} values for {rows} "
                    f"rows of {n} joints"
                )
            warm = _read_warm(fields, _joint_matrix(t_entry, q_names, j_wanted), "plan request")
        elif fields["warm_eq"] or fields["warm_ineq"] or fields["warm_penalty"]:
            raise AdapterError("plan request has warm-start multipliers without warm_trajectory")
    except PlanningError as err:
        raise AdapterError(f"plan request {key!r} makes no valid planning context: {err}") from err
    return PlanRequest(key, demo, weights, context, warm)


def peek_request_key(msg: Any, *, field: str = "request") -> str | None:
    """The request key of a (possibly malformed) request, or ``None`` if it has no valid one.

    Lets a planner answer a request it cannot decode with a ``rejected`` result instead of
    leaving the tuner to time out; with ``field="result"`` the key a malformed result answers.
    """
    prefix = f"{field}:"
    try:
        if isinstance(msg, (bytes, bytearray, memoryview)):
            msg = read_float64_multiarray(msg)
        dims = list(msg.layout.dim)
    except (AdapterError, AttributeError, TypeError):
        return None
    for dim in dims[:_MAX_DIMS]:
        label = getattr(dim, "label", None)
        if isinstance(label, str) and label.startswith(prefix):
            try:
                return check_request_key(label[len(prefix) :])
            except AdapterError:
                return None
    return None


def _grasp_object(entry: _Field) -> GraspObject:
    values, where = entry.values, entry.where
    if values.shape[0] < 9:
        raise AdapterError(f"{where} (grasp_object) needs at least 9 values, got {values.shape[0]}")
    m_value = float(values[8])
    m = int(m_value)
    if m != m_value or not 0 <= m <= MAX_PROFILE_SAMPLES:
        raise AdapterError(
            f"{where} (grasp_object) profile size M must be an integer in [0, {MAX_PROFILE_SAMPLES}], "
            f"got {m_value!r}"
        )
    if values.shape[0] != 9 + 2 * m:
        raise AdapterError(
            f"{where} (grasp_object) has {values.shape[0]} values; with M = {m} it needs {9 + 2 * m}"
        )
    return GraspObject(
        base=values[0:3].copy(),
        axis=values[3:6].copy(),
        height=float(values[6]),
        center_of_mass_height=float(values[7]),
        profile_heights=values[9 : 9 + m].copy(),
        profile_radii=values[9 + m :].copy(),
    )


# -- results -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class RemotePlanResult:
    """A plan result received from a planner node (satisfies ``learning.PlanResultLike``).

    Attributes:
        trajectory: (T+1, n) joint positions in rad (read-only), reader's joint order, or ``None``.
        dt: time step in s (NaN without a trajectory).
        success: the planner judged the plan successful.
        status: the planner's status (``converged``, ``unreachable_goal``, ``exception``, …, or
            ``rejected`` / ``busy`` for a job handed back).
        message: the planner's explanation (cut to ``MAX_MESSAGE_LENGTH``).
        max_violation: worst constraint violation (inf if unknown).
        solve_time: seconds the planner spent solving.
        warm_start: the state the solve ended in (trajectory, multipliers, penalty), or ``None``.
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
    warm_start: WarmStart | None = None
    request_key: str = ""
    planner_id: str = ""


def _message_text(message: Any) -> str:
    text = message if isinstance(message, str) else str(message)
    return "".join(c if c.isprintable() else " " for c in text[:MAX_MESSAGE_LENGTH])


def encode_plan_result(
    result: "PlanResultLike",
    request_key: str,
    planner_id: str,
    joint_names: Sequence[str],
    types: MessageTypes,
) -> Any:
    """The ``Float64MultiArray`` result of one solve; see :func:`encode_plan_results`."""
    return encode_plan_results([(request_key, result)], planner_id, joint_names, types)


def encode_plan_results(
    results: Sequence[tuple[str, "PlanResultLike"]],
    planner_id: str,
    joint_names: Sequence[str],
    types: MessageTypes,
) -> Any:
    """One ``Float64MultiArray`` with a ``(request key, result)`` record per solve
    (``planning.PlanResult`` or ``learning.FailedPlan``), back to back."""
    return _pack(_results_fields(results, planner_id, joint_names), types)


def serialize_plan_results(
    results: Sequence[tuple[str, "PlanResultLike"]], planner_id: str, joint_names: Sequence[str]
) -> bytes:
    """The serialized (CDR) bytes of :func:`encode_plan_results`'s message (see
    :func:`serialize_plan_requests`)."""
    return _serialized(_results_fields(results, planner_id, joint_names))


def _results_fields(
    results: Sequence[tuple[str, "PlanResultLike"]], planner_id: str, joint_names: Sequence[str]
) -> list[tuple[str, np.ndarray]]:
    names = _joinable_names(joint_names, "joint_names", maximum=MAX_JOINTS)
    if not 1 <= len(results) <= MAX_RECORDS:
        raise AdapterError(f"a plan result message holds 1..{MAX_RECORDS} results, got {len(results)}")
    fields: list[tuple[str, np.ndarray]] = []
    for key, result in results:
        fields.extend(_result_fields(result, key, planner_id, names))
    return fields


def _result_fields(
    result: "PlanResultLike", request_key: str, planner_id: str, names: list[str]
) -> list[tuple[str, np.ndarray]]:
    """The fields of one result record.

    Raises:
        AdapterError: a bad key / planner id / status, or a trajectory that is not (N, n) finite
            with a finite dt > 0 (the planner should send such a plan without trajectory).
    """
    key = check_request_key(request_key)
    status = _token(result.status, "status")
    planner = _token(planner_id, "planner id")
    dt = float(result.dt)
    trajectory = result.trajectory
    violation = float(result.max_violation)
    solve_time = float(result.solve_time)
    if math.isnan(violation) or violation < 0 or not (math.isfinite(solve_time) and solve_time >= 0):
        raise AdapterError(
            f"result max_violation must be ≥ 0 and solve_time finite ≥ 0, got {violation!r}, {solve_time!r}"
        )
    fields: list[tuple[str, np.ndarray]] = [
        (f"result:{key}", np.zeros(0)),
        (f"planner:{planner}", np.zeros(0)),
        (f"status:{status}", np.zeros(0)),
        (f"message:{_message_text(result.message)}", np.zeros(0)),
        # inf violation travels as the largest float (data must be finite)
        (
            "summary",
            np.array(
                [
                    1.0 if result.success else 0.0,
                    min(violation, np.finfo(float).max),
                    solve_time,
                    dt if math.isfinite(dt) else 0.0,
                ]
            ),
        ),
    ]
    if trajectory is not None:
        q = np.asarray(trajectory, dtype=np.float64)
        if q.ndim != 2 or q.shape[1] != len(names) or not 1 <= q.shape[0] <= MAX_WARM_ROWS:
            raise AdapterError(f"result trajectory must have shape (N, {len(names)}), got {q.shape}")
        _check_finite(q, "result trajectory", names)
        if not (math.isfinite(dt) and dt > 0):
            raise AdapterError(f"result dt must be finite and > 0 with a trajectory, got {dt!r}")
        fields.append((f"trajectory:{_SEP.join(names)}", q.ravel()))
        warm = getattr(result, "warm_start", None)
        if warm is not None:
            fields.extend(_warm_fields(warm, len(names))[1:])  # the warm trajectory is the trajectory
    elif result.success:
        raise AdapterError("a successful result needs its trajectory")
    return fields


def decode_plan_result(msg: Any, joint_names: Sequence[str]) -> RemotePlanResult:
    """The :class:`RemotePlanResult` of a one-result message (see :func:`decode_plan_results`)."""
    return _only(decode_plan_results(msg, joint_names), "result")


def decode_plan_results(msg: Any, joint_names: Sequence[str]) -> list[RemotePlanResult | RecordError]:
    """Every result of a message, joints reordered to ``joint_names``; a record that cannot be
    decoded becomes a :class:`RecordError` (with its key and planner when readable).

    Raises:
        AdapterError: the message as a whole is malformed.
    """
    wanted = _joinable_names(joint_names, "joint_names", maximum=MAX_JOINTS)
    return _decode_records(msg, "result", RESULT_FIELDS, lambda record: _decode_result_record(record, wanted))


def _decode_result_record(record: list[_Field], wanted: list[str]) -> RemotePlanResult:
    """One result record.

    Raises:
        AdapterError: a malformed field, joint names of another arm, NaN/inf, a claimed success
            without trajectory, or a warm start that does not fit.
    """
    fields = _schema(record, "plan result", RESULT_FIELDS, _RESULT_ONCE, _RESULT_AT_MOST_ONCE)
    key = check_request_key(fields["result"][0].meta)
    planner = _token(fields["planner"][0].meta, "plan result planner")
    status = _token(fields["status"][0].meta, "plan result status")
    message = fields["message"][0].meta
    success_value, violation, solve_time, dt = (float(v) for v in fields["summary"][0].values)
    if success_value not in (0.0, 1.0):
        raise AdapterError(f"plan result {key!r} success must be 0 or 1, got {success_value!r}")
    if violation < 0 or solve_time < 0:
        raise AdapterError(
            f"plan result {key!r} violation and solve time must be ≥ 0, got {violation!r}, {solve_time!r}"
        )
    if violation == np.finfo(float).max:
        violation = math.inf
    trajectory = None
    warm = None
    if fields["trajectory"]:
        entry = fields["trajectory"][0]
        got = _label_names(entry.meta, f"{entry.where} (trajectory) label", MAX_JOINTS)
        _reorder(np.zeros(len(got)), got, wanted, f"{entry.where} (trajectory) label")  # same joint set
        trajectory = _joint_matrix(entry, got, wanted)
        if not dt > 0:
            raise AdapterError(f"plan result {key!r} has a trajectory but dt {dt!r}")
        if fields["warm_eq"] or fields["warm_ineq"] or fields["warm_penalty"]:
            warm = _read_warm(fields, trajectory.copy(), f"plan result {key!r}")
        trajectory.setflags(write=False)
    else:
        if success_value == 1.0:
            raise AdapterError(f"plan result {key!r} claims success but carries no trajectory")
        if fields["warm_eq"] or fields["warm_ineq"] or fields["warm_penalty"]:
            raise AdapterError(f"plan result {key!r} has warm-start multipliers without a trajectory")
        dt = math.nan
    return RemotePlanResult(
        trajectory=trajectory,
        dt=dt,
        success=success_value == 1.0,
        status=status,
        message=message,
        max_violation=violation,
        solve_time=solve_time,
        warm_start=warm,
        request_key=key,
        planner_id=planner,
    )
