"""The GRBL 1.1 driver: connect, configure, stream, and stop safely.

One :class:`GrblDriver` owns one byte transport. A reader thread turns
received bytes into replies (:mod:`.protocol`); the calling thread sends lines
and waits on those replies. Realtime bytes (status query, feed hold, resume,
soft reset, overrides) are written straight to the transport from any thread:
they never enter the line queue or the character count.

Streaming
---------
Character counting (the default) keeps as many lines in flight as fit in
GRBL's 128-byte receive buffer, counting each line's newline, and never more.
Every ``ok`` or ``error`` acknowledges the oldest line in flight. ``$``
commands are sent one at a time (send-response): they can write EEPROM, during
which GRBL may miss serial bytes. :attr:`StreamMode.SEND_RESPONSE` sends every
line that way.

Stopping
--------
On ``error:N`` the driver stops feeding and halts the machine (feed hold, then
soft reset) because GRBL would otherwise go on executing the lines already in
its buffer; the :class:`GrblError` names the line. An abort does the same on
request. After the reset GRBL reports ``ALARM:3`` when it was moving: that
alarm is expected and reported, and clearing it (``$X``) is left to the
operator. A lost link or a mute controller ends the job as interrupted;
nothing is ever resent by itself.
"""

from __future__ import annotations

import collections
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from types import MappingProxyType
from typing import NamedTuple

from embroform.progress import NEVER, CancelToken

from ..errors import (
    ConnectionLost,
    DeviceError,
    DeviceStalled,
    GrblAlarm,
    GrblError,
    LaserNotReady,
    ProtocolError,
)
from ..transports import ByteTransport
from .codes import PLANNER_BLOCKS, RX_BUFFER_SIZE, Realtime, alarm_meaning, error_meaning
from .program import Program, ProgramLine, prepare
from .protocol import (
    AlarmReply,
    Banner,
    ErrorReply,
    Feedback,
    Message,
    Ok,
    SettingLine,
    StatusReport,
    Unknown,
    parse_line,
)

_VERSION = re.compile(r"\[VER:(\d+\.\d+[a-z]?)")

OVERRIDES = frozenset(
    {r for r in Realtime if r >= Realtime.FEED_100} | {Realtime.JOG_CANCEL, Realtime.SPINDLE_STOP}
)
"""Realtime bytes accepted by :meth:`GrblDriver.override`."""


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


@dataclass(frozen=True)
class MachineInfo:
    """What the driver learned on connecting."""

    version: str
    """GRBL version from the banner or ``$I`` (``"1.1h"``)."""
    settings: MappingProxyType
    """``$$`` settings, number to value."""
    state: str
    """GRBL state after connecting."""

    @property
    def laser_mode(self) -> bool:
        return self.settings.get(32, 0) == 1

    @property
    def max_power(self) -> float:
        """``$30``: the S value for full laser power."""
        return float(self.settings.get(30, 0))

    @property
    def homing_enabled(self) -> bool:
        return self.settings.get(22, 0) == 1

    @property
    def rapid(self) -> tuple[float, float, float]:
        s = self.settings
        return (float(s.get(110, 6000)), float(s.get(111, 6000)), float(s.get(112, 600)))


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


class GrblDriver:
    """A GRBL 1.1 controller on a byte transport.

    Parameters
    ----------
    transport : ByteTransport
        The link (unopened; :meth:`connect` opens it).
    rx_buffer : int
        Receive-buffer size to count against (128 for GRBL 1.1 on a 328p).
    poll_interval : float
        Seconds between status queries while streaming (5 per second).
    stall_timeout : float
        Seconds without any byte from the machine, while it is polled, after
        which it is declared stalled.
    banner_timeout : float
        Seconds to wait for the banner after opening or a soft reset.
    reply_timeout : float
        Seconds to wait for the ``ok`` of a command.
    hold_timeout : float
        Seconds to wait for a feed hold to complete before resetting anyway.
    on_message : callable, optional
        Called with every non-reply line (``[MSG:...]``, feedback, noise), from
        the reader thread.
    clock : callable
        Monotonic clock (seconds).
    """

    def __init__(
        self,
        transport: ByteTransport,
        *,
        rx_buffer: int = RX_BUFFER_SIZE,
        poll_interval: float = 0.2,
        stall_timeout: float = 5.0,
        banner_timeout: float = 2.5,
        reply_timeout: float = 5.0,
        hold_timeout: float = 2.0,
        on_message: Callable[[str], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.transport = transport
        self.rx_buffer = rx_buffer
        self.poll_interval = poll_interval
        self.stall_timeout = stall_timeout
        self.banner_timeout = banner_timeout
        self.reply_timeout = reply_timeout
        self.hold_timeout = hold_timeout
        self.on_message = on_message
        self.clock = clock
        self.info: MachineInfo | None = None
        self._cond = threading.Condition()
        self._replies: collections.deque[Ok | ErrorReply] = collections.deque()
        self._lines: collections.deque[str] = collections.deque(maxlen=500)
        self._status: StatusReport | None = None
        self._status_count = 0
        self._wco: tuple[float, ...] | None = None
        self._banners = 0
        self._version: str | None = None
        self._alarms: list[int] = []
        self._lost: ConnectionLost | None = None
        self._last_rx = 0.0
        self._reader: threading.Thread | None = None
        self._running = False
        self._abort = threading.Event()
        self._busy = threading.Lock()
        self.messages: collections.deque[str] = collections.deque(maxlen=200)
        """Recent messages and feedback lines, oldest first."""

    # ---------------------------------------------------------------- reader
    def _start_reader(self) -> None:
        self._running = True
        self._last_rx = self.clock()
        self._reader = threading.Thread(target=self._read_loop, name="grbl-reader", daemon=True)
        self._reader.start()

    def _read_loop(self) -> None:
        buffer = bytearray()
        while self._running:
            try:
                data = self.transport.read(0.02)
            except ConnectionLost as exc:
                with self._cond:
                    self._lost = exc
                    self._cond.notify_all()
                return
            if not data:
                continue
            with self._cond:
                self._last_rx = self.clock()
            buffer += data
            while True:
                cut = _line_end(buffer)
                if cut < 0:
                    break
                raw = bytes(buffer[:cut])
                del buffer[: cut + 1]
                if raw:
                    self._dispatch(raw.decode("ascii", "replace"))
            if len(buffer) > 1024:  # noise without line ends: drop it, keep reading
                self._dispatch(buffer[:1024].decode("ascii", "replace"))
                del buffer[:1024]

    def _dispatch(self, text: str) -> None:
        reply = parse_line(text)
        note = None
        with self._cond:
            if isinstance(reply, Ok | ErrorReply):
                self._replies.append(reply)
            elif isinstance(reply, StatusReport):
                self._status = reply
                self._status_count += 1
                if reply.wco is not None:
                    self._wco = reply.wco
            elif isinstance(reply, AlarmReply):
                self._alarms.append(reply.code)
                note = f"ALARM:{reply.code} ({reply.meaning})"
            elif isinstance(reply, Banner):
                self._banners += 1
                self._version = reply.version
            elif isinstance(reply, SettingLine | Message | Feedback):
                self._lines.append(text.strip())
                if not isinstance(reply, SettingLine):
                    note = text.strip()
            elif isinstance(reply, Unknown) and reply.text.strip():
                note = f"unrecognised: {reply.text.strip()!r}"
            if note:
                self.messages.append(note)
            self._cond.notify_all()
        if note and self.on_message is not None:
            self.on_message(note)

    def _wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Wait until ``predicate()`` (called under the lock) or timeout; raises on a lost link."""
        deadline = self.clock() + timeout
        with self._cond:
            while True:
                if predicate():
                    return True
                if self._lost is not None:
                    raise self._lost
                left = deadline - self.clock()
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.05))

    # ------------------------------------------------------------- realtime
    def realtime(self, byte: int) -> None:
        """Write one realtime byte now (any thread): outside the line queue and the count."""
        self.transport.write(bytes((int(byte),)))

    def query_status(self, timeout: float = 1.0) -> StatusReport:
        """Ask for a status report and wait for it."""
        with self._cond:
            seen = self._status_count
        self.realtime(Realtime.STATUS)
        if not self._wait(lambda: self._status_count > seen, timeout):
            raise DeviceStalled(
                f"GRBL on {self.transport.name} did not answer a status query within {timeout:g} s.",
                "Check that the machine is on and the port is right.",
            )
        assert self._status is not None
        return self._status

    def feed_hold(self) -> None:
        """``!``: decelerate to a stop; in laser mode the laser goes off while held."""
        self.realtime(Realtime.HOLD)

    def resume(self) -> None:
        """``~``: resume after a feed hold."""
        self.realtime(Realtime.RESUME)

    def override(self, byte: Realtime) -> None:
        """Send a feed, rapid or power override (or jog cancel, spindle stop) byte."""
        if byte not in OVERRIDES:
            raise ValueError(f"{byte!r} is not an override command")
        self.realtime(byte)

    @property
    def last_status(self) -> StatusReport | None:
        with self._cond:
            return self._status

    @property
    def alarms(self) -> list[int]:
        with self._cond:
            return list(self._alarms)

    def work_position(self) -> tuple[float, float, float] | None:
        with self._cond:
            report, wco = self._status, self._wco
        if report is None:
            return None
        pos = report.work_position(wco)
        return tuple(pos[:3]) if pos else None  # type: ignore[return-value]

    # -------------------------------------------------------------- connect
    def connect(self) -> MachineInfo:
        """Open the link, wake GRBL, read its version and ``$$``.

        Status queries are sent until GRBL answers with a report (or a board
        that reset on opening sends its banner); if nothing answers within
        ``banner_timeout``, a soft reset is sent and the banner awaited.

        Raises
        ------
        TransportError
            The port could not be opened.
        ProtocolError
            Nothing that speaks GRBL answered.
        """
        if self._reader is not None:
            self.close()  # reconnecting after a lost link: start from a clean slate
        with self._cond:
            self._lost = None
            self._banners = 0
            self._version = None
            self._replies.clear()
        self.transport.open()
        self._start_reader()
        try:
            return self._handshake()
        except BaseException:
            self.close()
            raise

    def _handshake(self) -> MachineInfo:
        # With DTR held low the controller is usually not reset by opening the port, so no
        # banner comes: ask for a status report every quarter second until one (or a
        # banner, from a board that did reset) arrives.
        deadline = self.clock() + self.banner_timeout
        alive = False
        while self.clock() < deadline and not alive:
            with self._cond:
                seen = self._status_count
            self.realtime(Realtime.STATUS)
            alive = self._wait(lambda seen=seen: self._status_count > seen or self._banners > 0,
                               min(0.25, max(0.0, deadline - self.clock())))
        if not alive:
            self.realtime(Realtime.RESET)
            if not self._wait(lambda: self._banners > 0, self.banner_timeout):
                raise ProtocolError(
                    f"Nothing on {self.transport.name} answered like GRBL (no status report, no "
                    "banner, not even after a soft reset).",
                    "Check the port ('embroform devices'), the baud rate (GRBL 1.1: 115200) and "
                    "that the controller runs GRBL 1.1.",
                ) from None
        self._drain_replies()
        if self._version is None:
            for line in self.command("$I"):
                match = _VERSION.match(line)
                if match:
                    self._version = match.group(1)
        version = self._version or "unknown"
        if not version.startswith("1.1"):
            raise ProtocolError(
                f"The controller on {self.transport.name} runs GRBL {version}; this driver speaks GRBL 1.1.",
                "Update the controller's firmware to GRBL 1.1 (laser mode and realtime overrides need it).",
            )
        settings = self.read_settings()
        state = self.query_status().state
        self.info = MachineInfo(version, MappingProxyType(settings), state)
        return self.info

    def _drain_replies(self) -> None:
        time.sleep(0.05)
        with self._cond:
            self._replies.clear()

    def close(self) -> None:
        """Stop the reader and close the link."""
        self._running = False
        if self._reader is not None and self._reader is not threading.current_thread():
            self.transport.close()
            self._reader.join(timeout=1.0)
        else:
            self.transport.close()
        self._reader = None

    # ------------------------------------------------------------- commands
    def command(self, line: str, timeout: float | None = None) -> list[str]:
        """Send one line in send-response mode and wait for its ``ok``.

        Returns
        -------
        list of str
            The feedback and setting lines GRBL sent before the ``ok``.

        Raises
        ------
        GrblError
            GRBL answered ``error:N``.
        DeviceStalled
            No answer within ``timeout``.
        """
        with self._busy:
            return self._command(line, timeout)

    def _command(self, line: str, timeout: float | None) -> list[str]:
        with self._cond:
            self._replies.clear()
            self._lines.clear()
        self.transport.write(line.encode("ascii") + b"\n")
        wait = self.reply_timeout if timeout is None else timeout
        if not self._wait(lambda: bool(self._replies), wait):
            raise DeviceStalled(
                f"GRBL did not answer {line!r} within {wait:g} s.",
                "Check the machine; if it is in a long operation, wait and retry.",
            )
        with self._cond:
            reply = self._replies.popleft()
            lines = list(self._lines)
        if isinstance(reply, ErrorReply):
            raise GrblError(reply.code, 0, line, reply.meaning, _command_hint(reply.code, line))
        return lines

    def read_settings(self) -> dict[int, float]:
        """``$$`` parsed into number -> value."""
        settings: dict[int, float] = {}
        for text in self.command("$$"):
            reply = parse_line(text)
            if isinstance(reply, SettingLine):
                settings[reply.number] = reply.value
        if not settings:
            raise ProtocolError("GRBL sent no settings in answer to '$$'.", "Check the firmware.")
        return settings

    def unlock(self) -> None:
        """``$X``: clear an alarm. Only on the operator's request: position may be wrong."""
        self.command("$X")

    def home(self, timeout: float = 120.0) -> None:
        """``$H``: run the homing cycle (needs ``$22=1``)."""
        self.command("$H", timeout=timeout)

    def soft_reset(self, timeout: float | None = None) -> int | None:
        """Ctrl-X and wait for the banner; returns the alarm code GRBL raised, if any."""
        with self._cond:
            banners = self._banners
            alarms = len(self._alarms)
        self.realtime(Realtime.RESET)
        got = self._wait(lambda: self._banners > banners, timeout or self.banner_timeout)
        with self._cond:
            new = self._alarms[alarms:]
        if not got:
            raise DeviceStalled("GRBL did not come back after a soft reset.", "Power-cycle the controller.")
        return new[-1] if new else None

    def check_ready(self, program: Program | None = None) -> None:
        """Refuse unsafe laser jobs: laser mode off, no ``$30``, S over ``$30``, alarm or busy.

        Raises
        ------
        LaserNotReady
            With the setting or action that fixes it.
        """
        if self.info is None:
            raise LaserNotReady("Not connected to a laser.", "Connect first.")
        info = self.info
        if not info.laser_mode:
            raise LaserNotReady(
                f"Laser mode is off on {self.transport.name} ($32={info.settings.get(32, 0):g}): GRBL "
                "would keep the laser on while stopped, during rapid moves and during a pause.",
                "Switch laser mode on by sending '$32=1' (any GRBL terminal, once; it is stored), "
                "then run the job again.",
            )
        if info.max_power <= 0:
            raise LaserNotReady(
                f"Maximum power $30 is {info.max_power:g} on {self.transport.name}; S values cannot map to power.",
                "Set $30 to the S value for full power (commonly '$30=1000').",
            )
        if program is not None and program.max_power > info.max_power:
            raise LaserNotReady(
                f"{program.name} asks for S{program.max_power:g} but the machine's full power is "
                f"$30={info.max_power:g}: the power would be clipped and the cut settings wrong.",
                f"Export the job for S-max {info.max_power:g}, or set '$30={program.max_power:g}' if "
                "that is the machine's real scale.",
            )
        state = self.query_status().state
        if state == "Alarm":
            raise LaserNotReady(
                f"The laser on {self.transport.name} is in alarm.",
                "Check the machine, then home it ('--home') or unlock it ('embroform laser unlock').",
            )
        if state not in ("Idle", "Check"):
            raise LaserNotReady(f"The laser is busy ({state}).", "Wait for it to finish or abort the running job.")

    # ------------------------------------------------------------ streaming
    def request_abort(self) -> None:
        """Ask a running stream to abort (any thread): feed hold now, then reset in the stream."""
        self._abort.set()
        try:
            self.feed_hold()
        except ConnectionLost:
            pass  # the stream reports the lost link itself

    def stream(
        self,
        program: Program,
        *,
        mode: StreamMode = StreamMode.CHARACTER_COUNTING,
        on_progress: Callable[[StreamProgress], None] | None = None,
        cancel: CancelToken = NEVER,
        wait_idle: bool = True,
    ) -> StreamResult:
        """Send ``program`` and follow it to the end.

        Parameters
        ----------
        program : Program
            The prepared job (:func:`controller.grbl.program.prepare`).
        mode : StreamMode
            Character counting or send-response.
        on_progress : callable, optional
            Called with a :class:`StreamProgress` after each status report and
            batch of acknowledgements, from the calling thread.
        cancel : CancelToken
            Cancelling it aborts the job (feed hold, soft reset).
        wait_idle : bool
            After the last ``ok``, wait until GRBL reports idle (the motion has
            finished) before returning.

        Returns
        -------
        StreamResult
            ``DONE``, ``FAILED`` (``error:N`` or an alarm), ``ABORTED`` or
            ``INTERRUPTED`` (lost link, stalled controller). The error is in
            ``result.error``; it is not raised.
        """
        with self._busy:
            return _Stream(self, program, mode, on_progress, cancel, wait_idle).run()

    def clear_abort(self) -> None:
        """Forget an abort requested while no stream was running."""
        self._abort.clear()

    def check_pass(self, program: Program, *, mode: StreamMode = StreamMode.CHARACTER_COUNTING,
                   cancel: CancelToken = NEVER) -> StreamResult:
        """Run ``program`` through GRBL's check mode (``$C``): parsed, nothing moves.

        Leaves check mode afterwards (GRBL soft-resets when it does, without an alarm).
        """
        self.command("$C")
        try:
            result = self.stream(program, mode=mode, cancel=cancel)
        finally:
            # an abort's soft reset has already left check mode: toggling again would re-enter it
            try:
                if self.query_status().state == "Check":
                    with self._cond:
                        banners = self._banners
                    self.command("$C")
                    self._wait(lambda: self._banners > banners, self.banner_timeout)
            except (ConnectionLost, DeviceStalled):
                pass  # the stream's result already says what went wrong
        return result

    def halt(self) -> int | None:
        """Feed hold, wait for the hold to complete, then soft reset; the laser is off after it.

        Returns the alarm GRBL raised on reset (3 when it was moving), or ``None``.
        """
        self.feed_hold()
        try:
            deadline = self.clock() + self.hold_timeout
            while self.clock() < deadline:
                report = self.query_status(timeout=0.5)
                if report.state in ("Idle", "Alarm", "Check") or (report.state == "Hold" and report.substate == 0):
                    break
                time.sleep(0.02)
        except DeviceStalled:
            pass  # reset anyway: it stops everything, held or not
        return self.soft_reset()

    def frame(
        self,
        bounds: tuple[float, float, float, float],
        *,
        feed: float = 3000.0,
        on_progress: Callable[[StreamProgress], None] | None = None,
        cancel: CancelToken = NEVER,
    ) -> StreamResult:
        """Trace the rectangle ``bounds`` (work mm) with the laser off (``M5``, ``S0``).

        Parameters
        ----------
        bounds : (4,) tuple of float
            ``(xmin, ymin, xmax, ymax)``, e.g. :attr:`Program.bounds`.
        feed : float
            Tracing speed, mm/min.
        """
        x0, y0, x1, y1 = bounds
        text = "\n".join(
            [
                "M5",
                "G90G21",
                f"G0X{x0:.3f}Y{y0:.3f}",
                f"G1X{x1:.3f}Y{y0:.3f}F{feed:.0f}S0",
                f"G1X{x1:.3f}Y{y1:.3f}S0",
                f"G1X{x0:.3f}Y{y1:.3f}S0",
                f"G1X{x0:.3f}Y{y0:.3f}S0",
                "M5",
            ]
        )
        rapid = self.info.rapid if self.info else (6000.0, 6000.0, 600.0)
        return self.stream(prepare(text, name="frame", rapid=rapid), on_progress=on_progress, cancel=cancel)


def _line_end(buffer: bytearray) -> int:
    cr = buffer.find(b"\r")
    lf = buffer.find(b"\n")
    if cr < 0:
        return lf
    if lf < 0:
        return cr
    return min(cr, lf)


def _command_hint(code: int, line: str) -> str:
    if code == 9:
        return "The machine is in alarm: check it, then home or unlock it ('embroform laser unlock')."
    if code == 5:
        return "Homing is off ($22=0): enable it with '$22=1' if the machine has limit switches, or do not home."
    if code == 8:
        return "Wait until the machine is idle."
    return f"Check the command {line!r}."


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
                    if self.program.lines and self._in_check_mode():
                        return self._finish(Outcome.FAILED, error)
                    return self._halted(Outcome.FAILED, error)
                if new_alarms:
                    code = new_alarms[-1]
                    return self._finish(Outcome.FAILED, GrblAlarm(code, alarm_meaning(code)), alarm=code)
                self._feed(lines)
                now = d.clock()
                if count != self.report_seen:
                    self.report_seen = count
                    self._report()
                if now >= next_poll:
                    d.realtime(Realtime.STATUS)
                    next_poll = now + d.poll_interval
                if now - last_rx > d.stall_timeout:
                    raise DeviceStalled(
                        f"GRBL on {d.transport.name} stopped answering for {d.stall_timeout:g} s "
                        f"(no 'ok', no status report) after {self.acked} of {len(lines)} lines.",
                        "The job was halted (feed hold and reset sent). Check the machine and the "
                        "cable; the job was not resumed and nothing was resent.",
                    )
                if self.sent == len(lines) and not self.pending:
                    if not self.wait_idle:
                        return self._finish(Outcome.DONE, None)
                    if status_at_done is None:
                        status_at_done = count
                    report = d._status
                    if count > status_at_done and report is not None and report.state in ("Idle", "Check"):
                        self._report(done=True)
                        return self._finish(Outcome.DONE, None)
                with d._cond:
                    if not d._replies and d._lost is None and not d._abort.is_set():
                        d._cond.wait(min(0.02, max(0.0, next_poll - d.clock())))
        except ConnectionLost as exc:
            lost = ConnectionLost(
                f"Lost the connection to {d.transport.name} after {self.acked} of {len(lines)} "
                f"lines ({exc.message}); the job is interrupted.",
                "Nothing was resent. The controller finishes the moves it had buffered, then stops; "
                "check the machine, reconnect, and re-establish its position before a new run.",
            )
            lost.__cause__ = exc
            return self._finish(Outcome.INTERRUPTED, lost)
        except DeviceStalled as exc:
            try:
                d.feed_hold()
                d.realtime(Realtime.RESET)
            except ConnectionLost:
                pass  # nothing more can be sent; the stall is what gets reported
            return self._finish(Outcome.INTERRUPTED, exc)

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
            if self.in_flight + size > d.rx_buffer:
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
        return StreamProgress(
            self.acked, n, self.bytes_acked, self.total_bytes, fraction, eta, self.in_flight, report
        )

    def _report(self, done: bool = False) -> None:
        if self.on_progress is not None:
            self.on_progress(self.progress(done))

    def _halted(self, outcome: Outcome, error: DeviceError | None) -> StreamResult:
        try:
            alarm = self.d.halt()
        except (ConnectionLost, DeviceStalled) as exc:
            return self._finish(Outcome.INTERRUPTED, error or exc)
        finally:
            self.d._abort.clear()  # the abort (if any) is done
        return self._finish(outcome, error, alarm=alarm)

    def _finish(self, outcome: Outcome, error: DeviceError | None, alarm: int | None = None) -> StreamResult:
        return StreamResult(
            outcome=outcome,
            lines_acked=self.acked,
            bytes_acked=self.bytes_acked,
            lines_total=len(self.program.lines),
            elapsed_s=self.d.clock() - self.start,
            peak_in_flight=self.peak,
            error=error,
            alarm=alarm,
            messages=tuple(self.d.messages),
        )
