"""sensor_msgs/JointState and trajectory_msgs/JointTrajectory ↔ numpy, mapped by joint name.

Joint values are radians (prismatic joints: metres) in the order of the ``joint_names`` passed in,
normally ``ArmModel.joint_names``; the order inside a message never matters, only the names.
Times are seconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from msg_adapters.errors import (
    MAX_JOINTS,
    MAX_POINTS,
    AdapterError,
    _check_count,
    _check_finite,
    _float_array,
    _float_vector,
    _get,
    _names,
    _preview,
)
from msg_adapters.stamps import Stamp, duration_to_seconds, make_header, seconds_to_duration
from msg_adapters.types import MessageTypes

__all__ = [
    "check_joint_limits",
    "joint_state_positions",
    "joint_trajectory_arrays",
    "positions_to_joint_state",
    "trajectory_to_joint_trajectory",
]


def _column_index(
    msg_names: list[str], joint_names: Sequence[str], where: str, *, allow_extra: bool
) -> np.ndarray:
    """Index into the message arrays of every wanted joint, in ``joint_names`` order."""
    wanted = _names(joint_names, "joint_names (requested)", maximum=MAX_JOINTS)
    position = {name: i for i, name in enumerate(msg_names)}
    missing = [name for name in wanted if name not in position]
    if missing:
        raise AdapterError(
            f"{where} lacks joints {missing}; it has {_preview(msg_names)}, "
            f"the model needs {_preview(wanted)}"
        )
    if not allow_extra:
        extra = sorted(set(msg_names) - set(wanted))
        if extra:
            raise AdapterError(
                f"{where} has joints {extra} that the model does not know (model joints {_preview(wanted)}); "
                "pass allow_extra=True to ignore them"
            )
    return np.array([position[name] for name in wanted], dtype=np.intp)


def joint_state_positions(msg: Any, joint_names: Sequence[str], *, allow_extra: bool = True) -> np.ndarray:
    """Joint positions of a ``sensor_msgs/JointState``, reordered to ``joint_names``.

    Args:
        msg: JointState (rclpy or rosbags); ``position`` must have one entry per ``name``;
            ``velocity``/``effort`` must be empty or the same length.
        joint_names: the n wanted joints (model order).
        allow_extra: accept joints not in ``joint_names`` (a gripper, a mobile base) and ignore
            them, NaN included.  With ``False`` they raise.

    Returns:
        (n,) float64 positions in rad (m for prismatic joints).

    Raises:
        AdapterError: missing/duplicate/unknown names, length mismatch, NaN/inf in a wanted joint.
    """
    names = _names(_get(msg, "name", "JointState"), "JointState.name", maximum=MAX_JOINTS)
    position = _float_vector(_get(msg, "position", "JointState"), "JointState.position", max_len=MAX_JOINTS)
    if position.shape[0] != len(names):
        raise AdapterError(
            f"JointState.position has shape {position.shape} but JointState.name has {len(names)} joints "
            f"{_preview(names)}"
        )
    for field in ("velocity", "effort"):
        values = _float_vector(_get(msg, field, "JointState"), f"JointState.{field}", max_len=MAX_JOINTS)
        if values.shape[0] not in (0, len(names)):
            raise AdapterError(
                f"JointState.{field} has shape {values.shape}; it must be empty or match the "
                f"{len(names)} names {_preview(names)}"
            )
    index = _column_index(names, joint_names, "JointState.name", allow_extra=allow_extra)
    out = position[index]
    _check_finite(out, "JointState.position", labels=list(joint_names))
    return out


def joint_trajectory_arrays(
    msg: Any, joint_names: Sequence[str], *, allow_extra: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Times and positions of a ``trajectory_msgs/JointTrajectory``, columns in ``joint_names`` order.

    Args:
        msg: JointTrajectory (rclpy or rosbags) with 1..MAX_POINTS points; each point's
            ``positions`` has one entry per ``joint_names`` of the message, ``velocities`` /
            ``accelerations`` / ``effort`` are empty or the same length; ``time_from_start`` ≥ 0
            and strictly increasing.  ``header.stamp`` is ignored (times are relative).
        joint_names: the n wanted joints (model order).
        allow_extra: ignore joints the model does not have (default: they raise, as a trajectory
            for another robot should not be executed by this one).

    Returns:
        ``(times, positions)``: (N,) seconds from start and (N, n) positions in rad.

    Raises:
        AdapterError: name problems, ragged or empty points, NaN/inf, non-increasing times.
    """
    names = _names(
        _get(msg, "joint_names", "JointTrajectory"), "JointTrajectory.joint_names", maximum=MAX_JOINTS
    )
    index = _column_index(names, joint_names, "JointTrajectory.joint_names", allow_extra=allow_extra)
    points = list(_get(msg, "points", "JointTrajectory"))
    _check_count(len(points), "JointTrajectory.points", MAX_POINTS)
    n_msg = len(names)
    rows = np.empty((len(points), n_msg), dtype=np.float64)
    times = np.empty(len(points), dtype=np.float64)
    for k, point in enumerate(points):
        where = f"JointTrajectory.points[{k}]"
        row = _float_vector(_get(point, "positions", where), f"{where}.positions", max_len=MAX_JOINTS)
        if row.shape[0] != n_msg:
            raise AdapterError(
                f"{where}.positions has shape {row.shape}, expected ({n_msg},) for joint_names "
                f"{_preview(names)}"
            )
        for field in ("velocities", "accelerations", "effort"):
            size = _float_vector(_get(point, field, where), f"{where}.{field}", max_len=MAX_JOINTS).shape[0]
            if size not in (0, n_msg):
                raise AdapterError(f"{where}.{field} has {size} entries; it must be empty or {n_msg}")
        rows[k] = row
        times[k] = duration_to_seconds(
            _get(point, "time_from_start", where), where=f"{where}.time_from_start"
        )
    positions = rows[:, index]
    _check_finite(positions, "JointTrajectory positions", labels=list(joint_names))
    if times[0] < 0:
        raise AdapterError(
            f"JointTrajectory.points[0].time_from_start must be ≥ 0, got {float(times[0])!r} s"
        )
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise AdapterError(
            f"JointTrajectory time_from_start must increase strictly: points[{k}] at {float(times[k])!r} s "
            f"follows points[{k - 1}] at {float(times[k - 1])!r} s"
        )
    return times, positions


def check_joint_limits(
    positions: np.ndarray,
    joint_names: Sequence[str],
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    tolerance: float = 0.0,
    where: str = "positions",
) -> None:
    """AdapterError naming the joints whose (n,) or (N, n) ``positions`` leave [lower, upper] ± tolerance.

    ``lower``/``upper`` are (n,) limits in ``joint_names`` order (``ArmModel.lower/upper``).
    """
    q = np.asarray(positions, dtype=np.float64)
    lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    n = len(joint_names)
    if q.shape[-1:] != (n,) or lo.shape != (n,) or hi.shape != (n,):
        raise AdapterError(
            f"{where} shape {q.shape}, lower {lo.shape}, upper {hi.shape} do not match {n} joint names"
        )
    bad = np.any((q < lo - tolerance) | (q > hi + tolerance), axis=tuple(range(q.ndim - 1)))
    if np.any(bad):
        names = [joint_names[i] for i in np.flatnonzero(bad)]
        raise AdapterError(f"{where} leave the joint limits (tolerance {tolerance}) for joints {names}")


def _timing(timing: float | np.ndarray, count: int) -> np.ndarray:
    """(N,) times in seconds from a step ``dt`` > 0 (times k·dt) or from explicit times."""
    if np.ndim(timing) == 0:
        try:
            dt = float(timing)  # type: ignore[arg-type]
        except (TypeError, ValueError) as err:
            raise AdapterError(f"dt must be a number of seconds, got {timing!r}") from err
        if not (np.isfinite(dt) and dt > 0):
            raise AdapterError(f"dt must be finite and > 0 s, got {dt!r}")
        return dt * np.arange(count, dtype=np.float64)
    times = _float_vector(timing, "times", max_len=MAX_POINTS)
    if times.shape != (count,):
        raise AdapterError(f"times has shape {times.shape}, positions have {count} rows")
    _check_finite(times, "times")
    if times[0] < 0:
        raise AdapterError(f"times[0] must be ≥ 0 s, got {float(times[0])!r}")
    if np.any(np.diff(times) <= 0):
        k = int(np.argmax(np.diff(times) <= 0)) + 1
        raise AdapterError(
            f"times must increase strictly: times[{k}] = {float(times[k])!r} ≤ times[{k - 1}] = "
            f"{float(times[k - 1])!r}"
        )
    return times


def _derivatives(q: np.ndarray, t: np.ndarray, *, rest_ends: bool) -> tuple[np.ndarray, np.ndarray]:
    """Finite-difference velocities and accelerations of (N, n) ``q`` sampled at (N,) ``t``.

    Interior points: the second-order central differences for non-uniform steps (h₋ before,
    h₊ after)  v = (h₋² Δ₊ + h₊² Δ₋) / (h₋ h₊ (h₋ + h₊))  with Δ₊ = q_{k+1} − q_k, Δ₋ = q_k − q_{k−1},
    and  a = 2 (Δ₊/h₊ − Δ₋/h₋) / (h₋ + h₊).  Ends: zero with ``rest_ends`` (rest-to-rest motion,
    the optimizer's padding q_{−1} = q_0, q_{T+1} = q_T), else one-sided differences (velocity)
    and the neighbouring interior acceleration.
    """
    vel = np.zeros_like(q)
    acc = np.zeros_like(q)
    count = q.shape[0]
    if count >= 3:
        h_minus = (t[1:-1] - t[:-2])[:, None]
        h_plus = (t[2:] - t[1:-1])[:, None]
        d_minus = q[1:-1] - q[:-2]
        d_plus = q[2:] - q[1:-1]
        vel[1:-1] = (h_minus**2 * d_plus + h_plus**2 * d_minus) / (h_minus * h_plus * (h_minus + h_plus))
        acc[1:-1] = 2.0 * (d_plus / h_plus - d_minus / h_minus) / (h_minus + h_plus)
    if not rest_ends and count >= 2:
        vel[0] = (q[1] - q[0]) / (t[1] - t[0])
        vel[-1] = (q[-1] - q[-2]) / (t[-1] - t[-2])
        if count >= 3:
            acc[0], acc[-1] = acc[1], acc[-2]
    return vel, acc


def trajectory_to_joint_trajectory(
    positions: np.ndarray,
    timing: float | np.ndarray,
    joint_names: Sequence[str],
    types: MessageTypes,
    *,
    stamp: Stamp = None,
    frame_id: str = "",
    rest_ends: bool = True,
) -> Any:
    """A ``trajectory_msgs/JointTrajectory`` from (N, n) positions, with finite-difference derivatives.

    Args:
        positions: (N, n) joint positions in rad, columns in ``joint_names`` order
            (e.g. ``PlanResult.trajectory``, row 0 = q_start).
        timing: the step ``dt`` in seconds (``PlanResult.dt``; point k at k·dt, so point 0 at
            0 s) or (N,) explicit times ≥ 0, strictly increasing.
        joint_names: n unique names (``ArmModel.joint_names``).
        types: message classes, :func:`rclpy_types` or :func:`rosbags_types`.
        stamp: header stamp (seconds, a Time message, or None = 0 = "start on receipt").
        frame_id: header frame id (JointTrajectory ignores it in practice).
        rest_ends: zero velocity/acceleration at the first and last point (see ``_derivatives``).

    Returns:
        JointTrajectory with N points: positions, velocities and accelerations (rad, rad/s,
        rad/s²), empty effort, strictly increasing ``time_from_start``.
    """
    q = _float_array(positions, "positions", 2)
    names = _names(joint_names, "joint_names", maximum=MAX_JOINTS)
    _check_count(q.shape[0], "positions (rows)", MAX_POINTS)
    if q.shape[1] != len(names):
        raise AdapterError(
            f"positions has shape {q.shape} but there are {len(names)} joint_names {_preview(names)}"
        )
    _check_finite(q, "positions", labels=names)
    times = _timing(timing, q.shape[0])
    vel, acc = _derivatives(q, times, rest_ends=rest_ends)
    durations = [seconds_to_duration(t, types, where=f"times[{k}]") for k, t in enumerate(times)]
    for k in range(1, len(durations)):
        if (durations[k].sec, durations[k].nanosec) <= (durations[k - 1].sec, durations[k - 1].nanosec):
            raise AdapterError(
                f"times[{k - 1}] = {float(times[k - 1])!r} and times[{k}] = {float(times[k])!r} s round to "
                "the same nanosecond"
            )
    empty = np.zeros(0, dtype=np.float64)
    points = [
        types.JointTrajectoryPoint(
            positions=q[k].copy(),
            velocities=vel[k].copy(),
            accelerations=acc[k].copy(),
            effort=empty.copy(),
            time_from_start=durations[k],
        )
        for k in range(q.shape[0])
    ]
    return types.JointTrajectory(
        header=make_header(frame_id, types, stamp), joint_names=list(names), points=points
    )


def positions_to_joint_state(
    positions: np.ndarray,
    joint_names: Sequence[str],
    types: MessageTypes,
    *,
    velocities: np.ndarray | None = None,
    efforts: np.ndarray | None = None,
    stamp: Stamp = None,
    frame_id: str = "",
) -> Any:
    """A ``sensor_msgs/JointState`` of (n,) positions (rad), optional (n,) velocities/efforts."""
    names = _names(joint_names, "joint_names", maximum=MAX_JOINTS)
    arrays = {}
    for field, value, required in (
        ("position", positions, True),
        ("velocity", velocities, False),
        ("effort", efforts, False),
    ):
        if value is None and not required:
            arrays[field] = np.zeros(0, dtype=np.float64)
            continue
        arr = _float_vector(value, field, max_len=MAX_JOINTS)
        if arr.shape != (len(names),):
            raise AdapterError(
                f"{field} has shape {arr.shape} but there are {len(names)} joint_names {_preview(names)}"
            )
        _check_finite(arr, field, labels=names)
        arrays[field] = arr
    return types.JointState(header=make_header(frame_id, types, stamp), name=list(names), **arrays)
