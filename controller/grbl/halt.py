"""Halting GRBL: feed hold, then soft reset, each confirmed by what GRBL answers.

Every way a job stops early (an abort, ``error:N``, a stall, a lost link)
ends here, through :meth:`GrblDriver.halt`. The sequence is

1. ``!`` (feed hold), written as a realtime byte: motion decelerates and, in
   laser mode, the laser goes off at once;
2. status queries until GRBL reports the hold complete (``Hold:0``, or a
   state with no motion: ``Idle``, ``Alarm``, ``Check``, ``Door``), for at most
   ``hold_timeout`` seconds, or until a second abort request cuts it short
   (while homing, ``Home``, GRBL ignores the hold: the reset goes at once);
3. Ctrl-X (soft reset): GRBL drops everything queued and switches the laser
   output off; it answers with ``ALARM:3`` if motion was under way, then its
   banner; the driver waits ``banner_timeout`` seconds for that answer.

The :class:`HaltReport` says what was written and what came back. Only an
answer to the reset confirms the laser off; a halt that could not write or
heard nothing back says so, and callers must tell the operator loudly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

from ..errors import ConnectionLost, DeviceError, DeviceStalled
from .codes import Realtime

if TYPE_CHECKING:
    from .driver import GrblDriver

_STOPPED = ("Idle", "Alarm", "Check", "Door")
"""States in which nothing moves, so a feed hold has nothing left to do."""


class HaltReport(NamedTuple):
    """What a halt wrote to GRBL and what GRBL answered."""

    hold_sent: bool
    """The feed hold ``!`` was written."""
    held: bool
    """GRBL reported the hold complete (``Hold:0``) or a state without motion."""
    reset_sent: bool
    """The soft reset (Ctrl-X) was written."""
    answered: bool
    """GRBL answered the reset (its banner, or ``ALARM:3``): the laser output is off."""
    alarm: int | None
    """``ALARM:N`` GRBL raised during the halt (3: the reset stopped motion)."""
    error: DeviceError | None
    """Why the laser off could not be confirmed (``None`` when it was)."""
    seconds: float
    """From the start of the halt to GRBL's answer (or to giving up)."""
    state: str | None = None
    """GRBL's state in a status report after its answer (``Alarm`` after ``ALARM:3``, ``Idle``)."""

    @property
    def laser_off(self) -> bool:
        """Whether GRBL confirmed the laser off."""
        return self.answered

    def describe(self) -> str:
        """One sentence for the operator: what was sent, what came back."""
        if self.answered:
            held = "held (Hold:0)" if self.held else "did not report a completed hold"
            alarm = f"ALARM:{self.alarm} and its banner" if self.alarm is not None else "its banner"
            return (f"GRBL {held}, then answered the soft reset with {alarm} after {self.seconds:.2f} s: "
                    "the laser is off.")
        reason = self.error.message.rstrip(".") if self.error is not None else "no answer"
        if not (self.hold_sent or self.reset_sent):
            return f"could NOT confirm the laser off: neither feed hold nor soft reset could be written ({reason})."
        sent = " and ".join(name for name, done in (("feed hold", self.hold_sent), ("soft reset", self.reset_sent))
                            if done)
        return f"could NOT confirm the laser off: {sent} written, but no answer from GRBL ({reason})."


def halt(d: GrblDriver) -> HaltReport:
    """Feed hold, wait for the hold, soft reset, wait for GRBL's answer; never raises."""
    start = d.clock()
    with d._cond:
        banners, alarms = d._banners, len(d._alarms)
    error = _write(d, Realtime.HOLD)
    hold_sent = error is None
    held = False
    if hold_sent:
        try:
            held = _wait_hold(d)
        except ConnectionLost as exc:
            error = exc
    reset_error = _write(d, Realtime.RESET)
    reset_sent = reset_error is None
    error = reset_error or error
    answered = False
    if reset_sent:
        def answer() -> bool:
            return d._banners > banners or 3 in d._alarms[alarms:]
        try:
            answered = d._wait(answer, d.banner_timeout)
            if not answered:
                error = DeviceStalled(f"GRBL on {d.transport.name} did not answer the soft reset within "
                                      f"{d.banner_timeout:g} s.",
                                      "Switch the laser off at the machine (its power switch or emergency "
                                      "stop) now, then check the cable and the controller.")
        except ConnectionLost as exc:
            error = exc
    seconds = d.clock() - start
    state = None
    if answered:
        error = None
        try:
            state = d.query_status(timeout=0.5).state
        except (ConnectionLost, DeviceStalled):
            pass  # the answer to the reset is the confirmation; the state is only shown
    with d._cond:
        new = d._alarms[alarms:]
    return HaltReport(hold_sent, held, reset_sent, answered, new[-1] if new else None, error, seconds, state)




def _write(d: GrblDriver, byte: Realtime) -> ConnectionLost | None:
    """Write one realtime byte; the error if the link is gone."""
    try:
        d.realtime(byte)
    except ConnectionLost as exc:
        return exc
    return None


def _wait_hold(d: GrblDriver) -> bool:
    """Poll status until the hold is complete; ``False`` on timeout or a second abort request."""
    deadline = d.clock() + d.hold_timeout
    while not d._reset_now.is_set():
        left = deadline - d.clock()
        if left <= 0:
            return False
        try:
            report = d.query_status(timeout=min(0.5, left))
        except DeviceStalled:
            return False
        if report.state in _STOPPED or (report.state == "Hold" and report.substate == 0):
            return True
        if report.state == "Home":
            return False  # GRBL ignores a feed hold while homing: only the reset stops the cycle
        d._reset_now.wait(0.02)
    return False
