"""``embroform laser ...``, ``embroform embroidery deliver`` and ``embroform devices``
(owner: the device controller issue).

The logic lives in :mod:`controller`; this module parses arguments, prints
progress, and turns Ctrl-C and SIGTERM into a confirmed abort (feed hold, soft
reset, GRBL's answer awaited before it says the laser is off).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import sys
import threading
import time
from collections.abc import Callable

from controller.discovery import discover
from controller.embroidery import deliver
from controller.errors import DeviceError
from controller.grbl.driver import StreamMode
from controller.laser import LaserService
from controller.mock import GrblFaults, GrblSimulator
from controller.status import JobState, LaserStatus
from controller.transports import SerialTransport
from embroform.errors import InputError

FAULTS = ("disconnect_after", "error_on_line", "alarm_after", "stall_after", "freeze_after", "garbage_every")


def _service(args: argparse.Namespace, **kwargs) -> LaserService:
    mode = StreamMode(getattr(args, "mode", "count"))
    return LaserService(SerialTransport(args.port, args.baud), mode=mode, **kwargs)


def clock_text(seconds: float | None) -> str:
    if seconds is None:
        return "--:--"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else f"{seconds // 60}:{seconds % 60:02d}"


def _line(s: LaserStatus) -> str:
    pos = "" if s.position is None else f"  X{s.position[0]:.2f} Y{s.position[1]:.2f}"
    return (f"{s.job.value:<11} {100 * s.fraction:5.1f}%  {s.lines_acked}/{s.lines_total} lines  "
            f"ETA {clock_text(s.eta_s)}  {s.machine}{pos}")


class StopSignals:
    """SIGINT and SIGTERM during a laser job, handed to the main loop through a pipe.

    The handlers only write the signal's number to a pipe: no lock is taken
    inside a handler (one could deadlock the code it interrupts) and no
    ``KeyboardInterrupt`` cuts through the job's waits. The loop waits on the
    pipe, so it acts on a signal at once. The previous handlers come back on
    exit. Off the main thread (where Python cannot install handlers) nothing
    is installed.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __enter__(self) -> StopSignals:
        self._read, self._write = os.pipe()
        for fd in (self._read, self._write):
            os.set_blocking(fd, False)
        self._previous = {}
        if threading.current_thread() is threading.main_thread():
            self._previous = {sig: signal.signal(sig, self._handle) for sig in self.SIGNALS}
        return self

    def _handle(self, signum: int, frame: object) -> None:
        try:
            os.write(self._write, bytes((signum,)))
        except BlockingIOError:
            pass  # the pipe is full of signals not yet read: one more changes nothing

    def wait(self, timeout: float) -> list[signal.Signals]:
        """Signals received so far, waiting up to ``timeout`` seconds for one."""
        ready, _, _ = select.select([self._read], [], [], timeout)
        if not ready:
            return []
        return [signal.Signals(n) for n in os.read(self._read, 64)]

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        os.close(self._read)
        os.close(self._write)


ABORT_WAIT_S = 10.0
"""Longest the command waits, after an abort, for the job to end with GRBL's answer to the halt."""


def _follow(svc: LaserService, quiet: bool, signals: StopSignals) -> LaserStatus:
    """Print progress until the job ends; a signal aborts it, a second one resets at once."""
    tty = sys.stdout.isatty()
    last_print = 0.0
    aborted_at = None
    while svc.running:
        got = signals.wait(0.2 if aborted_at is None else 0.02)  # aborting: notice the end at once
        now = time.monotonic()
        if got:
            if aborted_at is None:
                aborted_at = now
                print(f"\n{got[0].name}: abort: feed hold, then soft reset; waiting for GRBL to confirm "
                      "the laser off", file=sys.stderr, flush=True)
            else:
                print(f"{got[-1].name} again: soft reset sent at once", file=sys.stderr, flush=True)
            svc.abort()
        if aborted_at is not None:
            if now - aborted_at > ABORT_WAIT_S:
                break
            continue
        if not quiet and (tty or now - last_print >= 5.0):
            last_print = now
            print(("\r" if tty else "") + _line(svc.status), end="" if tty else "\n", flush=True)
    final = svc.status
    if not quiet:
        print(("\r" if tty else "") + _line(final))
    return final


def warn_unconfirmed(text: str) -> None:
    print(f"!!! {text}\n!!! Switch the laser off at the machine (power switch or emergency stop) NOW.",
          file=sys.stderr, flush=True)


def _finish(svc: LaserService, final: LaserStatus) -> int:
    if final.job is JobState.DONE:
        return 0
    if not final.job.final:
        warn_unconfirmed(f"could NOT confirm the laser off: the job was still {final.job.value} "
                          f"{ABORT_WAIT_S:g} s after the abort, with no answer from GRBL.")
        raise DeviceError("The laser job did not end after the abort.", "Check the machine and the cable.")
    result = svc.result
    halt = result.halt if result is not None else None
    if halt is not None and not halt.laser_off:
        warn_unconfirmed(halt.describe())
    if final.job is JobState.ABORTED:
        print(f"aborted after {final.lines_acked} of {final.lines_total} lines. "
              + (halt.describe() if halt is not None else "Nothing had been sent; the laser is off.")
              + (f" ALARM:{final.alarm} is expected after a reset during motion: check the machine, then "
                 "'embroform laser unlock' or home it." if final.alarm else ""), file=sys.stderr)
        return 130
    if halt is not None and halt.laser_off:
        print(halt.describe(), file=sys.stderr)
    if result is not None and result.error is not None:
        raise result.error
    raise DeviceError(f"The job ended {final.job.value}: {final.last_error}", "")


def _run(svc: LaserService, signals: StopSignals, quiet: bool, start: Callable[[], None]) -> int:
    """Start the job unless a signal came while connecting, follow it, and say how it ended."""
    if signals.wait(0):
        print("interrupted before the job started: nothing was sent to the laser", file=sys.stderr)
        return 130
    start()
    return _finish(svc, _follow(svc, quiet, signals))


# ------------------------------------------------------------------ handlers
def cmd_stream(args: argparse.Namespace) -> int:
    with StopSignals() as signals, _service(args) as svc:
        info = svc.connect()
        if not args.quiet:
            print(f"GRBL {info.version} on {args.port}: laser mode {'on' if info.laser_mode else 'OFF'}, "
                  f"$30={info.max_power:g}, {info.state}", flush=True)
        return _run(svc, signals, args.quiet, lambda: svc.start(args.file, check=args.check, home=args.home))


def cmd_frame(args: argparse.Namespace) -> int:
    with StopSignals() as signals, _service(args) as svc:
        svc.connect()
        return _run(svc, signals, args.quiet, lambda: svc.frame(args.file, feed=args.feed))


def cmd_status(args: argparse.Namespace) -> int:
    with _service(args) as svc:
        info = svc.connect()
        status = svc.refresh()
        data = {
            "port": args.port, "version": info.version, "laser_mode": info.laser_mode,
            "max_power": info.max_power, "homing": info.homing_enabled, "state": status.machine,
            "position": status.position, "planner_free": status.planner_free, "rx_free": status.rx_free,
            "overrides": status.overrides, "messages": list(svc.driver.messages),
        }
        if args.json:
            json.dump(data, sys.stdout, indent=2)
            print()
        else:
            for key, value in data.items():
                if key != "messages":
                    print(f"{key:>13}: {value}")
            if not info.laser_mode:
                print("      warning: laser mode is off ($32=0); laser jobs will be refused until '$32=1'.")
    return 0


def cmd_unlock(args: argparse.Namespace) -> int:
    with _service(args) as svc:
        svc.connect()
        if args.home:
            svc.home()
            print("homed; the alarm is cleared")
        else:
            svc.unlock()
            print("unlocked ($X). The machine's position is what GRBL believes it is: check it before cutting.")
    return 0


def _parse_faults(items: list[str]) -> GrblFaults:
    values: dict[str, int] = {}
    for item in items:
        key, _, value = item.partition("=")
        key = key.replace("-", "_")
        if key not in FAULTS or not value.isdigit():
            raise InputError(f"Unknown fault {item!r}.", f"Use NAME=N with NAME one of: {', '.join(FAULTS)}.")
        values[key] = int(value)
    return GrblFaults(**values)


def cmd_simulate(args: argparse.Namespace) -> int:
    settings = {32: 0 if args.laser_mode_off else 1, 22: 1 if args.homing else 0}
    sim = GrblSimulator(settings, baud=None if args.no_pacing else args.baud, time_scale=args.time_scale,
                        faults=_parse_faults(args.fault or []))
    path = sim.attach_pty()
    print(path, flush=True)
    if not args.quiet:
        print(f"GRBL 1.1 simulator on {path} ({'unpaced' if args.no_pacing else f'{args.baud} baud'}, "
              f"motion x{args.time_scale:g}). Try:\n  embroform laser stream FILE --port {path}\n"
              "Ctrl-C stops it.", file=sys.stderr, flush=True)
    stop = threading.Event()
    # explicit handlers: a process started in the background of a script inherits SIGINT ignored
    previous = {sig: signal.signal(sig, lambda *a: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        while not stop.wait(0.2):
            pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        sim.stop()
    if not args.quiet:
        rt = sim.realtime_received
        print(f"stopped: {len(sim.received_lines)} lines received, {sim.rx_dropped} bytes dropped, "
              f"receive buffer peak {sim.rx_peak}/128, {rt.count(0x21)} feed holds and {rt.count(0x18)} "
              f"soft resets received, laser {'ON' if sim.laser_on else 'off'}, "
              f"{sim.planner_blocks} moves buffered", file=sys.stderr)
    return 0


def cmd_deliver(args: argparse.Namespace) -> int:
    receipt = deliver(args.design, args.to, name=args.name, fat83=args.fat83, overwrite=args.overwrite,
                      eject=args.eject)
    if args.json:
        json.dump({"name": receipt.name, "path": str(receipt.path), "size": receipt.size,
                   "sha256": receipt.sha256, "eject": receipt.eject, "companions": list(receipt.companions)},
                  sys.stdout, indent=2)
        print()
    else:
        extra = f", with {', '.join(receipt.companions)}" if receipt.companions else ""
        print(f"delivered {receipt.path} ({receipt.size} bytes){extra}, read back and verified, "
              f"SHA-256 {receipt.sha256[:16]}...; {receipt.eject}")
    return 0


def cmd_devices(args: argparse.Namespace) -> int:
    found = discover()
    if args.json:
        json.dump(found.to_dict(), sys.stdout, indent=2)
        print()
        return 0
    if found.candidates:
        print(f"{'kind':<7} {'path':<28} {'vid:pid':<10} {'role':<8} description")
        for c in found.candidates:
            print(f"{c.kind:<7} {c.path:<28} {c.vid_pid or '-':<10} {c.role:<8} {c.chip or c.description}")
    for note in found.notes:
        print(f"note: {note}")
    return 0


# ------------------------------------------------------------------ parsers
def _port_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", required=True, help="serial port of the laser (see 'embroform devices')")
    p.add_argument("--baud", type=int, default=115200, help="link rate (GRBL 1.1: 115200)")


def register(sub: argparse._SubParsersAction, formatter: type) -> None:
    """Add the ``laser``, ``embroidery`` and ``devices`` commands."""
    laser = sub.add_parser(
        "laser", formatter_class=formatter, help="drive a GRBL laser cutter (or its simulator)",
        description="Drive a GRBL 1.1 laser: stream a job, frame it, query or unlock the machine, or run\n"
        "the simulator on a pseudo-terminal to try all of it without hardware. The port is opened\n"
        "with DTR and RTS held low, so an Arduino-based controller is not reset by connecting.",
    )
    lsub = laser.add_subparsers(dest="laser_command", metavar="ACTION", title="actions")
    lsub.required = True

    p = lsub.add_parser(
        "stream", formatter_class=formatter, help="stream a G-code job to the laser",
        description="Stream a GRBL G-code file with character counting against GRBL's 128-byte\n"
        "receive buffer ('$' lines are sent one at a time). Before anything is sent the machine is\n"
        "checked: laser mode on ($32=1), a full-power scale ($30) that covers the file's S values,\n"
        "not in alarm. On 'error:N' the job stops, the machine is halted and the line is named.\n"
        "Ctrl-C or SIGTERM aborts: feed hold at once, soft reset once the hold is in (a second\n"
        "Ctrl-C resets at once); the command exits non-zero only after GRBL answered the reset,\n"
        "saying the laser is off, or says loudly that it could NOT confirm it (link gone, no\n"
        "answer). A controller that stops answering for 5 s, or reports Run without moving for\n"
        "30 s plus the longest move in its planner, is halted the same way as stalled.\n\n"
        "Examples:\n  embroform laser stream cut.gcode --port /dev/ttyUSB0 --check\n"
        "  embroform laser simulate          # in another terminal; prints e.g. /dev/pts/5\n"
        "  embroform laser stream cut.gcode --port /dev/pts/5",
    )
    p.add_argument("file", help="G-code file (from 'embroform run ... --out DIR')")
    _port_args(p)
    p.add_argument("--check", action="store_true", help="run the file through GRBL's check mode ($C) first")
    p.add_argument("--home", action="store_true", help="home the machine ($H) before the job")
    p.add_argument("--mode", choices=[m.value for m in StreamMode], default="count",
                   help="count: character counting (default); response: one line per 'ok'")
    p.set_defaults(func=cmd_stream)

    p = lsub.add_parser(
        "frame", formatter_class=formatter, help="trace the job's outline with the laser off",
        description="Move around the bounding rectangle of the file's cutting moves at zero power\n"
        "(M5, S0), so the operator can check the sheet's placement. Ctrl-C or SIGTERM aborts it\n"
        "as it aborts 'laser stream' (feed hold, soft reset, GRBL's answer awaited).",
    )
    p.add_argument("file", help="G-code file whose outline to trace")
    _port_args(p)
    p.add_argument("--feed", type=float, default=3000.0, help="tracing speed, mm/min (default 3000)")
    p.set_defaults(func=cmd_frame)

    p = lsub.add_parser(
        "status", formatter_class=formatter, help="show the laser's version, settings and state",
        description="Connect, read the banner or version, '$$' and one status report, and print them.",
    )
    _port_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_status)

    p = lsub.add_parser(
        "unlock", formatter_class=formatter, help="clear an alarm ($X), or home ($H)",
        description="Clear GRBL's alarm lock with '$X' (only when you have checked the machine: its\n"
        "position may be wrong after an alarm), or run the homing cycle with --home.",
    )
    _port_args(p)
    p.add_argument("--home", action="store_true", help="home ($H) instead of unlocking")
    p.set_defaults(func=cmd_unlock)

    p = lsub.add_parser(
        "simulate", formatter_class=formatter, help="run the GRBL simulator on a pseudo-terminal",
        description="Start the GRBL 1.1 simulator on a pseudo-terminal, print its path on the first\n"
        "line of output, and run until Ctrl-C. It paces the link at the baud rate, keeps a real\n"
        "128-byte receive buffer (bytes that overflow it are dropped), runs moves at their feed\n"
        "(times --time-scale) and can inject faults.\n\n"
        "Example:\n  embroform laser simulate --time-scale 10 --fault error_on_line=50",
    )
    p.add_argument("--baud", type=int, default=115200, help="link rate to pace at (default 115200)")
    p.add_argument("--no-pacing", action="store_true", help="do not pace the link")
    p.add_argument("--time-scale", type=float, default=1.0, help="run motion this many times faster")
    p.add_argument("--laser-mode-off", action="store_true", help="start with $32=0 (to see the refusal)")
    p.add_argument("--homing", action="store_true", help="enable homing ($22=1): starts in alarm")
    p.add_argument("--fault", action="append", metavar="NAME=N",
                   help=f"inject a fault: {', '.join(FAULTS)} (repeatable)")
    p.set_defaults(func=cmd_simulate)

    emb = sub.add_parser(
        "embroidery", formatter_class=formatter, help="deliver designs to an embroidery machine",
        description="Put a design on an embroidery machine's USB stick or storage.",
    )
    esub = emb.add_subparsers(dest="embroidery_command", metavar="ACTION", title="actions")
    esub.required = True
    p = esub.add_parser(
        "deliver", formatter_class=formatter, help="copy a design to the machine's volume, verified",
        description="Copy a machine file (EXP, DST, PES, JEF...) onto a mounted volume: written under\n"
        "a temporary name, fsynced, renamed, read back and compared by SHA-256, synced, and ejected\n"
        "with --eject where the platform allows. The name must be safe for FAT32 (--fat83 makes an\n"
        "8.3 name); nothing is written outside the volume, and a full or read-only volume leaves\n"
        "nothing behind.\n\nExample:\n  embroform embroidery deliver out/pouch.exp --to /media/me/STICK --fat83",
    )
    p.add_argument("design", help="the machine file to deliver")
    p.add_argument("--to", required=True, metavar="PATH", help="mount point of the machine's volume")
    p.add_argument("--name", help="file name on the volume (default: the design's name)")
    p.add_argument("--fat83", action="store_true", help="use an 8.3 short name (NAME.EXT)")
    p.add_argument("--overwrite", action="store_true", help="replace a file of the same name")
    p.add_argument("--eject", action="store_true", help="eject the volume afterwards")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_deliver)

    p = sub.add_parser(
        "devices", formatter_class=formatter, help="list candidate machines and volumes",
        description="List serial ports with their USB VID:PID (known GRBL bridge chips: CH340/CH341,\n"
        "FTDI, CP210x, Arduino), USB devices through pyusb (where libusb is installed), and mounted\n"
        "removable volumes. Nothing is opened or written.",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_devices)

