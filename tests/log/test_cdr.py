"""The CDR state encoding: bit-exact round trips and the XCDR1 byte layout other tools decode."""

import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pbmsim.log.cdr import CdrError, decode_state, encode_state, encoded_size

BODY = 4  # the body starts after the 4-byte encapsulation header; CDR aligns relative to it


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def special_values() -> np.ndarray:
    nan_with_payload = np.frombuffer(struct.pack("<Q", 0x7FF8_0000_DEAD_BEEF), dtype="<f8")[0]
    signalling_nan = np.frombuffer(struct.pack("<Q", 0x7FF0_0000_0000_0001), dtype="<f8")[0]
    negative_nan = np.frombuffer(struct.pack("<Q", 0xFFF8_0000_0000_1234), dtype="<f8")[0]
    return np.array(
        [nan_with_payload, signalling_nan, negative_nan, -0.0, 0.0, np.inf, -np.inf, 5e-324, 1.5]
    )


def test_nan_payloads_negative_zero_and_inf_round_trip_bit_exactly():
    x = special_values()
    v = x[::-1].copy()
    state = decode_state(bytes(encode_state(2.5, 7, 3, x, v)))
    assert (state.t, state.step, state.layout) == (2.5, 7, 3)
    assert bits(state.x) == bits(x)
    assert bits(state.v) == bits(v)


def test_negative_zero_and_nan_time_keep_their_bits():
    for t in (-0.0, special_values()[0]):
        state = decode_state(bytes(encode_state(t, 0, 0, np.zeros(0), np.zeros(0))))
        assert struct.pack("<d", state.t) == struct.pack("<d", t)


def test_empty_arrays_round_trip_to_an_empty_frame_of_32_body_bytes():
    data = bytes(encode_state(0.0, 0, 0, np.zeros((0, 3)), np.zeros((0, 3))))
    assert len(data) == BODY + 32
    state = decode_state(data)
    assert state.x.shape == (0,) and state.v.shape == (0,)


def test_a_large_frame_round_trips_bit_exactly():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((200_000, 3))
    v = rng.standard_normal((200_000, 3))
    state = decode_state(bytes(encode_state(1.0, 1, 1, x, v)))
    assert bits(state.x) == bits(x) and bits(state.v) == bits(v)


def test_two_dimensional_arrays_are_stored_flat_in_row_major_order():
    x = np.arange(6.0).reshape(3, 2)
    state = decode_state(bytes(encode_state(0.0, 0, 0, x, x.T.copy().T)))  # Fortran-ordered v
    assert state.x.tolist() == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert state.v.tolist() == state.x.tolist()


@given(
    xs=st.lists(st.integers(0, 2**64 - 1), max_size=40),
    vs=st.lists(st.integers(0, 2**64 - 1), max_size=40),
    t=st.floats(allow_nan=True, allow_infinity=True),
    step=st.integers(0, 2**64 - 1),
    layout=st.integers(0, 2**32 - 1),
)
def test_any_bit_patterns_round_trip_exactly(xs, vs, t, step, layout):
    x = np.array(xs, dtype="<u8").view("<f8")
    v = np.array(vs, dtype="<u8").view("<f8")
    state = decode_state(bytes(encode_state(t, step, layout, x, v)))
    assert struct.pack("<d", state.t) == struct.pack("<d", t)
    assert (state.step, state.layout) == (step, layout)
    assert bits(state.x) == bits(x) and bits(state.v) == bits(v)


def test_the_byte_layout_is_xcdr1_little_endian_with_fields_at_their_documented_offsets():
    x = np.array([1.0, 2.0, 3.0])
    v = np.array([-1.0, -2.0, -3.0])
    data = bytes(encode_state(0.25, 9, 4, x, v))
    assert data[:4] == b"\x00\x01\x00\x00"  # CDR_LE encapsulation, no options
    body = data[BODY:]
    assert struct.unpack_from("<d", body, 0) == (0.25,)
    assert struct.unpack_from("<Q", body, 8) == (9,)
    assert struct.unpack_from("<I", body, 16) == (4,)
    assert struct.unpack_from("<I", body, 20) == (3,)  # number of float64 in x
    assert body[24:48] == bits(x)
    assert struct.unpack_from("<I", body, 48) == (3,)  # number of float64 in v
    assert body[52:56] == b"\x00" * 4  # padding, so that v is 8-aligned
    assert body[56:80] == bits(v)
    assert len(data) == encoded_size(3, 3) == BODY + 80


@pytest.mark.parametrize("k", [0, 1, 2, 3, 7, 1000])
def test_both_arrays_start_8_aligned_relative_to_the_body(k):
    data = bytes(encode_state(0.0, 0, 0, np.ones(k), np.full(k, 2.0)))
    x_at, v_len_at = 24, 24 + 8 * k
    v_at = v_len_at + 8
    assert x_at % 8 == 0 and v_at % 8 == 0
    assert struct.unpack_from("<I", data, BODY + v_len_at) == (k,)
    assert data[BODY + v_at :] == bits(np.full(k, 2.0))


def test_decoding_returns_read_only_views_of_the_message_without_copying():
    data = bytes(encode_state(0.0, 0, 0, np.ones(8), np.ones(8)))
    state = decode_state(data)
    assert state.x.base is data and state.v.base is data
    assert not state.x.flags.writeable


@pytest.mark.parametrize(
    "mangle",
    [
        lambda d: d[:10],  # shorter than an empty frame
        lambda d: b"\x01\x00\x00\x00" + d[4:],  # big-endian encapsulation
        lambda d: d[:-1],  # one byte short
        lambda d: d + b"\x00" * 8,  # trailing bytes
        lambda d: d[:24] + struct.pack("<I", 2**31) + d[28:],  # x length past the end
    ],
    ids=["too-short", "big-endian", "one-byte-short", "trailing-bytes", "huge-length"],
)
def test_malformed_messages_raise_cdr_error(mangle):
    data = bytes(encode_state(0.0, 0, 0, np.ones(2), np.ones(2)))
    with pytest.raises(CdrError):
        decode_state(mangle(data))
