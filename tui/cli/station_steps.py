"""``embroform step ID start STEP --station NAME``: a machine step on a station's real machines.

The laser steps stream the job's G-code through :class:`tui.machines.LaserMachine`
(the dashboard's laser, over the station's serial port); the embroidery step
delivers the design (verified read-back, with its INF) to the station's volume
and then follows the machine session, asking the operator at the terminal at
each wait (hoop and calibration, start, the colour stop, completion). The
step is recorded as started only once the machine answered, runs at most
once, and ends ``done`` or ``needs_attention`` with the reason
(:func:`jobs.machine.run_machine_step`). Ctrl-C or SIGTERM aborts: feed hold
and soft reset on the laser, a stop on the embroidery session.
"""

from __future__ import annotations

import select
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from embroform.errors import Cancelled
from embroform.progress import CancelToken
from jobs import stations
from jobs.db import JobDB
from jobs.machine import run_station_step
from jobs.states import DEVICE_KIND, StepName

from .device_cmds import StopSignals, clock_text, warn_unconfirmed


@contextmanager
def _stop_on_signals(token: CancelToken) -> Iterator[None]:
    """SIGINT and SIGTERM cancel ``token`` (the machine is then stopped safely).

    The handlers only write to :class:`StopSignals`' pipe; a watcher thread
    reads it and cancels the token, so nothing takes a lock or prints inside a
    handler. The previous handlers come back afterwards.
    """
    done = threading.Event()

    def watch(signals: StopSignals) -> None:
        while not done.is_set():
            for sig in signals.wait(0.1):
                if not token.cancelled:
                    print(f"\n{sig.name}: stopping the machine safely", file=sys.stderr, flush=True)
                token.cancel(f"stopped by {sig.name}")

    with StopSignals() as signals:
        watcher = threading.Thread(target=watch, args=(signals,), name="stop-signals", daemon=True)
        watcher.start()
        try:
            yield
        finally:
            done.set()
            watcher.join()


def _progress_printer(machine: Any, quiet: bool) -> Callable[[str, float, str], None]:
    tty = sys.stdout.isatty()
    last = [0.0]

    def show(stage: str, fraction: float, message: str = "") -> None:
        now = time.monotonic()
        if quiet or (not tty and now - last[0] < 5.0):
            return
        last[0] = now
        eta = machine.info().eta_s
        line = f"{stage:<10} {100 * fraction:5.1f}%  ETA {clock_text(eta)}  {message}"
        print(("\r" if tty else "") + line[:100], end="" if tty else "\n", flush=True)

    return show


def _read_answer(token: CancelToken) -> str:
    """A line of the operator's input, or ``""`` as soon as ``token`` is cancelled (a signal
    must not wait for Enter). Input that is no file (a test's text) is read at once."""
    try:
        fd = sys.stdin.fileno()
    except (AttributeError, OSError, ValueError):
        return sys.stdin.readline()
    while not token.cancelled:
        if select.select([fd], [], [], 0.1)[0]:
            return sys.stdin.readline()
    return ""


def _terminal_operator(token: CancelToken) -> Callable[[str, str], None]:
    """The embroidery session's waits, answered at the terminal (Enter: done; end of input: stop)."""
    def ask(stage: str, text: str) -> None:
        print(f"\n[{stage}] {text}\n  Press Enter when done (Ctrl-C stops the machine).", flush=True)
        line = _read_answer(token)
        if token.cancelled:
            raise Cancelled(token.reason or "stopped")
        if not line:
            raise Cancelled(f"no answer from the operator at '{stage}' (the input ended)")

    return ask


def station_machine(st: stations.Station, step: StepName, token: CancelToken) -> Any:
    """The station's machine for ``step``, connected (raises ``DeviceError`` before anything is recorded)."""
    kind = DEVICE_KIND[step]
    if kind == "laser":
        from controller.laser import LaserService
        from controller.transports import SerialTransport

        from ..machines import LaserMachine

        machine: Any = LaserMachine(f"{st.name}-laser", LaserService(SerialTransport(st.laser_port, st.baud)),
                                    model=f"GRBL on {st.laser_port}")
    else:
        from controller.embroidery import EmbroideryService
        from jobs.devices import EmbroideryAdapter

        volume = stations.find_volume(st.embroidery)
        machine = EmbroideryAdapter(EmbroideryService(volume), _terminal_operator(token),
                                    name=f"{st.name}-embroidery", model=f"USB volume {volume}")
    connect = getattr(machine, "connect", None)
    if connect is not None:
        connect()
    return machine


def run_on_station(db: JobDB, job_id: int, step: str, station_name: str, *, operator: str, quiet: bool) -> int:
    """Run one machine step on a station; returns the command's exit status."""
    name = StepName(step)
    if name not in DEVICE_KIND:
        raise stations.StationError(f"Step '{step}' is done by hand, not on a machine.",
                                    f"Start it without --station: embroform step {job_id} start {step}.")
    st = stations.station(db, station_name)
    token = CancelToken()
    with _stop_on_signals(token):
        machine = station_machine(st, name, token)
        try:
            state = run_station_step(db, job_id, name, machine, st.name, operator=operator, cancel=token,
                                     progress=_progress_printer(machine, quiet) if hasattr(machine, "info")
                                     else lambda *a: None)
        finally:
            close = getattr(machine, "close", None)
            if close is not None:
                close()
    row = db.step(job_id, name)
    if not quiet:
        print()
    result = getattr(getattr(machine, "service", None), "result", None)
    halt = getattr(result, "halt", None)
    if state != "done" and halt is not None and not halt.laser_off:
        warn_unconfirmed(halt.describe())
    print(f"job {job_id}: {step} on {st.name} → {state}" + (f": {row['message']}" if row["message"] else ""),
          file=sys.stdout if state == "done" else sys.stderr)
    if state == "done":
        return 0
    return 130 if token.cancelled else 1
