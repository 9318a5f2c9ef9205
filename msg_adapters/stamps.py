"""``builtin_interfaces`` Time/Duration ↔ float seconds, and std_msgs/Header building.

ROS stores both as ``sec`` (int32) + ``nanosec`` (uint32, in [0, 1e9)); the value is
``sec + nanosec·1e-9``.  A Time is never negative here; a Duration may be (``sec < 0`` with a
positive ``nanosec``, e.g. −0.25 s = ``sec=-1, nanosec=750_000_000``).
"""

from __future__ import annotations

import math
from typing import Any, Union

from msg_adapters.errors import AdapterError, _get, _scalar
from msg_adapters.types import MessageTypes

__all__ = [
    "Stamp",
    "duration_to_seconds",
    "make_header",
    "make_time",
    "seconds_to_duration",
    "seconds_to_time",
    "time_to_seconds",
]

_NS = 1_000_000_000
_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1

Stamp = Union[float, int, Any, None]
"""A header stamp argument: seconds (float), a Time-like message (``sec``/``nanosec``), or None (0)."""


def _sec_nanosec(msg: Any, where: str) -> tuple[int, int]:
    sec, nanosec = _get(msg, "sec", where), _get(msg, "nanosec", where)
    try:
        sec_i, ns_i = int(sec), int(nanosec)
    except (TypeError, ValueError) as err:
        raise AdapterError(f"{where}.sec/nanosec must be integers, got {sec!r}/{nanosec!r}") from err
    if sec_i != sec or ns_i != nanosec:
        raise AdapterError(f"{where}.sec/nanosec must be integers, got {sec!r}/{nanosec!r}")
    if not 0 <= ns_i < _NS:
        raise AdapterError(f"{where}.nanosec must be in [0, 1e9), got {ns_i}")
    if not _INT32_MIN <= sec_i <= _INT32_MAX:
        raise AdapterError(f"{where}.sec must fit int32, got {sec_i}")
    return sec_i, ns_i


def time_to_seconds(stamp: Any, *, where: str = "stamp") -> float:
    """Seconds (float) of a ``builtin_interfaces/Time``; AdapterError if negative or malformed."""
    sec, nanosec = _sec_nanosec(stamp, where)
    if sec < 0:
        raise AdapterError(f"{where}.sec must be ≥ 0 for a Time, got {sec}")
    return sec + nanosec * 1e-9


def duration_to_seconds(duration: Any, *, where: str = "duration") -> float:
    """Seconds (float, may be negative) of a ``builtin_interfaces/Duration``."""
    sec, nanosec = _sec_nanosec(duration, where)
    return sec + nanosec * 1e-9


def _split(seconds: float, where: str, *, allow_negative: bool) -> tuple[int, int]:
    value = _scalar(seconds, where, what="a number of seconds")
    if value < 0 and not allow_negative:
        raise AdapterError(f"{where} must be ≥ 0 s, got {value!r}")
    sec = math.floor(value)
    nanosec = round((value - sec) * _NS)
    if nanosec >= _NS:  # rounding carried into the next second
        sec, nanosec = sec + 1, nanosec - _NS
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise AdapterError(f"{where} = {value!r} s does not fit an int32 sec field")
    return int(sec), int(nanosec)


def seconds_to_time(seconds: float, types: MessageTypes, *, where: str = "stamp") -> Any:
    """A ``types.Time`` for ``seconds`` ≥ 0 (nanosec rounded to the nearest ns, in [0, 1e9))."""
    sec, nanosec = _split(seconds, where, allow_negative=False)
    return types.Time(sec=sec, nanosec=nanosec)


def seconds_to_duration(seconds: float, types: MessageTypes, *, where: str = "duration") -> Any:
    """A ``types.Duration`` for ``seconds`` (negative allowed: floor in ``sec``, nanosec in [0, 1e9))."""
    sec, nanosec = _split(seconds, where, allow_negative=True)
    return types.Duration(sec=sec, nanosec=nanosec)


def make_time(stamp: Stamp, types: MessageTypes) -> Any:
    """A fresh ``types.Time`` from seconds, from any Time-like message (copied), or None (= 0 s)."""
    if stamp is None:
        return types.Time(sec=0, nanosec=0)
    if hasattr(stamp, "sec") and hasattr(stamp, "nanosec"):
        sec, nanosec = _sec_nanosec(stamp, "stamp")
        if sec < 0:
            raise AdapterError(f"stamp.sec must be ≥ 0, got {sec}")
        return types.Time(sec=sec, nanosec=nanosec)
    return seconds_to_time(stamp, types)


def make_header(frame_id: str, types: MessageTypes, stamp: Stamp = None) -> Any:
    """A ``types.Header`` with ``frame_id`` and :func:`make_time` of ``stamp``."""
    if not isinstance(frame_id, str):
        raise AdapterError(f"frame_id must be a string, got {type(frame_id).__name__}")
    return types.Header(stamp=make_time(stamp, types), frame_id=frame_id)


def _frame(header_owner: Any, where: str) -> str:
    """``<where>.header.frame_id`` as a string."""
    header = _get(header_owner, "header", where)
    frame = _get(header, "frame_id", f"{where}.header")
    if not isinstance(frame, str):
        raise AdapterError(f"{where}.header.frame_id must be a string, got {type(frame).__name__}")
    return frame


def _check_frame(header_owner: Any, where: str, expected: str | None) -> str:
    """The frame id of ``header_owner``; AdapterError if ``expected`` is given and differs."""
    frame = _frame(header_owner, where)
    if expected is not None and frame != expected:
        raise AdapterError(f"{where}.header.frame_id is {frame!r}, expected {expected!r}")
    return frame
