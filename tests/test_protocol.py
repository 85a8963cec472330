"""Protocol v1 layout against independent facts: the CRC check value, the documented byte offsets."""

import binascii
import struct

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from vitac_hw import protocol as P


def test_crc_is_xmodem_check_value():
    assert P.crc16(b"123456789") == 0x31C3


def test_default_frame_is_338_bytes_as_documented():
    assert P.frame_size(16, 16) == 338
    frame = P.encode_frame(0x1234, 0xDEADBEEF, np.zeros((16, 16), np.uint16))
    assert len(frame) == 338


def test_frame_bytes_at_documented_offsets():
    samples = np.arange(256, dtype=np.uint16).reshape(16, 16) * 4 % 1024
    raw = P.encode_frame(0x1234, 0xDEADBEEF, samples, flags=P.FLAG_PRECISE)
    assert raw[:2] == b"\xa5\x5a" and raw[2] == 1 and raw[3] == 0x01
    assert struct.unpack_from("<H", raw, 4)[0] == 330
    assert struct.unpack_from("<HIBBBB", raw, 6) == (0x1234, 0xDEADBEEF, 16, 16, 10, 1)
    # first 10-bit group: low bytes then the packed high pairs
    s0, s1, s2, s3 = samples.ravel()[:4]
    assert list(raw[16:20]) == [s0 & 0xFF, s1 & 0xFF, s2 & 0xFF, s3 & 0xFF]
    assert raw[20] == (s0 >> 8) | (s1 >> 8) << 2 | (s2 >> 8) << 4 | (s3 >> 8) << 6
    assert struct.unpack_from("<H", raw, len(raw) - 2)[0] == binascii.crc_hqx(raw[2:-2], 0)


@given(st.integers(1, 16), st.integers(1, 16), st.data())
def test_pack_unpack_round_trip(rows, cols, data):
    vals = data.draw(st.lists(st.integers(0, 1023), min_size=rows * cols, max_size=rows * cols))
    arr = np.array(vals, np.uint16).reshape(rows, cols)
    packed = P.pack_samples(arr)
    assert len(packed) == P.packed_size(rows * cols, 10)
    back = P.unpack_samples(np.frombuffer(packed, np.uint8), rows * cols)
    assert np.array_equal(back, arr.ravel())


def test_info_round_trip_and_length():
    info = P.Info((1, 2, 3), 1, 0xCAFEF00D, "pad3", 16, 16, 10, P.Mode.PRECISE, 33333, 2_000_000, True)
    payload = info.to_payload()
    assert len(payload) == 37
    assert P.Info.from_payload(payload) == info


def test_pad_id_too_long_is_refused():
    try:
        P.encode_pad_id("x" * 17)
    except ValueError as exc:
        assert "longer than 16" in str(exc)
    else:
        raise AssertionError("a 17-character pad id must be refused")
