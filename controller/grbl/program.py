"""A G-code job prepared for streaming: cleaned lines, checks, time estimate, bounds."""

from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass
from pathlib import Path

from embroform.errors import InputError

from .codes import MAX_LINE_CHARS, REALTIME_BYTES
from .gcode import GcodeSyntaxError, MotionState, apply, clean, words


@dataclass(frozen=True)
class ProgramLine:
    """One line to send."""

    source_line: int
    """1-based line number in the source file."""
    text: str
    """Cleaned text, without newline (what is sent, plus ``\\n``)."""
    seconds: float
    """Estimated execution time (constant-speed model)."""

    @property
    def is_system(self) -> bool:
        """``$`` commands are sent in send-response mode (they may write EEPROM)."""
        return self.text.startswith("$")


@dataclass(frozen=True)
class Program:
    """A job ready to stream.

    Attributes
    ----------
    lines : tuple of ProgramLine
        Lines with content, in order (comments and blank lines dropped).
    bounds : (4,) tuple of float or None
        ``(xmin, ymin, xmax, ymax)`` of every feed move (G1/G2/G3) in work mm,
        used to frame the job; ``None`` when the job has no feed moves.
    name : str
        Where the program came from (a file name), for messages.
    """

    lines: tuple[ProgramLine, ...]
    bounds: tuple[float, float, float, float] | None
    name: str = "<text>"
    max_power: float = 0.0
    """Largest S word while the laser is enabled (M3/M4)."""

    @property
    def total_bytes(self) -> int:
        """Bytes on the wire, newlines included."""
        return sum(len(line.text) + 1 for line in self.lines)

    @property
    def est_seconds(self) -> float:
        return sum(line.seconds for line in self.lines)

    def cumulative_seconds(self) -> list[float]:
        """Estimated time up to and including each line, ``(n + 1,)`` with a leading 0."""
        return [0.0, *itertools.accumulate(line.seconds for line in self.lines)]


def prepare(text: str, *, name: str = "<text>", rapid=(6000.0, 6000.0, 600.0)) -> Program:
    """Clean and check G-code text for GRBL.

    Parameters
    ----------
    text : str
        The G-code.
    name : str
        Name of its source, used in messages.
    rapid : (3,) tuple of float
        Maximum rates (``$110``-``$112``, mm/min) for the G0 time estimate.

    Raises
    ------
    InputError
        A line that GRBL cannot take: over 79 characters, containing a
        realtime character (``?``, ``!``, ``~``) or a non-ASCII byte, or that
        does not parse. The message names the line.
    """
    state = MotionState(rapid=tuple(rapid))
    out: list[ProgramLine] = []
    xs: list[float] = []
    ys: list[float] = []
    max_power = 0.0
    for number, raw in enumerate(text.splitlines(), start=1):
        line = clean(raw)
        if not line or line == "%":
            continue
        where = f"{name}, line {number} ({raw.strip()[:60]!r})"
        if any(ord(ch) > 126 or ord(ch) < 32 or ord(ch) in REALTIME_BYTES for ch in line):
            raise InputError(
                f"{where} contains a character GRBL treats as a realtime command or cannot take.",
                "Remove '?', '!', '~' and non-ASCII characters outside comments.",
            )
        if len(line) > MAX_LINE_CHARS:
            raise InputError(
                f"{where} is {len(line)} characters after removing comments and spaces; "
                f"GRBL accepts at most {MAX_LINE_CHARS}.",
                "Split the move into shorter lines or write fewer decimals.",
            )
        seconds = 0.0
        if not line.startswith("$"):
            try:
                ws = words(line)
            except GcodeSyntaxError as exc:
                raise InputError(f"{where} is not valid G-code: {exc}.", "Fix the line.") from exc
            trial = copy.deepcopy(state)
            try:
                move = apply(trial, ws)
            except GcodeSyntaxError:
                # a command the time model does not know: GRBL decides (a '$C' check pass finds it)
                out.append(ProgramLine(number, line, 0.0))
                continue
            state = trial
            seconds = move.seconds
            if move.laser in (3, 4):
                max_power = max(max_power, move.power)
            if move.kind in (1, 2, 3):
                xs += [move.start[0], move.end[0]]
                ys += [move.start[1], move.end[1]]
        out.append(ProgramLine(number, line, seconds))
    bounds = (min(xs), min(ys), max(xs), max(ys)) if xs else None
    return Program(tuple(out), bounds, name, max_power)


def load(path: str | Path, **kwargs) -> Program:
    """:func:`prepare` the text of a file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii", errors="strict")
    except FileNotFoundError as exc:
        raise InputError(f"G-code file {path} does not exist.", "Check the path.") from exc
    except UnicodeDecodeError as exc:
        raise InputError(
            f"G-code file {path} is not plain ASCII (byte {exc.start}).",
            "GRBL takes ASCII only; re-export the file.",
        ) from exc
    except OSError as exc:
        raise InputError(f"G-code file {path} cannot be read: {exc.strerror}.", "Check the file.") from exc
    return prepare(text, name=path.name, **kwargs)
