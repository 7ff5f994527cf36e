"""Streaming a prepared job to GRBL: the feed loop behind :meth:`GrblDriver.stream`.

Character counting keeps the bytes in flight (each line plus its newline) at
or below the receive buffer; every ``ok`` or ``error:N`` retires the oldest
line. ``$`` lines go alone, when nothing is in flight and GRBL reports idle.
The loop also polls status, watches for alarms, a lost link, a mute
controller and one that reports ``Run`` without moving, and reports progress;
every early end goes through the driver's confirmed halt (:mod:`.halt`). It
reads the driver's reply queue and state under the driver's lock; it is
internal to :mod:`controller.grbl`.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING, NamedTuple

from ..errors import ConnectionLost, DeviceError, DeviceStalled, GrblAlarm, GrblError
from .codes import PLANNER_BLOCKS, Realtime, alarm_meaning, error_meaning
from .halt import HaltReport
from .program import Program, ProgramLine
from .protocol import ErrorReply, StatusReport

if TYPE_CHECKING:
    from .driver import GrblDriver


class StreamMode(StrEnum):
    """How lines are paced to GRBL."""

    CHARACTER_COUNTING = "count"
    """Fill the 128-byte receive buffer; the fast, standard way."""
    SEND_RESPONSE = "response"
    """One line at a time, each after the previous ``ok``."""


class Outcome(StrEnum):
    """How a stream ended."""

    DONE = "done"
    FAILED = "failed"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"


class StreamProgress(NamedTuple):
    """Progress of a stream, reported to the ``on_progress`` callback."""

    lines_acked: int
    lines_total: int
    bytes_acked: int
    bytes_total: int
    fraction: float
    """0..1 by estimated machine time (bytes when the job has no timed moves)."""
    eta_s: float | None
    in_flight: int
    """Bytes sent and not yet acknowledged (never over the receive buffer)."""
    report: StatusReport | None
    """The last status report."""


@dataclass(frozen=True)
class StreamResult:
    """How a stream ended and how far it got."""

    outcome: Outcome
    lines_acked: int
    bytes_acked: int
    lines_total: int
    elapsed_s: float
    peak_in_flight: int
    """Most bytes in flight at once (at most ``rx_buffer``)."""
    error: DeviceError | None = None
    alarm: int | None = None
    """``ALARM:N`` seen while halting (3 after a reset during motion)."""
    messages: tuple[str, ...] = field(default=())
    halt: HaltReport | None = None
    """How the machine was halted, when the stream ended early (``None`` otherwise)."""


class _Stream:
    """One run of :meth:`GrblDriver.stream` (state kept off the driver)."""

    def __init__(self, driver, program, mode, on_progress, cancel, wait_idle) -> None:
        self.d: GrblDriver = driver
        self.program: Program = program
        self.mode = mode
        self.on_progress = on_progress
        self.cancel = cancel
        self.wait_idle = wait_idle
        self.cum = program.cumulative_seconds()
        self.total_bytes = program.total_bytes
        self.pending: collections.deque[tuple[ProgramLine, int]] = collections.deque()
        self.in_flight = 0
        self.peak = 0
        self.sent = 0
        self.acked = 0
        self.bytes_acked = 0
        self.report_seen = 0
        self.start = driver.clock()
        self.last_ack_time = self.start
        self.status_at_ack = driver._status_count
        self.best_fraction = 0.0
        self.still_at: tuple[float, ...] | None = None
        """Position of the last status reports while GRBL said ``Run`` or ``Jog``."""
        self.still_since = self.start
        """When that position was first reported."""
        self.overrides: tuple[int, int, int] | None = None

    # The loop: acknowledge, feed, poll, watch for faults, report.
    def run(self) -> StreamResult:
        d = self.d
        lines = self.program.lines
        with d._cond:
            d._replies.clear()
            d._last_rx = d.clock()
            alarms_before = len(d._alarms)
            self.report_seen = d._status_count
        next_poll = d.clock()
        status_at_done = None
        try:
            while True:
                if d._abort.is_set() or self.cancel.cancelled:
                    return self._halted(Outcome.ABORTED, None)
                with d._cond:
                    if d._lost is not None:
                        raise d._lost
                    replies = list(d._replies)
                    d._replies.clear()
                    new_alarms = d._alarms[alarms_before:]
                    count = d._status_count
                    last_rx = d._last_rx
                error = self._acknowledge(replies)
                if error is not None:
                    if self._in_check_mode():
                        error.hint = "Nothing moved (check mode). Fix that line and check the job again."
                        return self._finish(Outcome.FAILED, error)
                    error.hint = (
                        "The machine was stopped at once (feed hold, then soft reset), so nothing "
                        "after that line ran; GRBL is now in alarm and its position may be off. Fix "
                        "the line, home or unlock the machine, and run the job again from the start."
                    )
                    return self._halted(Outcome.FAILED, error)
                if new_alarms:
                    code = new_alarms[-1]
                    return self._finish(Outcome.FAILED, GrblAlarm(code, alarm_meaning(code)), alarm=code)
                self._feed(lines)
                now = d.clock()
                if count != self.report_seen:
                    self.report_seen = count
                    self._report()
                    stall = self._motion_stall(now)
                    if stall is not None:
                        return self._halted(Outcome.FAILED, stall)
                if now >= next_poll:
                    d.realtime(Realtime.STATUS)
                    next_poll = now + d.poll_interval
                if now - last_rx > d.stall_timeout:
                    raise DeviceStalled(
                        f"GRBL on {d.transport.name} stopped answering for {d.stall_timeout:g} s "
                        f"(no 'ok', no status report) after {self.acked} of {len(lines)} lines.",
                        "Feed hold and soft reset were sent. Check the machine and the cable; the "
                        "job was not resumed and nothing was resent.",
                    )
                if self.sent == len(lines) and not self.pending:
                    if not self.wait_idle:
                        return self._finish(Outcome.DONE, None)
                    if status_at_done is None:
                        status_at_done = count
                    report = d._status
                    # a report that arrived after the last 'ok' was made after it: idle with an
                    # empty planner means the last move has run
                    if (count > status_at_done and report is not None and report.state in ("Idle", "Check")
                            and report.planner_free in (None, PLANNER_BLOCKS)):
                        self._report(done=True)
                        return self._finish(Outcome.DONE, None)
                with d._cond:
                    if not d._replies and d._lost is None and not d._abort.is_set():
                        d._cond.wait(min(0.02, max(0.0, next_poll - d.clock())))
        except ConnectionLost as exc:
            lost = ConnectionLost(
                f"Lost the connection to {d.transport.name} after {self.acked} of {len(lines)} "
                f"lines ({exc.message}); the job is interrupted.",
                "Nothing was resent. Feed hold and soft reset were tried, but without a link the "
                "controller may finish the moves it had buffered: check the machine, reconnect, and "
                "re-establish its position before a new run.",
            )
            lost.__cause__ = exc
            return self._halted(Outcome.INTERRUPTED, lost)
        except DeviceStalled as exc:
            return self._halted(Outcome.INTERRUPTED, exc)

    def _idle_since_ack(self) -> bool:
        report = self.d._status
        return (
            self.d._status_count > self.status_at_ack
            and report is not None
            and report.state in ("Idle", "Check")
        )

    def _in_check_mode(self) -> bool:
        report = self.d._status
        return report is not None and report.state == "Check"

    def _acknowledge(self, replies) -> GrblError | None:
        for reply in replies:
            if not self.pending:
                self.d.messages.append(f"unexpected {reply!r} with nothing in flight")
                continue
            line, size = self.pending.popleft()
            self.in_flight -= size
            self.acked += 1
            self.bytes_acked += size
            self.last_ack_time = self.d.clock()
            self.status_at_ack = self.d._status_count
            if isinstance(reply, ErrorReply):
                return GrblError(reply.code, line.source_line, line.text, error_meaning(reply.code))
        return None

    def _feed(self, lines) -> None:
        d = self.d
        while self.sent < len(lines):
            line = lines[self.sent]
            size = len(line.text) + 1
            if line.is_system and (self.pending or not self._idle_since_ack()):
                return  # '$' commands need an idle machine (error:8 otherwise)
            if self.mode is StreamMode.SEND_RESPONSE and self.pending:
                return
            elif self.pending and self.pending[-1][0].is_system:
                return
            if self.in_flight + size > d.rx_buffer or d._abort.is_set():
                return
            d.transport.write(line.text.encode("ascii") + b"\n")
            self.pending.append((line, size))
            self.in_flight += size
            self.peak = max(self.peak, self.in_flight)
            self.sent += 1

    def progress(self, done: bool = False) -> StreamProgress:
        report = self.d._status
        total_time = self.cum[-1]
        n = len(self.program.lines)
        if done:
            fraction, eta = 1.0, 0.0
        elif total_time > 0:
            queued = 0
            if report is not None and report.planner_free is not None:
                queued = max(0, PLANNER_BLOCKS - report.planner_free)
            executed = max(0, self.acked - queued)
            left = total_time - self.cum[min(executed, n)]
            fraction = 1.0 - left / total_time
            eta = left
        else:
            fraction = self.bytes_acked / self.total_bytes if self.total_bytes else 1.0
            eta = None
        if fraction < self.best_fraction:
            # an older report's planner fill can make the estimate step back: never show that
            fraction = self.best_fraction
            eta = total_time * (1.0 - fraction) if total_time > 0 else eta
        self.best_fraction = fraction
        return StreamProgress(
            self.acked, n, self.bytes_acked, self.total_bytes, fraction, eta, self.in_flight, report
        )

    def _report(self, done: bool = False) -> None:
        if self.on_progress is not None:
            self.on_progress(self.progress(done))

    def _motion_stall(self, now: float) -> DeviceStalled | None:
        """A stall when GRBL has reported ``Run`` at one position for longer than the bound."""
        report = self.d._status
        if report is None:
            return None
        if report.overrides is not None:
            self.overrides = report.overrides
        pos = report.mpos or report.wpos
        if report.state not in ("Run", "Jog") or pos is None or pos != self.still_at:
            self.still_at = pos if report.state in ("Run", "Jog") else None
            self.still_since = now
            return None
        still = now - self.still_since
        bound, longest = self._stall_bound(report)
        if still <= bound:
            return None
        where = " ".join(f"{axis}{value:.3f}" for axis, value in zip("XYZ", pos, strict=False))
        return DeviceStalled(
            f"GRBL on {self.d.transport.name} reported {report.state} for {still:.0f} s without moving "
            f"(position stuck at {where}) after {self.acked} of {len(self.program.lines)} lines; the "
            f"bound is {bound:.1f} s ({self.d.motion_stall_s:g} s plus {longest:.1f} s for the longest "
            "move in its planner).",
            "The machine was halted (feed hold, then soft reset). Check it for a jammed axis, a "
            "stepper driver without power or a slipping belt, and home it before a new run; "
            "nothing was resent.",
        )

    def _stall_bound(self, report: StatusReport) -> tuple[float, float]:
        """``(bound, longest)``: how long GRBL may stand still in ``Run``, and the longest move it may be on.

        The move may be any line acknowledged and still in the planner (its
        estimated time from the program), slowed by the feed or rapid override.
        """
        queued = PLANNER_BLOCKS if report.planner_free is None else max(0, PLANNER_BLOCKS - report.planner_free)
        lines = self.program.lines[max(0, self.acked - queued - 1):self.acked]
        longest = max((line.seconds for line in lines), default=0.0)
        if self.overrides is not None:
            longest *= 100.0 / max(1, min(self.overrides[0], self.overrides[1]))
        return self.d.motion_stall_s + longest, longest

    def _halted(self, outcome: Outcome, error: DeviceError | None) -> StreamResult:
        """Halt the machine (confirmed, see :mod:`.halt`); unconfirmed, the job is interrupted."""
        halt = self.d.halt()
        if not halt.laser_off:
            outcome = Outcome.INTERRUPTED
            error = error or halt.error
        return self._finish(outcome, error, halt=halt)

    def _finish(self, outcome: Outcome, error: DeviceError | None, alarm: int | None = None,
                halt: HaltReport | None = None) -> StreamResult:
        return StreamResult(
            outcome=outcome,
            lines_acked=self.acked,
            bytes_acked=self.bytes_acked,
            lines_total=len(self.program.lines),
            elapsed_s=self.d.clock() - self.start,
            peak_in_flight=self.peak,
            error=error,
            alarm=halt.alarm if halt is not None else alarm,
            messages=tuple(self.d.messages),
            halt=halt,
        )
