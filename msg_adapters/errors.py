"""The error classes of ``msg_adapters`` and the shared validation helpers behind them.

Every adapter raises :class:`AdapterError` for bad input; its text names the message field, the
shape found and, where joints are involved, the offending joint names.  The demo-bag reader
raises :class:`BagError` (a bag or a path that cannot be used), :class:`CorruptBagError` (a
damaged or unfinished bag) and :class:`BagMessageError` (one message of a readable bag), each
naming the bag; the tolerant reader ``bags.read_demo_bags`` catches them per bag and per message
and hands them back, so one damaged bag costs only its own demos.  The helpers below are private
to the package (leading underscore) and build the error text first, then raise.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from dlmioc_ros.errors import DlmiocError

__all__ = [
    "AdapterError",
    "BagError",
    "BagMessageError",
    "CorruptBagError",
    "MAX_JOINTS",
    "MAX_MARKERS",
    "MAX_PARAMETERS",
    "MAX_POINTS",
    "MAX_VALUES",
]

MAX_POINTS = 100_000
"""Largest number of trajectory points / path poses accepted or produced."""

MAX_JOINTS = 64
"""Largest number of joint names in one message (model joints plus extras such as a gripper)."""

MAX_MARKERS = 10_000
"""Largest number of markers in one MarkerArray."""

MAX_PARAMETERS = 4_096
"""Largest θ dimension in a Float64MultiArray."""

MAX_VALUES = 1_024
"""Largest number of key/values in one DiagnosticStatus."""


class AdapterError(DlmiocError, ValueError):
    """A ROS message (or the array to put into one) is malformed for the requested conversion."""


class BagError(AdapterError):
    """A demo bag (or a path given to the bag reader) that cannot be used; ``str()`` is one line,
    ``"<bag>: <reason>"``.

    Attributes:
        bag: the bag's name (its directory relative to the path given to the reader), or the path.
        reason: what is wrong, on one line.
    """

    def __init__(self, bag: str, reason: str) -> None:
        self.bag = bag
        self.reason = " ".join(reason.split())  # one line (YAML errors span several)
        super().__init__(self.bag, self.reason)  # args = (bag, reason), so it pickles

    def __str__(self) -> str:
        return f"{self.bag}: {self.reason}"


class CorruptBagError(BagError):
    """The bag is damaged or unfinished (truncated, checksum mismatch, never closed, left by an
    interrupted writer, empty, unreadable): none of its demos can be trusted."""


class BagMessageError(BagError):
    """One message of an otherwise readable bag is unusable; the bag's other demos still count."""


def _get(msg: Any, name: str, where: str) -> Any:
    """``msg.<name>``, or AdapterError naming ``where.name`` if the object has no such field."""
    try:
        return getattr(msg, name)
    except AttributeError as err:
        text = f"{where}: message of type {type(msg).__name__} has no field {name!r}"
        raise AdapterError(text) from err


def _float_vector(value: Any, where: str, *, max_len: int | None = None) -> np.ndarray:
    """A 1-D float64 copy of a numeric sequence (list, array.array, numpy), not yet checked finite."""
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as err:
        text = f"{where} must be a sequence of numbers, got {type(value).__name__}"
        raise AdapterError(text) from err
    if arr.ndim != 1:
        raise AdapterError(f"{where} must be 1-D, got shape {arr.shape}")
    if max_len is not None and arr.shape[0] > max_len:
        raise AdapterError(f"{where} has {arr.shape[0]} entries, more than the cap of {max_len}")
    return arr


def _float_array(value: Any, where: str, ndim: int) -> np.ndarray:
    """A float64 copy of ``value`` with ``ndim`` dimensions, not yet checked finite."""
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as err:
        text = f"{where} must be a numeric array, got {type(value).__name__}"
        raise AdapterError(text) from err
    if arr.ndim != ndim:
        want = "(N,)" if ndim == 1 else "(N, n)" if ndim == 2 else f"{ndim}-D"
        raise AdapterError(f"{where} must have shape {want}, got {arr.shape}")
    return arr


def _scalar(value: Any, where: str, *, what: str = "a number") -> float:
    """A finite float, or AdapterError saying that ``where`` must be ``what``."""
    try:
        out = float(value)
    except (TypeError, ValueError) as err:
        raise AdapterError(f"{where} must be {what}, got {value!r}") from err
    if not np.isfinite(out):
        raise AdapterError(f"{where} must be finite, got {out!r}")
    return out


def _check_finite(arr: np.ndarray, where: str, labels: Sequence[str] | None = None) -> None:
    """AdapterError naming the first bad indices (and their labels, e.g. joint names) if any NaN/inf.

    ``labels`` name the last axis of ``arr`` (columns of an (N, n) array, entries of an (n,) one).
    """
    bad = ~np.isfinite(arr)
    if not bad.any():
        return
    where_bad = np.argwhere(bad)
    text = f"{where} (shape {arr.shape}) contains NaN or inf at {len(where_bad)} entries"
    if labels is not None:
        names = sorted({labels[int(i[-1])] for i in where_bad})
        text += f", joints/names {names}"
    first = tuple(int(i) for i in where_bad[0])
    text += f"; first at index {first if len(first) > 1 else first[0]}"
    raise AdapterError(text)


def _check_count(count: int, where: str, maximum: int, *, minimum: int = 1) -> None:
    """AdapterError if ``count`` is outside ``[minimum, maximum]``."""
    if count < minimum:
        raise AdapterError(
            f"{where} is empty" if minimum == 1 else f"{where} needs ≥ {minimum} entries, got {count}"
        )
    if count > maximum:
        raise AdapterError(f"{where} has {count} entries, more than the cap of {maximum}")


def _names(value: Any, where: str, *, maximum: int) -> list[str]:
    """A list of unique, non-empty strings (≤ ``maximum``), or AdapterError naming the culprits."""
    if isinstance(value, (str, bytes)):
        raise AdapterError(f"{where} must be a sequence of strings, got a single {type(value).__name__}")
    try:
        names = list(value)
    except TypeError as err:
        raise AdapterError(f"{where} must be a sequence of strings, got {type(value).__name__}") from err
    _check_count(len(names), where, maximum)
    not_str = [n for n in names if not isinstance(n, str)]
    if not_str:
        raise AdapterError(f"{where} must hold strings, got {not_str[:5]!r}")
    if any(not n for n in names):
        raise AdapterError(f"{where} contains an empty name: {names}")
    dups = sorted(n for n, c in Counter(names).items() if c > 1)
    if dups:
        raise AdapterError(f"{where} has duplicate names {dups}")
    return names


def _preview(items: Iterable[str], limit: int = 12) -> str:
    """``['a', 'b', …]`` with at most ``limit`` items, for error texts."""
    items = list(items)
    head = ", ".join(repr(i) for i in items[:limit])
    return f"[{head}{', …' if len(items) > limit else ''}]"


_SEP = ","
"""Separator of the names in a ``MultiArrayDimension`` label (θ names, joint names of a field)."""


def _joinable_names(value: Any, where: str, *, maximum: int) -> list[str]:
    """Unique names (``_names``) that can be joined into a label: no commas, no surrounding spaces."""
    names = _names(value, where, maximum=maximum)
    bad = [n for n in names if _SEP in n or n != n.strip()]
    if bad:
        raise AdapterError(f"{where} must not contain commas or surrounding spaces: {bad[:5]}")
    return names


def _reorder(
    values: np.ndarray, got: Sequence[str], wanted: Sequence[str], where: str, *, what: str = "set"
) -> np.ndarray:
    """``values`` (along ``got``) reordered to ``wanted``; AdapterError naming the missing and the
    unknown names when the label ``where`` names another ``what``."""
    if set(got) != set(wanted):
        missing = [n for n in wanted if n not in set(got)]
        unknown = [n for n in got if n not in set(wanted)]
        raise AdapterError(
            f"{where} names another {what}: missing {_preview(missing)}, unknown {_preview(unknown)}"
        )
    position = {name: i for i, name in enumerate(got)}
    return values[[position[name] for name in wanted]]
