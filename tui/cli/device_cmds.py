"""``embroform laser ...``, ``embroform embroidery deliver`` and ``embroform devices``
(owner: the device controller issue).

The logic lives in :mod:`controller`; this module parses arguments, prints
progress, and turns Ctrl-C into a safe abort (feed hold, soft reset: the laser
is off).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time

from controller.discovery import discover
from controller.embroidery import deliver
from controller.errors import DeviceError
from controller.grbl.driver import StreamMode
from controller.laser import LaserService
from controller.mock import GrblFaults, GrblSimulator
from controller.status import JobState, LaserStatus
from controller.transports import SerialTransport
from embroform.errors import InputError

FAULTS = ("disconnect_after", "error_on_line", "alarm_after", "stall_after", "garbage_every")


def _service(args: argparse.Namespace, **kwargs) -> LaserService:
    mode = StreamMode(getattr(args, "mode", "count"))
    return LaserService(SerialTransport(args.port, args.baud), mode=mode, **kwargs)


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "--:--"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else f"{seconds // 60}:{seconds % 60:02d}"


def _line(s: LaserStatus) -> str:
    pos = "" if s.position is None else f"  X{s.position[0]:.2f} Y{s.position[1]:.2f}"
    return (f"{s.job.value:<11} {100 * s.fraction:5.1f}%  {s.lines_acked}/{s.lines_total} lines  "
            f"ETA {_clock(s.eta_s)}  {s.machine}{pos}")


def _follow(svc: LaserService, quiet: bool) -> LaserStatus:
    """Print progress until the job ends; Ctrl-C aborts it safely."""
    tty = sys.stdout.isatty()
    last_print = 0.0
    try:
        while svc.running:
            svc.wait(0.2)
            now = time.monotonic()
            if not quiet and (tty or now - last_print >= 5.0):
                last_print = now
                print(("\r" if tty else "") + _line(svc.status), end="" if tty else "\n", flush=True)
    except KeyboardInterrupt:
        print("\nabort requested: feed hold, then soft reset (the laser goes off)", file=sys.stderr)
        svc.abort()
        svc.wait(10.0)
    final = svc.status
    if not quiet:
        print(("\r" if tty else "") + _line(final))
    return final


def _finish(svc: LaserService, final: LaserStatus) -> int:
    result = svc.result
    if final.job is JobState.DONE:
        return 0
    if final.job is JobState.ABORTED:
        print(f"aborted after {final.lines_acked} of {final.lines_total} lines; the laser is off. "
              + (f"GRBL raised ALARM:{final.alarm} on the reset, as expected: check the machine, then "
                 "'embroform laser unlock' or home it." if final.alarm else ""), file=sys.stderr)
        return 130
    if result is not None and result.error is not None:
        raise result.error
    raise DeviceError(f"The job ended {final.job.value}: {final.last_error}", "")


# ------------------------------------------------------------------ handlers
def cmd_stream(args: argparse.Namespace) -> int:
    with _service(args) as svc:
        info = svc.connect()
        if not args.quiet:
            print(f"GRBL {info.version} on {args.port}: laser mode {'on' if info.laser_mode else 'OFF'}, "
                  f"$30={info.max_power:g}, {info.state}", flush=True)
        svc.start(args.file, check=args.check, home=args.home)
        final = _follow(svc, args.quiet)
        return _finish(svc, final)


def cmd_frame(args: argparse.Namespace) -> int:
    with _service(args) as svc:
        svc.connect()
        svc.frame(args.file, feed=args.feed)
        final = _follow(svc, args.quiet)
        return _finish(svc, final)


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
        print(f"stopped: {len(sim.received_lines)} lines received, {sim.rx_dropped} bytes dropped, "
              f"receive buffer peak {sim.rx_peak}/128, laser {'ON' if sim.laser_on else 'off'}",
              file=sys.stderr)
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
        "not in alarm. On 'error:N' the job stops, the machine is halted (feed hold, then soft\n"
        "reset) and the line is named. Ctrl-C aborts the same way: the laser is off.\n\n"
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
        "(M5, S0), so the operator can check the sheet's placement.",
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

