"""Parsing what GRBL 1.1 says, one line at a time.

:func:`parse_line` turns one received line (without its line ending) into a
small immutable value: :class:`Ok`, :class:`ErrorReply`, :class:`AlarmReply`,
:class:`Banner`, :class:`StatusReport`, :class:`Message`, :class:`Feedback`,
:class:`SettingLine`, or :class:`Unknown` for anything else (noise on the
line, a partial line after a reset). Nothing here does I/O.
"""

from __future__ import annotations

import re
from typing import NamedTuple

from .codes import alarm_meaning, error_meaning


class Ok(NamedTuple):
    """``ok``: the oldest unacknowledged line was executed or queued."""


class ErrorReply(NamedTuple):
    """``error:N``: the oldest unacknowledged line was rejected."""

    code: int
    """GRBL 1.1 error code."""

    @property
    def meaning(self) -> str:
        return error_meaning(self.code)


class AlarmReply(NamedTuple):
    """``ALARM:N``: the controller entered the alarm state."""

    code: int
    """GRBL 1.1 alarm code."""

    @property
    def meaning(self) -> str:
        return alarm_meaning(self.code)


class Banner(NamedTuple):
    """``Grbl 1.1h ['$' for help]``: sent at power-up and after every soft reset."""

    version: str
    """Version text, e.g. ``"1.1h"``."""


class Message(NamedTuple):
    """``[MSG:...]``: a non-queried message (``Caution: Unlocked``, ``Pgm End``...)."""

    text: str


class Feedback(NamedTuple):
    """Any other bracketed line: ``[GC:...]``, ``[VER:...]``, ``[OPT:...]``, ``[echo:...]``..."""

    kind: str
    """The tag before the first colon (``"GC"``, ``"VER"``...), or ``""``."""
    text: str
    """What follows the colon."""


class SettingLine(NamedTuple):
    """One line of the ``$$`` listing: ``$32=1``."""

    number: int
    value: float


class Unknown(NamedTuple):
    """A line the driver does not understand (noise, a fragment)."""

    text: str


class StatusReport(NamedTuple):
    """A parsed real-time status report ``<State|MPos:...|Bf:...|FS:...|...>``.

    Fields GRBL did not send are ``None``. Positions are machine (``mpos``) or
    work (``wpos``) coordinates in mm; GRBL sends one of them (``$10``) and
    ``WCO`` now and then, from which the other can be derived.
    """

    state: str
    """``Idle``, ``Run``, ``Hold``, ``Jog``, ``Alarm``, ``Door``, ``Check``, ``Home`` or ``Sleep``."""
    substate: int | None
    """``Hold:0`` (hold complete) / ``Hold:1`` (decelerating), ``Door:N``."""
    mpos: tuple[float, ...] | None
    wpos: tuple[float, ...] | None
    wco: tuple[float, ...] | None
    planner_free: int | None
    """Free planner blocks (``Bf`` first value)."""
    rx_free: int | None
    """Free bytes in the serial receive buffer (``Bf`` second value)."""
    line_no: int | None
    """``Ln``: the line number being executed, when line numbers are sent."""
    feed: float | None
    """``F`` or ``FS`` first value: current feed, mm/min."""
    spindle: float | None
    """``FS`` second value: current spindle speed / laser power S."""
    overrides: tuple[int, int, int] | None
    """``Ov``: feed, rapid and spindle override percent."""
    pins: str | None
    accessories: str | None
    """``A``: ``S`` spindle/laser on CW, ``C`` CCW, ``F`` flood, ``M`` mist."""

    def work_position(self, wco: tuple[float, ...] | None = None) -> tuple[float, ...] | None:
        """Work position: ``wpos`` if sent, else ``mpos - wco``."""
        if self.wpos is not None:
            return self.wpos
        offset = self.wco or wco
        if self.mpos is not None and offset is not None:
            return tuple(m - o for m, o in zip(self.mpos, offset, strict=False))
        return self.mpos


Reply = Ok | ErrorReply | AlarmReply | Banner | Message | Feedback | SettingLine | StatusReport | Unknown

_BANNER = re.compile(r"^Grbl\s+(\S+)")
_SETTING = re.compile(r"^\$(\d+)=(-?\d+(?:\.\d*)?)\s*(?:\(.*\))?$")


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(","))


def parse_status(text: str) -> StatusReport | Unknown:
    """Parse ``<...>`` (with the brackets) into a :class:`StatusReport`."""
    if not (text.startswith("<") and text.endswith(">")):
        return Unknown(text)
    fields = text[1:-1].split("|")
    head = fields[0]
    state, _, sub = head.partition(":")
    values: dict[str, object] = {
        "mpos": None, "wpos": None, "wco": None, "planner_free": None, "rx_free": None,
        "line_no": None, "feed": None, "spindle": None, "overrides": None, "pins": None,
        "accessories": None,
    }
    try:
        substate = int(sub) if sub else None
        for field in fields[1:]:
            key, _, val = field.partition(":")
            if key == "MPos":
                values["mpos"] = _floats(val)
            elif key == "WPos":
                values["wpos"] = _floats(val)
            elif key == "WCO":
                values["wco"] = _floats(val)
            elif key == "Bf":
                planner, rx = val.split(",")
                values["planner_free"], values["rx_free"] = int(planner), int(rx)
            elif key == "Ln":
                values["line_no"] = int(val)
            elif key == "F":
                values["feed"] = float(val)
            elif key == "FS":
                feed, spindle = _floats(val)
                values["feed"], values["spindle"] = feed, spindle
            elif key == "Ov":
                f, r, s = (int(v) for v in val.split(","))
                values["overrides"] = (f, r, s)
            elif key == "Pn":
                values["pins"] = val
            elif key == "A":
                values["accessories"] = val
    except ValueError:
        return Unknown(text)
    if not state.isalpha():
        return Unknown(text)
    return StatusReport(state=state, substate=substate, **values)  # type: ignore[arg-type]


def parse_line(text: str) -> Reply:
    """Classify one line GRBL sent (line ending already removed).

    Parameters
    ----------
    text : str
        The received line, decoded as ASCII with replacement characters.

    Returns
    -------
    Reply
        One of the value types of this module; :class:`Unknown` for noise.
    """
    line = text.strip()
    if line == "ok":
        return Ok()
    if line.startswith("error:"):
        try:
            return ErrorReply(int(line[6:]))
        except ValueError:
            return Unknown(text)
    if line.startswith("ALARM:"):
        try:
            return AlarmReply(int(line[6:]))
        except ValueError:
            return Unknown(text)
    if line.startswith("<"):
        return parse_status(line)
    if line.startswith("[") and line.endswith("]"):
        body = line[1:-1]
        kind, sep, rest = body.partition(":")
        if not sep:
            return Feedback("", body)
        if kind == "MSG":
            return Message(rest)
        return Feedback(kind, rest)
    match = _BANNER.match(line)
    if match:
        return Banner(match.group(1))
    match = _SETTING.match(line)
    if match:
        return SettingLine(int(match.group(1)), float(match.group(2)))
    return Unknown(text)
