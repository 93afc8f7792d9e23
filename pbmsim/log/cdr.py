"""CDR (XCDR1, little-endian) encoding of one state frame, ``pbmsim/msg/State``.

The ``ros2msg`` schema is :data:`STATE_SCHEMA`. A message is the 4-byte encapsulation header
``00 01 00 00`` followed by the body; CDR aligns each field to its own size, counted from the
start of the body (not of the message)::

    body offset  field
    0            float64 t        simulated time [s]
    8            uint64  step     solver step counter
    16           uint32  layout   which particle layout the arrays follow
    20           uint32  len(x)   number of float64 in x (= n * d)
    24           float64 x[]      positions [m], flat row-major (n, d)
    24 + 8k      uint32  len(v)
    28 + 8k      4 zero bytes     padding, so that v is 8-aligned
    32 + 8k      float64 v[]      velocities [m/s], flat row-major (n, d)

Both arrays start 8-aligned, so :func:`decode_state` returns ``np.frombuffer`` views into the
message bytes: no copy, and every bit (NaN payloads, -0.0, inf) survives.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

STATE_SCHEMA_NAME = "pbmsim/msg/State"
STATE_SCHEMA = "float64 t\nuint64 step\nuint32 layout\nfloat64[] x\nfloat64[] v\n"

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options
_HEAD = struct.Struct("<dQII")  # t, step, layout, len(x): body bytes 0..24
_V_LEN = struct.Struct("<I4x")  # len(v) and the padding that 8-aligns v
_F8 = np.dtype("<f8")
_X_START = len(ENCAPSULATION) + _HEAD.size  # 28: x data, message offset (body offset 24)


class CdrError(ValueError):
    """Bytes that are not a well-formed ``pbmsim/msg/State`` CDR message."""


class State(NamedTuple):
    """A decoded state frame; ``x`` and ``v`` are read-only views into the message bytes."""

    t: float
    step: int
    layout: int
    x: np.ndarray
    v: np.ndarray


def encoded_size(nx: int, nv: int) -> int:
    """Bytes of a message holding ``nx`` position and ``nv`` velocity float64 values."""
    return _X_START + 8 * nx + _V_LEN.size + 8 * nv


def state_parts(t: float, step: int, layout: int, x: np.ndarray, v: np.ndarray) -> list:
    """One frame's message as four buffers to be written one after another: the head, ``x``,
    len(v) with its padding, ``v``. ``x`` and ``v`` are float64 arrays of any shape, taken flat
    row-major; contiguous ones are passed as they are (views, not copies), so the caller copies
    the arrays once, where it writes the message."""
    x = np.ascontiguousarray(x, dtype=_F8).reshape(-1)
    v = np.ascontiguousarray(v, dtype=_F8).reshape(-1)
    nx, nv = x.size, v.size
    if nx >= 2**32 or nv >= 2**32:
        raise ValueError("state arrays longer than 2**32 - 1 values do not fit a CDR sequence")
    # The arrays travel as raw bytes (not values), so NaN payloads are kept bit for bit.
    return [ENCAPSULATION + _HEAD.pack(t, step, layout, nx), x, _V_LEN.pack(nv), v]


def encode_state(t: float, step: int, layout: int, x: np.ndarray, v: np.ndarray) -> bytearray:
    """Encode one frame into one buffer (see :func:`state_parts`)."""
    return bytearray(b"".join(state_parts(t, step, layout, x, v)))


def decode_state(data: bytes) -> State:
    """Decode one frame without copying the arrays; raises :class:`CdrError` on malformed bytes."""
    if len(data) < _X_START + _V_LEN.size:
        raise CdrError(f"state message is {len(data)} bytes, shorter than an empty frame")
    if bytes(data[:4]) != ENCAPSULATION:
        raise CdrError(f"state message has encapsulation {bytes(data[:4])!r}, not CDR_LE 00 01 00 00")
    t, step, layout, nx = _HEAD.unpack_from(data, 4)
    v_len_at = _X_START + 8 * nx
    if v_len_at + _V_LEN.size > len(data):
        raise CdrError(f"state message claims {nx} positions but holds only {len(data)} bytes")
    (nv,) = _V_LEN.unpack_from(data, v_len_at)
    if encoded_size(nx, nv) != len(data):
        raise CdrError(
            f"state message with {nx} positions and {nv} velocities should be "
            f"{encoded_size(nx, nv)} bytes, not {len(data)}"
        )
    x = np.frombuffer(data, dtype=_F8, count=nx, offset=_X_START)
    v = np.frombuffer(data, dtype=_F8, count=nv, offset=v_len_at + _V_LEN.size)
    return State(t, step, layout, x, v)
