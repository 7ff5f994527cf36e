"""G-code words and a motion model, shared by the driver's job analysis and the
simulator's interpreter.

The motion model runs at constant speed (no acceleration): a G1 move takes
``length / F``, a G0 move the slowest axis at its ``$11x`` maximum rate, an arc
its arc length over F, and ``G4 P`` its dwell. Real machines are a little
slower because of acceleration; the estimate is an ETA, not a promise.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

_WORD = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))")


class GcodeSyntaxError(ValueError):
    """A line that is not a sequence of letter-number words; ``code`` is GRBL's error code."""

    def __init__(self, code: int, text: str) -> None:
        super().__init__(text)
        self.code = code


def clean(raw: str) -> str:
    """Remove comments (``(...)`` and ``;...``) and whitespace, upper-case the rest.

    This is what GRBL does to a line before parsing it; senders do it first so
    that comments do not take receive-buffer space.
    """
    out = []
    depth = 0
    for ch in raw:
        if ch == ";" and depth == 0:
            break
        if ch == "(":
            depth += 1
            continue
        if ch == ")" and depth:
            depth -= 1
            continue
        if depth or ch in " \t\r\n":
            continue
        out.append(ch.upper())
    return "".join(out)


def words(line: str) -> list[tuple[str, float]]:
    """Split a cleaned line into ``(letter, value)`` words.

    Raises
    ------
    GcodeSyntaxError
        With GRBL's code 1 (a number without a letter) or 2 (a letter without a
        valid number).
    """
    out: list[tuple[str, float]] = []
    pos = 0
    while pos < len(line):
        match = _WORD.match(line, pos)
        if match is None:
            if line[pos].isalpha():
                raise GcodeSyntaxError(2, f"bad number after {line[pos]!r}")
            raise GcodeSyntaxError(1, f"expected a letter at {line[pos:]!r}")
        out.append((match.group(1), float(match.group(2))))
        pos = match.end()
    return out


@dataclass
class MotionState:
    """Modal state of a G-code interpreter (mm, mm/min).

    ``pos`` is the work position; ``laser`` is ``M3``/``M4`` active (``M5`` off);
    ``power`` the last S word.
    """

    pos: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    motion: int = 0
    absolute: bool = True
    inches: bool = False
    feed: float = 0.0
    power: float = 0.0
    laser: int = 5
    rapid: tuple[float, float, float] = (6000.0, 6000.0, 600.0)


@dataclass(frozen=True)
class Move:
    """What one line does to the machine, as the motion model sees it."""

    kind: int
    """0 rapid, 1 linear, 2/3 arc, 4 dwell, -1 nothing that takes time."""
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    seconds: float
    feed: float
    """Programmed feed (mm/min) for G1-G3, rapid rate for G0."""
    power: float
    laser: int
    """3 or 4 while the laser is enabled, 5 when off."""


MOTION_G = {0, 1, 2, 3}
SUPPORTED_G = {0, 1, 2, 3, 4, 10, 17, 18, 19, 20, 21, 28, 30, 53, 54, 55, 56, 57, 58, 59, 80, 90, 91, 92, 93, 94}
SUPPORTED_M = {0, 1, 2, 3, 4, 5, 7, 8, 9, 30}
SUPPORTED_LETTERS = set("FGIJKLMNPRSTXYZ")


def apply(state: MotionState, ws: list[tuple[str, float]]) -> Move:
    """Apply one line's words to ``state`` and return the move it makes.

    Raises
    ------
    GcodeSyntaxError
        Code 20 for an unsupported command or word, 22 for a feed move
        without a feed rate.
    """
    target: dict[str, float] = {}
    offsets: dict[str, float] = {}
    dwell = 0.0
    motion = None
    for letter, value in ws:
        if letter not in SUPPORTED_LETTERS:
            raise GcodeSyntaxError(20, f"unsupported word {letter}")
        if letter == "G":
            code = int(round(value * 10))
            if code % 10 or code // 10 not in SUPPORTED_G:
                raise GcodeSyntaxError(20, f"unsupported G{value:g}")
            g = code // 10
            if g in MOTION_G:
                motion = g
            elif g == 4:
                motion = 4
            elif g in (20, 21):
                state.inches = g == 20
            elif g in (90, 91):
                state.absolute = g == 90
        elif letter == "M":
            if value != int(value) or int(value) not in SUPPORTED_M:
                raise GcodeSyntaxError(20, f"unsupported M{value:g}")
            if int(value) in (3, 4, 5):
                state.laser = int(value)
            elif int(value) in (2, 30):
                state.laser = 5
        elif letter == "F":
            state.feed = value * (25.4 if state.inches else 1.0)
        elif letter == "S":
            state.power = value
        elif letter in "XYZ":
            target[letter] = value * (25.4 if state.inches else 1.0)
        elif letter in "IJK":
            offsets[letter] = value * (25.4 if state.inches else 1.0)
        elif letter == "P":
            dwell = value
    start = tuple(state.pos)
    if motion == 4:
        return Move(4, start, start, max(0.0, dwell), 0.0, state.power, state.laser)  # type: ignore[arg-type]
    if motion is not None:
        state.motion = motion
    if not target:
        return Move(-1, start, start, 0.0, 0.0, state.power, state.laser)  # type: ignore[arg-type]
    end = list(state.pos)
    for i, axis in enumerate("XYZ"):
        if axis in target:
            end[i] = target[axis] if state.absolute else end[i] + target[axis]
    state.pos = end
    delta = [e - s for e, s in zip(end, start, strict=True)]
    if state.motion == 0:
        seconds = max(abs(d) / r for d, r in zip(delta, state.rapid, strict=True)) * 60.0
        feed = min(state.rapid)
    else:
        if state.feed <= 0.0:
            raise GcodeSyntaxError(22, "feed rate not set")
        if state.motion in (2, 3) and offsets:
            length = _arc_length(start, end, offsets, clockwise=state.motion == 2)
        else:
            length = math.dist(start, end)
        seconds = length / state.feed * 60.0
        feed = state.feed
    return Move(state.motion, start, tuple(end), seconds, feed, state.power, state.laser)  # type: ignore[arg-type]


def _arc_length(start, end, offsets, *, clockwise: bool) -> float:
    cx = start[0] + offsets.get("I", 0.0)
    cy = start[1] + offsets.get("J", 0.0)
    radius = math.hypot(start[0] - cx, start[1] - cy)
    a0 = math.atan2(start[1] - cy, start[0] - cx)
    a1 = math.atan2(end[1] - cy, end[0] - cx)
    sweep = a0 - a1 if clockwise else a1 - a0
    if sweep <= 1e-12:
        sweep += 2.0 * math.pi
    return math.hypot(radius * sweep, end[2] - start[2])
