"""Progress and health reports as ``diagnostic_msgs/DiagnosticArray``, and reading them back.

One ``DiagnosticStatus`` per call, values as ``KeyValue`` strings: ``str(v)`` except floats,
written with ``repr(float(v))`` so they read back exactly (``'nan'``/``'inf'`` are allowed here:
a report may well say that a fitness was not finite).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from msg_adapters.errors import MAX_VALUES, AdapterError, _check_count, _get
from msg_adapters.stamps import Stamp, make_header
from msg_adapters.types import MessageTypes

__all__ = ["DiagnosticReading", "LEVELS", "diagnostic_status", "diagnostics"]

LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
"""``DiagnosticStatus.level`` values."""


class DiagnosticReading(NamedTuple):
    """One DiagnosticStatus, read back: ``level`` as int, ``values`` in message order."""

    name: str
    level: int
    message: str
    hardware_id: str
    values: dict[str, str]


def _text(value: object) -> str:
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.ndarray):
        return np.array2string(value, separator=", ", threshold=64)
    return str(value)


def diagnostics(
    name: str,
    values: Mapping[str, object],
    types: MessageTypes,
    *,
    level: int = 0,
    message: str = "",
    hardware_id: str = "",
    stamp: Stamp = None,
) -> Any:
    """A ``DiagnosticArray`` with one ``DiagnosticStatus`` named ``name`` (level 0 OK … 3 STALE)."""
    if not isinstance(name, str) or not name:
        raise AdapterError(f"diagnostics name must be a non-empty string, got {name!r}")
    if not isinstance(level, (int, np.integer)) or isinstance(level, bool) or int(level) not in LEVELS:
        raise AdapterError(f"diagnostics level must be one of {LEVELS}, got {level!r}")
    for field, text in (("message", message), ("hardware_id", hardware_id)):
        if not isinstance(text, str):
            raise AdapterError(f"diagnostics {field} must be a string, got {type(text).__name__}")
    if not isinstance(values, Mapping):
        raise AdapterError(f"diagnostics values must be a mapping, got {type(values).__name__}")
    _check_count(len(values), "diagnostics values", MAX_VALUES, minimum=0)
    bad_keys = [k for k in values if not isinstance(k, str) or not k]
    if bad_keys:
        raise AdapterError(f"diagnostics value keys must be non-empty strings, got {bad_keys[:5]!r}")
    pairs = [types.KeyValue(key=key, value=_text(value)) for key, value in values.items()]
    status = types.DiagnosticStatus(
        level=types.byte(int(level)), name=name, message=message, hardware_id=hardware_id, values=pairs
    )
    return types.DiagnosticArray(header=make_header("", types, stamp), status=[status])


def _level(value: Any, where: str) -> int:
    """``byte`` field as int: rclpy gives ``bytes`` of length 1, rosbags an int (maybe signed)."""
    if isinstance(value, (bytes, bytearray)):
        if len(value) != 1:
            raise AdapterError(f"{where} must be a single byte, got {value!r}")
        return value[0]
    try:
        return int(value) & 0xFF
    except (TypeError, ValueError) as err:
        raise AdapterError(f"{where} must be a byte, got {value!r}") from err


def diagnostic_status(msg: Any, name: str) -> DiagnosticReading:
    """The status called ``name`` in a ``DiagnosticArray``; AdapterError if absent or ambiguous."""
    statuses = list(_get(msg, "status", "DiagnosticArray"))
    found = [
        (k, s) for k, s in enumerate(statuses) if _get(s, "name", f"DiagnosticArray.status[{k}]") == name
    ]
    if not found:
        names = [_get(s, "name", "DiagnosticArray.status") for s in statuses]
        raise AdapterError(f"DiagnosticArray has no status named {name!r}; it has {names}")
    if len(found) > 1:
        raise AdapterError(f"DiagnosticArray has {len(found)} statuses named {name!r}")
    k, status = found[0]
    where = f"DiagnosticArray.status[{k}]"
    level = _level(_get(status, "level", where), f"{where}.level")
    if level not in LEVELS:
        raise AdapterError(f"{where}.level is {level}, expected one of {LEVELS}")
    pairs = list(_get(status, "values", where))
    _check_count(len(pairs), f"{where}.values", MAX_VALUES, minimum=0)
    values: dict[str, str] = {}
    for i, pair in enumerate(pairs):
        key = _get(pair, "key", f"{where}.values[{i}]")
        if key in values:
            raise AdapterError(f"{where}.values has duplicate key {key!r}")
        values[key] = _get(pair, "value", f"{where}.values[{i}]")
    return DiagnosticReading(
        name=name,
        level=level,
        message=_get(status, "message", where),
        hardware_id=_get(status, "hardware_id", where),
        values=values,
    )
