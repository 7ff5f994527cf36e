"""A GRBL 1.1 simulator: the device side of the protocol, over a pseudo-terminal or a pipe.

It behaves like the firmware where a sender can tell the difference:

* a 128-byte receive buffer; a byte that arrives while it is full is dropped
  (so a sender that over-fills it corrupts lines, as on real hardware);
* realtime bytes (``?``, ``!``, ``~``, Ctrl-X, overrides) are acted on as they
  arrive and never enter the buffer;
* lines are cleaned, checked (``error:11`` over 79 characters, ``error:20`` for
  unsupported words, ``error:9`` in alarm), then executed into a 15-block
  planner; the ``ok`` comes when the line is queued, so a full planner stops
  the protocol loop and the receive buffer fills;
* the planner runs each move at its programmed feed (times ``time_scale``);
* status reports, feed hold and resume, soft reset (``ALARM:3`` if anything was
  moving, then the banner), ``$$``, ``$X``, ``$H``, ``$C``, ``$I``, ``$G``,
  ``$N=value``, laser mode ``$32``;
* the link is paced at ``baud`` (10 bits per byte) in both directions, because
  a pseudo-terminal has no baud rate of its own: bytes are taken from the
  pseudo-terminal no faster than the wire would deliver them, and a byte the
  host writes after a pause starts its transmission no earlier than the
  moment the simulator saw it arrive (it waits on the pseudo-terminal with
  ``select``, which wakes as soon as a byte is there).

The simulator records whether the laser is emitting at every moment
(:attr:`GrblSimulator.laser_on`, :attr:`laser_events`): in laser mode only
while executing a feed move with M3/M4 and S > 0, outside laser mode whenever
the spindle output is on.
"""

from __future__ import annotations

import collections
import copy
import math
import os
import select
import threading
import time
from dataclasses import dataclass

from ..grbl.codes import MAX_LINE_CHARS, PLANNER_BLOCKS, REALTIME_BYTES, RX_BUFFER_SIZE, Realtime
from ..grbl.gcode import GcodeSyntaxError, MotionState, apply, clean, words
from ..transports import PipeTransport, PseudoTerminal, pipe_pair
from .faults import NO_FAULTS, GrblFaults

DEFAULT_SETTINGS: dict[int, float] = {
    0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 3, 11: 0.010, 12: 0.002, 13: 0,
    20: 0, 21: 0, 22: 0, 23: 0, 24: 25, 25: 500, 26: 250, 27: 1, 30: 1000, 31: 0, 32: 1,
    100: 80, 101: 80, 102: 80, 110: 6000, 111: 6000, 112: 600, 120: 500, 121: 500,
    122: 50, 130: 400, 131: 400, 132: 50,
}
"""A typical diode-laser configuration (laser mode on, S1000 = 100 %, Bf reported)."""

_DEFER = object()


@dataclass
class _Block:
    kind: int
    start: tuple[float, float, float]
    end: tuple[float, float, float]
    seconds: float
    laser: int
    power: float
    done: float = 0.0


class _Pacer:
    """Paces one direction of the link at ``baud / 10`` bytes per second.

    ``wire`` is when the wire finishes the bytes let through so far; ``idle``
    the last moment nothing was waiting to cross it. A byte can start no
    earlier than both, so idle time is never "saved up" into a burst: a byte
    written after a pause still takes its full transmission time.
    """

    def __init__(self, baud: int | None) -> None:
        self.rate = None if baud is None else baud / 10.0
        self.wire = 0.0
        self.idle = 0.0

    def mark_idle(self, now: float) -> None:
        self.idle = now

    def _start(self) -> float:
        return max(self.wire, self.idle)

    def allowance(self, now: float) -> int:
        if self.rate is None:
            return 1 << 16
        return int((now - self._start()) * self.rate)

    def used(self, now: float, count: int) -> None:
        if self.rate is not None:
            self.wire = self._start() + count / self.rate

    def wait(self, now: float) -> float:
        """Seconds until at least one byte may pass."""
        if self.rate is None:
            return 0.0
        return max(0.0, self._start() + 1.0 / self.rate - now)


class GrblSimulator:
    """A simulated GRBL 1.1 laser controller.

    Parameters
    ----------
    settings : dict, optional
        ``$`` settings overriding :data:`DEFAULT_SETTINGS` (e.g. ``{32: 0}`` to
        switch laser mode off, ``{22: 1}`` to enable homing).
    baud : int or None
        Link rate to pace both directions at (10 bits per byte); ``None`` for
        no pacing (fast tests).
    time_scale : float
        Motion runs this many times faster than the programmed feed.
    faults : GrblFaults
        What to go wrong, and when.
    version : str
        Version shown in the banner.
    """

    def __init__(
        self,
        settings: dict[int, float] | None = None,
        *,
        baud: int | None = None,
        time_scale: float = 1.0,
        faults: GrblFaults = NO_FAULTS,
        version: str = "1.1h",
    ) -> None:
        self.settings = dict(DEFAULT_SETTINGS)
        self.settings.update(settings or {})
        self.baud = baud
        self.time_scale = float(time_scale)
        self.faults = faults
        self.version = version
        self._lock = threading.RLock()
        self._thread: threading.Thread | None = None
        self._running = False
        self._rfd: int | None = None
        self._wfd: int | None = None
        self._pty: PseudoTerminal | None = None
        self._in = _Pacer(baud)
        self._in_empty = True
        self._out_pacer = _Pacer(baud)
        # firmware state
        self._rx = bytearray()
        self._line = bytearray()
        self._line_overflow = False
        self._pending: tuple[str, bool] | None = None
        self._planner: collections.deque[_Block] = collections.deque()
        self._gstate = self._fresh_gstate()
        self._mpos = [0.0, 0.0, 0.0]
        self._state = "Alarm" if self.settings.get(22) else "Idle"
        self._hold = False
        self._door = False
        self._check = False
        self._critical = False
        self._homing_end: float | None = None
        self._ov = [100, 100, 100]
        self._spindle_stop = False
        self._report_pending = False
        self._reports = 0
        self._stalled = False
        self._frozen = False
        self._replies: collections.deque[tuple[float, bytes]] = collections.deque()
        self._out = bytearray()
        self._last = time.monotonic()
        self._gcode_lines = 0
        self._acks = 0
        # observables
        self.rx_peak = 0
        """Highest receive-buffer fill seen, bytes."""
        self.rx_dropped = 0
        """Bytes dropped because the receive buffer was full."""
        self.received_lines: list[str] = []
        """Every complete line taken from the receive buffer, cleaned, in order."""
        self.realtime_received: list[int] = []
        """Every realtime byte received, in order."""
        self.realtime_log: list[tuple[float, int]] = []
        """``(time.monotonic(), byte)`` of every realtime byte, when it was taken off the link."""
        self.alarms: list[int] = []
        self.resets = 0
        self.laser_events: list[tuple[float, bool]] = []
        """``(time.monotonic(), emitting)`` at every change of the laser output."""
        self._laser = False
        self.bytes_in = 0
        self.bytes_out = 0
        self._emit_banner()
        if self._state == "Alarm":
            self._reply(b"[MSG:'$H'|'$X' to unlock]\r\n")

    # ------------------------------------------------------------------ links
    def attach_pty(self) -> str:
        """Serve on a new pseudo-terminal; returns the path a host opens."""
        self._pty = PseudoTerminal()
        self._start(self._pty.master_fd, self._pty.master_fd)
        return self._pty.path

    def attach_pipe(self) -> PipeTransport:
        """Serve on an in-process pipe pair; returns the host's transport (unopened)."""
        host, (rfd, wfd) = pipe_pair()
        self._start(rfd, wfd)
        return host

    def _start(self, rfd: int, wfd: int) -> None:
        if self._thread is not None:
            raise RuntimeError("simulator already attached")
        self._rfd, self._wfd = rfd, wfd
        os.set_blocking(rfd, False)
        self._running = True
        self._last = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="grbl-sim", daemon=True)
        self._thread.start()

    def disconnect(self) -> None:
        """Drop the link now (the host sees the connection lost); the firmware keeps running."""
        with self._lock:
            self._close_link()

    def _close_link(self) -> None:
        if self._pty is not None:
            self._pty.close()
        else:
            for fd in {self._rfd, self._wfd}:
                if fd is not None:
                    try:
                        os.close(fd)
                    except OSError:
                        pass  # already closed
        self._rfd = self._wfd = None

    def stop(self) -> None:
        """Stop the simulator thread and close the link."""
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            self._close_link()

    def __enter__(self) -> GrblSimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------ observables
    @property
    def laser_on(self) -> bool:
        """Whether the laser is emitting now."""
        with self._lock:
            return self._laser

    @property
    def laser_ever_on(self) -> bool:
        with self._lock:
            return any(on for _, on in self.laser_events)

    @property
    def state(self) -> str:
        with self._lock:
            return self._state_text()

    @property
    def position(self) -> tuple[float, float, float]:
        with self._lock:
            return tuple(self._mpos)  # type: ignore[return-value]

    @property
    def planner_blocks(self) -> int:
        with self._lock:
            return len(self._planner)

    def wait_idle(self, timeout: float = 5.0) -> bool:
        """Wait until nothing is queued or moving; ``True`` if it got there."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if not self._planner and self._homing_end is None:
                    return True
            time.sleep(0.005)
        return False

    # -------------------------------------------------------------- main loop
    def _run(self) -> None:
        while self._running:
            now = time.monotonic()
            with self._lock:
                if self._rfd is None and not self._planner:
                    self._last = now
                    wait = 0.01
                else:
                    self._pump_input(now)
                    self._protocol(now)
                    self._advance(now)
                    self._update_laser(now)
                    if self._report_pending:
                        self._report_pending = False
                        self._reply(self._status_report().encode() + b"\r\n")
                    self._pump_output(now)
                    wait = self._next_wait(now)
            if self._rfd is None or wait > 0:
                self._wait(wait)

    def _next_wait(self, now: float) -> float:
        if self._out or self._replies:
            return min(0.0005, self._out_pacer.wait(now) or 0.0005)
        if self._planner or self._homing_end is not None:
            return 0.001
        return 0.01  # idle: select() still wakes at once when a byte arrives

    def _wait(self, timeout: float) -> None:
        fd = self._rfd
        if fd is None:
            time.sleep(timeout)
            return
        paced = self._in.wait(time.monotonic())
        if paced > 0:
            time.sleep(min(timeout, max(paced, 0.0002)))
            return
        try:
            ready, _, _ = select.select([fd], [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)
            return
        if ready and self._in_empty:
            # the host wrote while the line was idle: its bytes start crossing the wire now
            self._in.mark_idle(time.monotonic())

    def _pump_input(self, now: float) -> None:
        fd = self._rfd
        if fd is None:
            return
        allowed = min(self._in.allowance(now), 4096)
        if allowed <= 0:
            return
        try:
            data = os.read(fd, allowed)
        except BlockingIOError:
            self._in.mark_idle(now)
            self._in_empty = True
            return
        except OSError:
            self._close_link()
            return
        if not data:
            if self._pty is None:
                self._close_link()  # the host closed its end of the pipe
            return
        self._in.used(now, len(data))
        self._in_empty = len(data) < allowed
        if self._in_empty:
            self._in.mark_idle(now)  # the host's bytes so far are all in: later ones start from now
        self.bytes_in += len(data)
        for byte in data:
            if byte in REALTIME_BYTES:
                self.realtime_received.append(byte)
                self.realtime_log.append((now, byte))
                self._realtime(byte, now)
            elif byte > 0x7F:
                continue  # GRBL throws away unknown extended-ASCII bytes
            elif len(self._rx) < RX_BUFFER_SIZE:
                self._rx.append(byte)
            else:
                self.rx_dropped += 1
        self.rx_peak = max(self.rx_peak, len(self._rx))

    def _pump_output(self, now: float) -> None:
        if not self._out:
            self._out_pacer.mark_idle(now)
        while self._replies and self._replies[0][0] <= now:
            self._out += self._replies.popleft()[1]
        if not self._out or self._wfd is None or self._stalled:
            if self._stalled:
                self._out.clear()
            return
        allowed = self._out_pacer.allowance(now)
        if self.faults.split_replies:
            allowed = min(allowed, 3)
        if allowed <= 0:
            return
        try:
            written = os.write(self._wfd, bytes(self._out[:allowed]))
        except BlockingIOError:
            return
        except OSError:
            self._close_link()
            return
        del self._out[:written]
        self._out_pacer.used(now, written)
        self.bytes_out += written
        if self.faults.split_replies:
            time.sleep(0.0002)  # let the host read a fragment before the rest arrives

    def _reply(self, data: bytes) -> None:
        ready = time.monotonic() + self.faults.reply_latency
        self._replies.append((ready, data))

    # --------------------------------------------------------------- realtime
    def _realtime(self, byte: int, now: float) -> None:
        if byte == Realtime.STATUS:
            self._report_pending = True
        elif byte == Realtime.RESET:
            self._soft_reset()
        elif self._critical:
            return
        elif byte == Realtime.HOLD:
            if self._state in ("Idle", "Run", "Jog") and not self._check:
                self._hold = True
        elif byte == Realtime.RESUME:
            if self._door:
                self._door = False
            self._hold = False
            self._spindle_stop = False
        elif byte == Realtime.SAFETY_DOOR:
            self._door = True
        elif byte == Realtime.SPINDLE_STOP:
            if self._hold:
                self._spindle_stop = not self._spindle_stop
        else:
            self._override(byte)

    def _override(self, byte: int) -> None:
        feed, rapid, spindle = self._ov
        table = {
            Realtime.FEED_100: ("f", 100), Realtime.FEED_PLUS_10: ("f+", 10),
            Realtime.FEED_MINUS_10: ("f+", -10), Realtime.FEED_PLUS_1: ("f+", 1),
            Realtime.FEED_MINUS_1: ("f+", -1), Realtime.RAPID_100: ("r", 100),
            Realtime.RAPID_50: ("r", 50), Realtime.RAPID_25: ("r", 25),
            Realtime.SPINDLE_100: ("s", 100), Realtime.SPINDLE_PLUS_10: ("s+", 10),
            Realtime.SPINDLE_MINUS_10: ("s+", -10), Realtime.SPINDLE_PLUS_1: ("s+", 1),
            Realtime.SPINDLE_MINUS_1: ("s+", -1),
        }
        action = table.get(byte)
        if action is None:
            return  # coolant toggles, jog cancel: nothing to simulate on a laser
        kind, value = action
        if kind == "f":
            feed = value
        elif kind == "f+":
            feed = min(200, max(10, feed + value))
        elif kind == "r":
            rapid = value
        elif kind == "s":
            spindle = value
        else:
            spindle = min(200, max(10, spindle + value))
        self._ov = [feed, rapid, spindle]

    def _soft_reset(self) -> None:
        moving = bool(self._planner) or self._homing_end is not None  # motion queued, running or held
        self.resets += 1
        self._rx.clear()
        self._line.clear()
        self._line_overflow = False
        self._pending = None
        self._planner.clear()
        self._homing_end = None
        self._hold = False
        self._door = False
        self._spindle_stop = False
        self._ov = [100, 100, 100]
        self._gstate = self._fresh_gstate()
        was_alarm = self._state == "Alarm"
        self._check = False
        self._critical = False
        if moving:
            self.alarms.append(3)
            self._reply(b"ALARM:3\r\n")
        self._state = "Alarm" if (moving or was_alarm) else "Idle"
        self._emit_banner()
        if self._state == "Alarm":
            self._reply(b"[MSG:'$H'|'$X' to unlock]\r\n")

    def _emit_banner(self) -> None:
        self._reply(f"\r\nGrbl {self.version} ['$' for help]\r\n".encode())

    # --------------------------------------------------------------- protocol
    def _fresh_gstate(self) -> MotionState:
        pos = list(getattr(self, "_mpos", [0.0, 0.0, 0.0]))
        rapid = (self.settings[110], self.settings[111], self.settings[112])
        return MotionState(pos=pos, rapid=rapid)

    def _take_line(self) -> tuple[str, bool] | None:
        while self._rx:
            byte = self._rx.pop(0)
            if byte in (0x0A, 0x0D):
                text = clean(self._line.decode("ascii", "replace"))
                overflow = self._line_overflow or len(text) > MAX_LINE_CHARS
                self._line.clear()
                self._line_overflow = False
                return text, overflow
            if len(self._line) < 255:
                self._line.append(byte)
            else:
                self._line_overflow = True
        return None

    def _protocol(self, now: float) -> None:
        if self._critical or self._stalled:
            return
        while True:
            if self._homing_end is not None:
                if now < self._homing_end:
                    return
                self._homing_end = None
                self._mpos = [0.0, 0.0, 0.0]
                self._gstate.pos = [0.0, 0.0, 0.0]
                self._state = "Idle"
                self._answer(b"ok\r\n", gcode=False)
            if self._pending is None:
                self._pending = self._take_line()
                if self._pending is None:
                    return
                self.received_lines.append(self._pending[0])
            text, overflow = self._pending
            result = self._execute(text, overflow, now)
            if result is _DEFER:
                return
            self._pending = None
            if result is not None:
                self._answer(result, gcode=bool(text) and not text.startswith("$"))
            if self._critical or self._stalled or self._rfd is None:
                return

    def _answer(self, reply: bytes, *, gcode: bool) -> None:
        self._reply(reply)
        if not gcode:
            return
        self._acks += 1
        faults = self.faults
        if faults.garbage_every and self._acks % faults.garbage_every == 0:
            self._reply(b"\x07#%\xfeok?garbage\r\n")
        if faults.alarm_after is not None and self._acks == faults.alarm_after:
            self._raise_alarm(faults.alarm_code)
        if faults.stall_after is not None and self._acks == faults.stall_after:
            self._stalled = True
        if faults.freeze_after is not None and self._acks == faults.freeze_after:
            self._frozen = True
        if faults.disconnect_after is not None and self._acks == faults.disconnect_after:
            self._pump_output(time.monotonic() + 1.0)
            self._close_link()

    def _raise_alarm(self, code: int) -> None:
        self._planner.clear()
        self._pending = None
        self._state = "Alarm"
        self._critical = code in (1, 2, 10)
        self.alarms.append(code)
        self._reply(f"ALARM:{code}\r\n".encode())
        if self._critical:
            self._reply(b"[MSG:Reset to continue]\r\n")

    def _execute(self, text: str, overflow: bool, now: float):
        if overflow:
            return b"error:11\r\n"
        if not text:
            return b"ok\r\n"
        if text.startswith("$"):
            return self._system(text, now)
        try:
            ws = words(text)
        except GcodeSyntaxError as exc:
            self._gcode_lines += 1
            return f"error:{exc.code}\r\n".encode()
        sync = any(letter == "M" for letter, _ in ws) or ("G", 4.0) in ws
        if self._state != "Alarm" and ((sync and self._planner) or len(self._planner) >= PLANNER_BLOCKS):
            return _DEFER  # the protocol loop waits here; the receive buffer fills behind it
        self._gcode_lines += 1
        if self.faults.error_on_line is not None and self._gcode_lines == self.faults.error_on_line:
            return f"error:{self.faults.error_code}\r\n".encode()
        if self._state == "Alarm":
            return b"error:9\r\n"
        trial = copy.deepcopy(self._gstate)
        try:
            move = apply(trial, ws)
        except GcodeSyntaxError as exc:
            return f"error:{exc.code}\r\n".encode()
        self._gstate = trial
        if not self._check and (move.kind in (0, 1, 2, 3) and move.seconds > 0 or move.kind == 4):
            self._planner.append(_Block(move.kind, move.start, move.end, move.seconds, move.laser, move.power))
        if ("M", 2.0) in ws or ("M", 30.0) in ws:
            self._reply(b"[MSG:Pgm End]\r\n")
        return b"ok\r\n"

    def _system(self, text: str, now: float):
        busy = bool(self._planner) or self._state in ("Run", "Hold", "Home")
        if text == "$$":
            for number in sorted(self.settings):
                self._reply(f"${number}={_fmt(self.settings[number])}\r\n".encode())
            return b"ok\r\n"
        if text == "$I":
            self._reply(f"[VER:{self.version}.20190830:]\r\n[OPT:V,{PLANNER_BLOCKS},{RX_BUFFER_SIZE}]\r\n".encode())
            return b"ok\r\n"
        if text == "$G":
            g = self._gstate
            modes = f"G{g.motion} G54 G17 {'G20' if g.inches else 'G21'} {'G90' if g.absolute else 'G91'} G94 M{g.laser} M9 T0"
            self._reply(f"[GC:{modes} F{g.feed:g} S{g.power:g}]\r\n".encode())
            return b"ok\r\n"
        if text == "$X":
            if self._state == "Alarm":
                self._state = "Idle"
                self._reply(b"[MSG:Caution: Unlocked]\r\n")
            return b"ok\r\n"
        if text == "$H":
            if not self.settings.get(22):
                return b"error:5\r\n"
            if busy:
                return b"error:8\r\n"
            self._state = "Home"
            self._homing_end = now + 1.0 / self.time_scale
            return None  # 'ok' when the cycle ends
        if text == "$C":
            if busy:
                return b"error:8\r\n"
            if self._check:
                self._reply(b"[MSG:Disabled]\r\nok\r\n")
                self._check = False
                self._soft_reset()
                return None
            self._check = True
            self._reply(b"[MSG:Enabled]\r\n")
            return b"ok\r\n"
        if text.startswith("$") and "=" in text and text[1:].split("=")[0].isdigit():
            if busy:
                return b"error:8\r\n"
            key, _, value = text[1:].partition("=")
            try:
                number, val = int(key), float(value)
            except ValueError:
                return b"error:2\r\n"
            if number not in self.settings:
                return b"error:3\r\n"
            if val < 0:
                return b"error:4\r\n"
            self.settings[number] = val
            self._gstate.rapid = (self.settings[110], self.settings[111], self.settings[112])
            return b"ok\r\n"
        return b"error:3\r\n"

    # ---------------------------------------------------------------- planner
    def _advance(self, now: float) -> None:
        dt = (now - self._last) * self.time_scale
        self._last = now
        if self._critical or self._hold or self._door or self._frozen or self._homing_end is not None:
            self._refresh_state()
            return
        while self._planner and dt > 0:
            block = self._planner[0]
            rate = self._ov[1] if block.kind == 0 else self._ov[0]
            if block.kind == 4:
                rate = 100
            need = (block.seconds - block.done) * 100.0 / rate
            if dt >= need:
                dt -= need
                self._planner.popleft()
                if block.kind != 4:
                    self._mpos = list(block.end)
            else:
                block.done += dt * rate / 100.0
                t = block.done / block.seconds if block.seconds else 1.0
                if block.kind != 4:
                    self._mpos = [s + (e - s) * t for s, e in zip(block.start, block.end, strict=True)]
                dt = 0
        self._refresh_state()

    def _refresh_state(self) -> None:
        if self._state in ("Alarm", "Home"):
            return
        if self._check:
            self._state = "Check"
        elif self._door:
            self._state = "Door"
        elif self._hold:
            self._state = "Hold"
        else:
            self._state = "Run" if self._planner else "Idle"

    def _emitting(self) -> bool:
        if self._state in ("Alarm", "Door", "Check", "Home") or self._critical:
            return False
        if self.settings.get(32):
            if self._hold or not self._planner:
                return False
            block = self._planner[0]
            return block.kind in (1, 2, 3) and block.laser in (3, 4) and block.power * self._ov[2] > 0
        if self._hold and self._spindle_stop:
            return False
        return self._gstate.laser in (3, 4) and self._gstate.power > 0

    def _update_laser(self, now: float) -> None:
        on = self._emitting()
        if on != self._laser:
            self._laser = on
            self.laser_events.append((now, on))

    def _state_text(self) -> str:
        if self._state == "Hold":
            return "Hold:0"
        if self._state == "Door":
            return "Door:0"
        return self._state

    def _status_report(self) -> str:
        self._reports += 1
        mask = int(self.settings.get(10, 1))
        pos = ",".join(f"{v:.3f}" for v in self._mpos)
        parts = [self._state_text(), f"MPos:{pos}" if mask & 1 else f"WPos:{pos}"]
        if mask & 2:
            parts.append(f"Bf:{PLANNER_BLOCKS - len(self._planner)},{RX_BUFFER_SIZE - len(self._rx)}")
        feed = 0.0
        if self._planner and not self._hold:
            block = self._planner[0]
            feed = _block_feed(block) * (self._ov[1] if block.kind == 0 else self._ov[0]) / 100.0
        power = self._gstate.power if self._gstate.laser in (3, 4) else 0.0
        parts.append(f"FS:{feed:.0f},{power:.0f}")
        if self._reports % 10 == 1:
            parts.append("WCO:0.000,0.000,0.000")
        parts.append("Ov:{},{},{}".format(*self._ov))
        if self._laser:
            parts.append("A:S")
        return "<" + "|".join(parts) + ">"


def _block_feed(block: _Block) -> float:
    if block.seconds <= 0 or block.kind == 4:
        return 0.0
    return math.dist(block.start, block.end) / block.seconds * 60.0


def _fmt(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:.3f}"
