"""Independent decoders for EXP, DST and JEF, written from the format descriptions.

These decoders share no code with pyembroidery: they read the bytes a
machine reads and return every record, so the export can check what was
written against the stitch plan. Coordinates are in 0.1 mm, y up (the
files' own convention), positions relative to the design's start point,
which the export puts at the hoop centre.

EXP (Melco / Bernina "expanded"), no header, 2-byte records:
    ``dx dy`` signed bytes (two's complement) = move and penetrate;
    ``0x80 c dx dy`` = a control record: ``c = 0x01`` colour change (stop),
    ``0x02`` or ``0x04`` jump (move without penetration), ``0x80`` trim.
    The largest move per record is 127 (12.7 mm).

DST (Tajima), a 512-byte text header (``LA:``, ``ST:``, ``CO:``, ``+X:``,
``-X:``, ``+Y:``, ``-Y:``, ... fields ended by CR, then 0x1A and padding),
then 3-byte records. Each coordinate is a sum of balanced-ternary digits
(+-1, +-3, +-9, +-27, +-81, so at most +-121 per record):

    ====== ==== ==== ==== ==== ==== ==== ==== ====
    bit     7    6    5    4    3    2    1    0
    ====== ==== ==== ==== ==== ==== ==== ==== ====
    byte 0 y+1  y-1  y+9  y-9  x-9  x+9  x-1  x+1
    byte 1 y+3  y-3  y+27 y-27 x-27 x+27 x-3  x+3
    byte 2 jump stop y+81 y-81 x-81 x+81  1    1
    ====== ==== ==== ==== ==== ==== ==== ==== ====

    A record with bits 7 and 6 of byte 2 set is a colour change
    (``00 00 C3``); ``00 00 F3`` ends the design. Readers and machines take
    three or more jump records in a row as a trim.

JEF (Janome): a little-endian header whose first 32-bit word is the offset
of the stitch data; stitches as in EXP (signed ``dx dy``), with ``0x80 0x01
dx dy`` colour change, ``0x80 0x02 dx dy`` jump, ``0x80 0x10`` end.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..results import freeze
from ..stitches import StitchKind
from .errors import DecodeError

DST_HEADER_BYTES = 512


@dataclass(frozen=True)
class Decoded:
    """Every record of a machine file.

    Attributes
    ----------
    format : str
        ``exp``, ``dst`` or ``jef``.
    deltas : (n, 2) int64
        The move of each record, 0.1 mm, y up.
    xy : (n, 2) int64
        The position after each record, 0.1 mm, y up.
    kinds : (n,) int8
        :class:`embroform.stitches.StitchKind` of each record.
    header : dict
        Header fields (DST: the two-letter fields as text).
    """

    format: str
    deltas: np.ndarray
    xy: np.ndarray
    kinds: np.ndarray
    header: dict[str, Any] = field(default_factory=dict)

    def penetrations(self) -> np.ndarray:
        """(p, 2) int64: every needle penetration, in order."""
        return self.xy[self.kinds == StitchKind.STITCH]

    def count(self, kind: StitchKind) -> int:
        return int((self.kinds == kind).sum())


def _finish(
    fmt: str, deltas: list[tuple[int, int]], kinds: list[int], header: dict[str, Any]
) -> Decoded:
    d = np.asarray(deltas, dtype=np.int64).reshape(-1, 2)
    return Decoded(
        format=fmt,
        deltas=freeze(d),
        xy=freeze(np.cumsum(d, axis=0)),
        kinds=freeze(np.asarray(kinds, dtype=np.int8)),
        header=header,
    )


def _signed(b: int) -> int:
    return b - 256 if b > 127 else b


def _two_byte_stream(
    fmt: str, data: bytes, start: int, commands: dict[int, StitchKind], end_code: int | None
):
    deltas: list[tuple[int, int]] = []
    kinds: list[int] = []
    i = start
    n = len(data)
    ended = False
    while i < n:
        if i + 1 >= n:
            raise DecodeError(f"{fmt.upper()} data ends in the middle of a record at byte {i}.")
        b0, b1 = data[i], data[i + 1]
        if b0 != 0x80:
            deltas.append((_signed(b0), _signed(b1)))
            kinds.append(StitchKind.STITCH)
            i += 2
            continue
        if end_code is not None and b1 == end_code:
            deltas.append((0, 0))
            kinds.append(StitchKind.END)
            i += 2
            ended = True
            break
        if b1 not in commands:
            raise DecodeError(
                f"{fmt.upper()} control record 0x80 0x{b1:02X} at byte {i} is not one this project writes."
            )
        if i + 3 >= n:
            raise DecodeError(f"{fmt.upper()} data ends inside the control record at byte {i}.")
        deltas.append((_signed(data[i + 2]), _signed(data[i + 3])))
        kinds.append(commands[b1])
        i += 4
    return deltas, kinds, ended, i


_EXP_COMMANDS = {
    0x01: StitchKind.COLOR_CHANGE,
    0x02: StitchKind.JUMP,
    0x04: StitchKind.JUMP,
    0x80: StitchKind.TRIM,
}


def decode_exp(data: bytes) -> Decoded:
    """Decode an EXP file.

    Raises
    ------
    DecodeError
        For a truncated record or an unknown control code.
    """
    deltas, kinds, _, _ = _two_byte_stream("exp", bytes(data), 0, _EXP_COMMANDS, None)
    # A trim or colour-change record's payload is not a move.
    for j, k in enumerate(kinds):
        if k == StitchKind.TRIM:
            deltas[j] = (0, 0)
    return _finish("exp", deltas, kinds, {})


_JEF_COMMANDS = {0x01: StitchKind.COLOR_CHANGE, 0x02: StitchKind.JUMP}


def decode_jef(data: bytes) -> Decoded:
    """Decode a JEF file (header offset, colour count, then the stitch stream)."""
    data = bytes(data)
    if len(data) < 0x74:
        raise DecodeError(
            f"A JEF file has a header of at least 116 bytes; this one has {len(data)} bytes."
        )
    offset = int.from_bytes(data[0:4], "little")
    colours = int.from_bytes(data[24:28], "little")
    points = int.from_bytes(data[28:32], "little")
    if not 0x74 <= offset <= len(data):
        raise DecodeError(
            f"The JEF stitch offset {offset} lies outside the file ({len(data)} bytes)."
        )
    deltas, kinds, ended, stop = _two_byte_stream("jef", data, offset, _JEF_COMMANDS, 0x10)
    if not ended:
        raise DecodeError("The JEF stitch data has no end record (0x80 0x10).")
    if stop != len(data):
        raise DecodeError(f"{len(data) - stop} bytes follow the JEF end record.")
    return _finish("jef", deltas, kinds, {"colours": colours, "points": points, "offset": offset})


# --------------------------------------------------------------------- DST

# (byte, bit) -> (axis, value); axis 0 = x, 1 = y
_DST_DIGITS = {
    (0, 0): (0, 1), (0, 1): (0, -1), (0, 2): (0, 9), (0, 3): (0, -9),
    (0, 4): (1, -9), (0, 5): (1, 9), (0, 6): (1, -1), (0, 7): (1, 1),
    (1, 0): (0, 3), (1, 1): (0, -3), (1, 2): (0, 27), (1, 3): (0, -27),
    (1, 4): (1, -27), (1, 5): (1, 27), (1, 6): (1, -3), (1, 7): (1, 3),
    (2, 2): (0, 81), (2, 3): (0, -81), (2, 4): (1, -81), (2, 5): (1, 81),
}  # fmt: skip


def _dst_delta(rec: bytes) -> tuple[int, int]:
    out = [0, 0]
    for (byte, bit), (axis, value) in _DST_DIGITS.items():
        if rec[byte] >> bit & 1:
            out[axis] += value
    return out[0], out[1]


def _dst_header(head: bytes) -> dict[str, Any]:
    end = head.find(b"\x1a")
    text = head[: end if end >= 0 else len(head)].decode("ascii", errors="replace")
    fields: dict[str, Any] = {}
    for line in text.split("\r"):
        if len(line) >= 3 and line[2] == ":":
            fields[line[:2]] = line[3:].strip()
    return fields


def decode_dst(data: bytes) -> Decoded:
    """Decode a DST file.

    Raises
    ------
    DecodeError
        For a short header, a partial record, a sequin record, a missing end
        record or bytes after it.
    """
    data = bytes(data)
    if len(data) < DST_HEADER_BYTES + 3:
        raise DecodeError(
            f"A DST file has a 512-byte header and records; this one has {len(data)} bytes."
        )
    header = _dst_header(data[:DST_HEADER_BYTES])
    body = data[DST_HEADER_BYTES:]
    if len(body) % 3:
        raise DecodeError(f"The DST records are {len(body)} bytes, not a multiple of 3.")
    deltas: list[tuple[int, int]] = []
    kinds: list[int] = []
    for i in range(0, len(body), 3):
        rec = body[i : i + 3]
        b2 = rec[2]
        if b2 & 0x03 != 0x03:
            raise DecodeError(f"DST record {i // 3} lacks its two set bits (byte 2 = 0x{b2:02X}).")
        if b2 == 0xF3 and rec[0] == 0 and rec[1] == 0:
            deltas.append((0, 0))
            kinds.append(StitchKind.END)
            if i + 3 != len(body):
                raise DecodeError(f"{len(body) - i - 3} bytes follow the DST end record.")
            return _finish("dst", deltas, kinds, header)
        flags = b2 & 0xC0
        if flags == 0x40:
            raise DecodeError(
                f"DST record {i // 3} is a sequin record; this project never writes one."
            )
        deltas.append(_dst_delta(rec))
        kinds.append(
            StitchKind.COLOR_CHANGE
            if flags == 0xC0
            else StitchKind.JUMP
            if flags == 0x80
            else StitchKind.STITCH
        )
    raise DecodeError("The DST file has no end record (00 00 F3).")


DECODERS = {"exp": decode_exp, "dst": decode_dst, "jef": decode_jef}
