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
On ``error:N`` the driver stops feeding and halts the machine because GRBL
would otherwise go on executing the lines already in its buffer; the
:class:`GrblError` names the line. An abort, a mute controller, a controller
that reports ``Run`` without moving for ``motion_stall_s``, and a lost link do
the same: every one goes through :meth:`GrblDriver.halt` (feed hold, wait for
the hold, soft reset, wait for GRBL's answer; see :mod:`.halt`), and the
result's :class:`HaltReport` says whether GRBL confirmed the laser off. After
the reset GRBL reports ``ALARM:3`` when it was moving: that alarm is expected
and reported, and clearing it (``$X``) is left to the operator. Nothing is
ever resent by itself.
"""

from __future__ import annotations

import collections
import re
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import MappingProxyType

from embroform.progress import NEVER, CancelToken

from ..errors import (
    ConnectionLost,
    DeviceStalled,
    GrblError,
    LaserNotReady,
    ProtocolError,
)
from ..transports import ByteTransport
from .codes import RX_BUFFER_SIZE, Realtime
from .halt import HaltReport, halt
from .program import Program, prepare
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
from .streaming import Outcome, StreamMode, StreamProgress, StreamResult, _Stream

__all__ = [
    "OVERRIDES",
    "GrblDriver",
    "HaltReport",
    "MachineInfo",
    "Outcome",
    "StreamMode",
    "StreamProgress",
    "StreamResult",
]

_VERSION = re.compile(r"\[VER:(\d+\.\d+[a-z]?)")

OVERRIDES = frozenset(
    {r for r in Realtime if r >= Realtime.FEED_100} | {Realtime.JOG_CANCEL, Realtime.SPINDLE_STOP}
)
"""Realtime bytes accepted by :meth:`GrblDriver.override`."""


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
    motion_stall_s : float
        Seconds GRBL may report ``Run`` (or ``Jog``) at one unchanging position
        before the job is halted as stalled. The longest estimated move among
        the lines in GRBL's planner (slowed by the feed override) is added, so
        a long slow line or a dwell is not taken for a stall.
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
        motion_stall_s: float = 30.0,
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
        self.motion_stall_s = motion_stall_s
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
        self._reset_now = threading.Event()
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
        self.transport.write_realtime(bytes((int(byte),)))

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
    def connect(self, *, reset_if_silent: bool = True) -> MachineInfo:
        """Open the link, wake GRBL, read its version and ``$$``.

        Status queries are sent until GRBL answers with a report (or a board
        that reset on opening sends its banner); if nothing answers within
        ``banner_timeout``, a soft reset is sent and the banner awaited, unless
        ``reset_if_silent`` is false (a check that must not change the machine).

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
            return self._handshake(reset_if_silent)
        except BaseException:
            self.close()
            raise

    def _handshake(self, reset_if_silent: bool) -> MachineInfo:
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
            if reset_if_silent:
                self.realtime(Realtime.RESET)
            if not reset_if_silent or not self._wait(lambda: self._banners > 0, self.banner_timeout):
                raise ProtocolError(
                    f"Nothing on {self.transport.name} answered like GRBL (no status report, no "
                    + ("banner, not even after a soft reset)." if reset_if_silent else "banner)."),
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
    def command(self, line: str, timeout: float | None = None, *, abortable: bool = False) -> list[str]:
        """Send one line in send-response mode and wait for its ``ok``.

        With ``abortable``, an abort request (:meth:`request_abort`) ends the
        wait at once and nothing is returned; the caller then halts.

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
            return self._command(line, timeout, abortable)

    def _command(self, line: str, timeout: float | None, abortable: bool = False) -> list[str]:
        with self._cond:
            self._replies.clear()
            self._lines.clear()
        self.transport.write(line.encode("ascii") + b"\n")
        wait = self.reply_timeout if timeout is None else timeout
        if not self._wait(lambda: bool(self._replies) or (abortable and self._abort.is_set()), wait):
            raise DeviceStalled(
                f"GRBL did not answer {line!r} within {wait:g} s.",
                "Check the machine; if it is in a long operation, wait and retry.",
            )
        with self._cond:
            if not self._replies:
                return []  # aborted (abortable only)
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
        """``$H``: run the homing cycle (needs ``$22=1``); an abort request ends the wait."""
        self.command("$H", timeout=timeout, abortable=True)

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
        if state == "Check":
            raise LaserNotReady(
                f"GRBL on {self.transport.name} is in check mode ($C): a job would move nothing.",
                "Leave check mode by sending '$C' (GRBL then resets), or reconnect.",
            )
        if state != "Idle":
            raise LaserNotReady(f"The laser is busy ({state}).", "Wait for it to finish or abort the running job.")

    # ------------------------------------------------------------ streaming
    def request_abort(self, *, reset_now: bool = False) -> None:
        """Ask for a halt, from any thread; returns at once.

        The feed hold is written now; the running stream (or the caller of
        :meth:`halt`) then waits for the hold, resets and waits for GRBL's
        answer. ``reset_now`` (a second request, e.g. a second Ctrl-C) also
        writes the soft reset now and cuts the wait for the hold short, so the
        reset is on the wire whatever happens to the waiting thread.
        """
        self._abort.set()
        if reset_now:
            self._reset_now.set()
        try:
            self.feed_hold()
            if reset_now:
                self.realtime(Realtime.RESET)
        except ConnectionLost:
            pass  # the halt reports the lost link itself
        with self._cond:
            self._cond.notify_all()

    @property
    def abort_requested(self) -> bool:
        return self._abort.is_set()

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
        self._reset_now.clear()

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

    def halt(self) -> HaltReport:
        """Feed hold, wait for the hold, soft reset, wait for GRBL's answer (see :mod:`.halt`).

        Never raises: the report says whether GRBL confirmed the laser off and,
        if not, why. Clears any pending abort request.
        """
        try:
            return halt(self)
        finally:
            self._abort.clear()
            self._reset_now.clear()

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
