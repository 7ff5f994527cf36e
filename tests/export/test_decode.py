"""The independent EXP, DST and JEF decoders against hand-made bytes from the format descriptions."""

from __future__ import annotations

import numpy as np
import pytest
from pyembroidery import DstWriter

from embroform.export.decode import decode_dst, decode_exp, decode_jef
from embroform.export.errors import DecodeError
from embroform.stitches import StitchKind as K


def test_exp_records_from_the_melco_description():
    # The worked example of the Melco EXP description: stitches, a jump, a colour change.
    data = bytes.fromhex("007F007F7F0080027F007F00800100810081810080028100 8100".replace(" ", ""))
    d = decode_exp(data)
    assert d.kinds.tolist() == [
        K.STITCH,
        K.STITCH,
        K.STITCH,
        K.JUMP,
        K.STITCH,
        K.COLOR_CHANGE,
        K.STITCH,
        K.STITCH,
        K.JUMP,
        K.STITCH,
    ]
    assert d.deltas[:3].tolist() == [[0, 127], [0, 127], [127, 0]]
    assert d.deltas[6].tolist() == [0, -127]
    assert d.xy[4].tolist() == [381, 254]
    assert d.xy[-1].tolist() == [0, 0]  # the 1 x 1.5 inch rectangle closes


def test_exp_trim_and_errors():
    d = decode_exp(bytes.fromhex("0A0B80800700F6F5"))
    assert d.kinds.tolist() == [K.STITCH, K.TRIM, K.STITCH]
    assert d.xy[-1].tolist() == [0, 0]
    with pytest.raises(DecodeError):
        decode_exp(b"\x01")
    with pytest.raises(DecodeError):
        decode_exp(b"\x80\x04\x01")
    with pytest.raises(DecodeError):
        decode_exp(b"\x80\x33\x00\x00")


def _dst(records: bytes) -> bytes:
    return b"LA:test\r".ljust(511, b" ") + b"\x1a" + records


def test_dst_worked_examples():
    d = decode_dst(_dst(bytes.fromhex("A81223 A812A3 0000C3 0000F3".replace(" ", ""))))
    assert d.kinds.tolist() == [K.STITCH, K.JUMP, K.COLOR_CHANGE, K.END]
    assert d.deltas[0].tolist() == [-12, 64]
    assert d.deltas[1].tolist() == [-12, 64]
    assert d.header["LA"] == "test"


def test_dst_digits_cover_every_delta():
    # Our decoder against an independent encoding (pyembroidery's) of every delta on each axis.
    for v in range(-121, 122):
        for x, y in ((v, 0), (0, v), (v, -v)):
            rec = DstWriter.encode_record(x, -y, 0)  # pyembroidery's y points down
            assert decode_dst(_dst(rec + b"\x00\x00\xf3")).deltas[0].tolist() == [x, y]


def test_dst_errors():
    with pytest.raises(DecodeError, match="end record"):
        decode_dst(_dst(b"\x00\x00\x03"))
    with pytest.raises(DecodeError, match="multiple of 3"):
        decode_dst(_dst(b"\x00\x00\xf3\x00"))
    with pytest.raises(DecodeError, match="follow"):
        decode_dst(_dst(b"\x00\x00\xf3\x00\x00\x03"))
    with pytest.raises(DecodeError):
        decode_dst(b"short")


def test_jef_stream():
    header = bytearray(0x74)
    header[0:4] = (0x74).to_bytes(4, "little")
    header[24:28] = (2).to_bytes(4, "little")
    body = bytes.fromhex("0505 80020A0B 0000 80010000 FBFB 8010")
    d = decode_jef(bytes(header) + body)
    assert d.kinds.tolist() == [K.STITCH, K.JUMP, K.STITCH, K.COLOR_CHANGE, K.STITCH, K.END]
    assert np.array_equal(d.xy[-1], [10, 11])
    assert d.header["colours"] == 2
    with pytest.raises(DecodeError, match="end record"):
        decode_jef(bytes(header) + bytes.fromhex("0505"))
