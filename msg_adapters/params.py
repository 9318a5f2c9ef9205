"""θ (cost-weight search vector) and its duration model ↔ ``std_msgs/Float64MultiArray``.

Layout: a first ``MultiArrayDimension`` with ``label`` = the parameter names joined by commas
(``"joint_velocity/a1,joint_velocity/a2,task_velocity"``), ``size = stride = d``, ``data_offset =
0``; the first d values are θ.  A reader that knows the names checks the label, so a θ published
for a different parameter set (or robot) is rejected instead of being applied to the wrong weights.

Optionally a second dimension ``"duration_model:<field>,<field>,…"`` (the
``learning.timing.DurationModel`` fields, ``size = stride`` = their count) with the learned timing
the θ was tuned with; its values follow θ's in ``data``.  Without it the planner plans with its
own fixed ``duration``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from msg_adapters.errors import (
    MAX_PARAMETERS,
    AdapterError,
    _check_finite,
    _float_vector,
    _get,
    _preview,
    _SEP,
    _joinable_names,
    _reorder,
)
from dlmioc_ros.learning.errors import LearningError
from dlmioc_ros.learning.timing import DurationModel
from msg_adapters.types import MessageTypes

__all__ = ["multiarray_theta", "multiarray_timing", "theta_message", "theta_to_multiarray"]

_TIMING = "duration_model"


def theta_to_multiarray(
    theta: np.ndarray,
    names: Sequence[str],
    types: MessageTypes,
    *,
    timing: DurationModel | None = None,
) -> Any:
    """A ``Float64MultiArray`` of (d,) ``theta`` labelled with the d parameter ``names``, and the
    duration model ``timing`` as a second dimension when given."""
    labels = _joinable_names(names, "names", maximum=MAX_PARAMETERS)
    values = _float_vector(theta, "theta", max_len=MAX_PARAMETERS)
    if values.shape != (len(labels),):
        raise AdapterError(
            f"theta has shape {values.shape} but there are {len(labels)} names {_preview(labels)}"
        )
    _check_finite(values, "theta", labels=labels)
    size = len(labels)
    dims = [types.MultiArrayDimension(label=_SEP.join(labels), size=size, stride=size)]
    if timing is not None:
        fields = timing.to_dict()
        label = f"{_TIMING}:{_SEP.join(fields)}"
        dims.append(types.MultiArrayDimension(label=label, size=len(fields), stride=len(fields)))
        values = np.r_[values, np.array([float(v) for v in fields.values()])]
    return types.Float64MultiArray(layout=types.MultiArrayLayout(dim=dims, data_offset=0), data=values)


def theta_message(msg: Any, names: Sequence[str]) -> tuple[np.ndarray, DurationModel | None]:
    """θ (reordered to ``names``) and the duration model of a θ message (see the module docstring)."""
    return multiarray_theta(msg, names), multiarray_timing(msg)


def multiarray_timing(msg: Any) -> DurationModel | None:
    """The duration model of a θ message (``None`` when it carries none).

    Raises:
        AdapterError: a second dimension that is not a valid duration model.
    """
    dims = list(_get(_get(msg, "layout", "Float64MultiArray"), "dim", "Float64MultiArray.layout"))
    if len(dims) < 2:
        return None
    where = "Float64MultiArray.layout.dim[1]"
    label = _get(dims[1], "label", where)
    head, _, tail = str(label).partition(":")
    if head != _TIMING or not tail:
        raise AdapterError(f"{where}.label must be '{_TIMING}:<fields>', got {label!r}")
    fields = [part.strip() for part in tail.split(_SEP)]
    size = int(_get(dims[1], "size", where))
    first = int(_get(dims[0], "size", "Float64MultiArray.layout.dim[0]"))
    data = _float_vector(_get(msg, "data", "Float64MultiArray"), "Float64MultiArray.data")
    if size != len(fields) or data.shape[0] != first + size:
        raise AdapterError(
            f"{where}: {len(fields)} fields, size {size}, and {data.shape[0] - first} values after θ; "
            "all three must agree"
        )
    values = data[first:]
    _check_finite(values, where, labels=fields)
    try:
        return DurationModel.from_dict(dict(zip(fields, values.tolist())))
    except LearningError as err:
        raise AdapterError(f"{where}: {err}") from err


def multiarray_theta(msg: Any, names: Sequence[str]) -> np.ndarray:
    """(d,) θ from a ``Float64MultiArray``, reordered to ``names`` by the label.

    Raises:
        AdapterError: not exactly one dimension, ``data_offset`` ≠ 0, size/stride/data length
            disagreeing, duplicate labels, a different name set (missing and unknown names are
            listed), or NaN/inf.
    """
    wanted = _joinable_names(names, "names", maximum=MAX_PARAMETERS)
    layout = _get(msg, "layout", "Float64MultiArray")
    dims = list(_get(layout, "dim", "Float64MultiArray.layout"))
    if len(dims) not in (1, 2):
        raise AdapterError(
            "Float64MultiArray.layout.dim must hold θ and at most a duration model, "
            f"got {len(dims)} dimensions"
        )
    offset = int(_get(layout, "data_offset", "Float64MultiArray.layout"))
    if offset != 0:
        raise AdapterError(f"Float64MultiArray.layout.data_offset must be 0, got {offset}")
    dim = dims[0]
    label = _get(dim, "label", "Float64MultiArray.layout.dim[0]")
    if not isinstance(label, str) or not label.strip():
        raise AdapterError(
            "Float64MultiArray.layout.dim[0].label must list the parameter names, got an empty label"
        )
    got = [part.strip() for part in label.split(_SEP)]
    got = _joinable_names(got, "Float64MultiArray.layout.dim[0].label", maximum=MAX_PARAMETERS)
    data = _float_vector(
        _get(msg, "data", "Float64MultiArray"), "Float64MultiArray.data", max_len=MAX_PARAMETERS + 16
    )
    size = int(_get(dim, "size", "Float64MultiArray.layout.dim[0]"))
    if len(dims) == 2:  # the duration model's values follow θ's (multiarray_timing reads them)
        data = data[: max(0, data.shape[0] - int(_get(dims[1], "size", "Float64MultiArray.layout.dim[1]")))]
    stride = int(_get(dim, "stride", "Float64MultiArray.layout.dim[0]"))
    if not (size == stride == len(got) == data.shape[0]):
        raise AdapterError(
            f"Float64MultiArray: data has shape {data.shape}, dim[0] size {size}, stride {stride}, and the "
            f"label names {len(got)} parameters; all four must agree"
        )
    theta = _reorder(data, got, wanted, "Float64MultiArray label", what="parameter set")
    _check_finite(theta, "Float64MultiArray.data", labels=wanted)
    return theta
