"""θ (cost-weight search vector) ↔ ``std_msgs/Float64MultiArray``.

Layout: exactly one ``MultiArrayDimension`` with ``label`` = the parameter names joined by
commas (``"joint_velocity/a1,joint_velocity/a2,task_velocity"``), ``size = stride = d`` and
``data_offset = 0``.  A reader that knows the names checks the label, so a θ published for a
different parameter set (or robot) is rejected instead of being applied to the wrong weights.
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
from msg_adapters.types import MessageTypes

__all__ = ["multiarray_theta", "theta_to_multiarray"]


def theta_to_multiarray(theta: np.ndarray, names: Sequence[str], types: MessageTypes) -> Any:
    """A ``Float64MultiArray`` of (d,) ``theta`` labelled with the d parameter ``names``."""
    labels = _joinable_names(names, "names", maximum=MAX_PARAMETERS)
    values = _float_vector(theta, "theta", max_len=MAX_PARAMETERS)
    if values.shape != (len(labels),):
        raise AdapterError(
            f"theta has shape {values.shape} but there are {len(labels)} names {_preview(labels)}"
        )
    _check_finite(values, "theta", labels=labels)
    size = len(labels)
    dim = types.MultiArrayDimension(label=_SEP.join(labels), size=size, stride=size)
    return types.Float64MultiArray(layout=types.MultiArrayLayout(dim=[dim], data_offset=0), data=values)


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
    if len(dims) != 1:
        raise AdapterError(f"Float64MultiArray.layout.dim must hold exactly 1 dimension, got {len(dims)}")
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
        _get(msg, "data", "Float64MultiArray"), "Float64MultiArray.data", max_len=MAX_PARAMETERS
    )
    size = int(_get(dim, "size", "Float64MultiArray.layout.dim[0]"))
    stride = int(_get(dim, "stride", "Float64MultiArray.layout.dim[0]"))
    if not (size == stride == len(got) == data.shape[0]):
        raise AdapterError(
            f"Float64MultiArray: data has shape {data.shape}, dim[0] size {size}, stride {stride}, and the "
            f"label names {len(got)} parameters; all four must agree"
        )
    theta = _reorder(data, got, wanted, "Float64MultiArray label", what="parameter set")
    _check_finite(theta, "Float64MultiArray.data", labels=wanted)
    return theta
