"""``std_msgs/Float64MultiArray`` to and from its serialized CDR bytes, without message objects.

The evaluation protocol (``msg_adapters.requests``) sends a chunk of plan requests or results as
one Float64MultiArray with one ``MultiArrayDimension`` per field, ~85 per message.  rclpy builds a
Python object per dimension on both sides (constructor, validating setters, C conversion), which
cost more CPU than the rest of the codec.  Planner and tuner therefore publish the serialized bytes
(``Publisher.publish(bytes)``) and take them from raw subscriptions (``raw=True``); the bytes are
what rmw serializes for the same message (XCDR1, little endian: a 4-byte encapsulation header, then
the fields with alignment counted from the end of the header), of the same length and equal but for
the alignment padding, which rmw leaves uninitialized and this writer zeroes.  So any other
subscriber — an rclpy one, a bag recorder — sees an ordinary Float64MultiArray.

:func:`read_float64_multiarray` returns a light, read-only stand-in with the message's field
names (``layout.dim[k].label/size/stride``, ``layout.data_offset``, ``data``) that the by-name
readers take like any message.  Truncated or inconsistent bytes raise :class:`AdapterError`.
"""

from __future__ import annotations

import struct
from typing import NamedTuple, Sequence

import numpy as np

from msg_adapters.errors import AdapterError

__all__ = ["CdrDim", "CdrLayout", "CdrMultiArray", "read_float64_multiarray", "write_float64_multiarray"]

_HEADERS = {b"\x00\x01": "<", b"\x00\x00": ">"}  # CDR_LE, CDR_BE
_HEADER_LE = b"\x00\x01\x00\x00"
_U32 = {"<": struct.Struct("<I"), ">": struct.Struct(">I")}
_U32X2 = {"<": struct.Struct("<II"), ">": struct.Struct(">II")}
_MIN_DIM_BYTES = 4 + 1 + 8  # label length, its NUL, size and stride


class CdrDim(NamedTuple):
    label: str
    size: int
    stride: int


class CdrLayout(NamedTuple):
    dim: list[CdrDim]
    data_offset: int


class CdrMultiArray(NamedTuple):
    """A deserialized Float64MultiArray: ``data`` is a read-only view into the bytes."""

    layout: CdrLayout
    data: np.ndarray


def write_float64_multiarray(dims: Sequence[tuple[str, int, int]], data: np.ndarray) -> bytes:
    """The serialized bytes of a Float64MultiArray with ``(label, size, stride)`` dimensions,
    ``data_offset`` 0 and ``data`` (float64, 1-D)."""
    out = bytearray(_HEADER_LE)
    u32, u32x2 = _U32["<"], _U32X2["<"]
    out += u32.pack(len(dims))
    for label, size, stride in dims:
        text = label.encode("utf-8") + b"\x00"
        out += u32.pack(len(text))
        out += text
        out += bytes(-(len(out) - 4) % 4)  # align 4 (offsets count from the body)
        out += u32x2.pack(size, stride)
    values = np.ascontiguousarray(data, dtype="<f8")
    if values.ndim != 1:
        raise AdapterError(f"Float64MultiArray data must be 1-D, got shape {values.shape}")
    out += u32x2.pack(0, values.shape[0])  # data_offset, then the sequence length
    out += bytes(-(len(out) - 4) % 8)  # align 8
    out += values.tobytes()
    return bytes(out)


def read_float64_multiarray(raw: bytes | bytearray | memoryview) -> CdrMultiArray:
    """The Float64MultiArray serialized in ``raw`` (CDR, either byte order)."""
    raw = bytes(raw)
    header = raw[:2]
    if len(raw) < 4 or header not in _HEADERS:
        raise AdapterError(f"not a CDR-serialized message: {len(raw)} bytes, header {raw[:4]!r}")
    order = _HEADERS[header]
    u32, u32x2 = _U32[order].unpack_from, _U32X2[order].unpack_from
    body = raw[4:]  # alignment counts from here
    end = len(body)
    try:
        (count,) = u32(body, 0)
        if count * _MIN_DIM_BYTES > end:
            raise AdapterError(f"Float64MultiArray claims {count} dimensions in {end} bytes")
        at = 4
        dims = []
        for k in range(count):
            (length,) = u32(body, at)
            stop = at + 4 + length
            if length < 1 or stop > end or body[stop - 1] != 0:
                raise AdapterError(f"Float64MultiArray dim[{k}].label: no NUL-terminated string")
            label = body[at + 4 : stop - 1].decode("utf-8")
            at = (stop + 3) & ~3
            size, stride = u32x2(body, at)
            at += 8
            dims.append(CdrDim(label, size, stride))
        data_offset, values = u32x2(body, at)
    except struct.error as err:  # unpack_from past the end
        raise AdapterError(f"truncated Float64MultiArray ({end} bytes): {err}") from err
    except UnicodeDecodeError as err:
        raise AdapterError(f"a Float64MultiArray label is not UTF-8: {err}") from err
    at += 8
    if values:  # an empty sequence needs no alignment (rosbags writes none, rmw pads)
        at = (at + 7) & ~7
    if at + 8 * values > end:
        raise AdapterError(f"truncated Float64MultiArray: {values} data values at {at} of {end} bytes")
    if end - (at + 8 * values) >= 8:  # rmw pads the end to 4 or 8 bytes, no more
        raise AdapterError(f"Float64MultiArray has {end - at - 8 * values} bytes after its data")
    data = np.frombuffer(body, dtype=f"{order}f8", count=values, offset=at)
    return CdrMultiArray(CdrLayout(dims, int(data_offset)), data)
