"""The dashboard's machines: each one a ``jobs`` machine adapter with live state.

:class:`LaserMachine` wraps ``controller``'s :class:`~controller.laser.LaserService`
(real laser or the GRBL simulator): :meth:`run` is what
:func:`jobs.machine.run_machine_step` calls once the step is recorded as
started; pause, resume and abort go straight to the service (realtime bytes,
any thread). :meth:`info` turns the service's status into the dashboard's
:class:`~tui.backend.DeviceInfo`.

:class:`StandInEmbroidery` is a small embroidery machine simulation used by
``--mock`` until ``controller``'s embroidery machine mock is available: it
"stitches" two colour blocks at a set speed and stops at the colour change
until the operator confirms the thread and bobbin change.

Nothing here decides whether a step may run; ``jobs`` does that.
"""

from __future__ import annotations

import collections
import shutil
import threading
import time
from pathlib import Path
from typing import Any

from controller.errors import ConnectionLost, DeviceError
from controller.laser import LaserService, prepare_text
from controller.status import JobState as MachineJob
from controller.status import LaserStatus
from embroform.errors import Cancelled
from embroform.progress import CancelToken, Progress

from .backend import DeviceInfo

RX_BUFFER = 128
"""GRBL's receive buffer, bytes (for the fill shown)."""

STAND_IN_GCODE = """\
; stand-in job for the mock laser: a 40 mm square at low power
G21 G90
M4 S0
G0 X0 Y0
G1 X40 Y0 S50 F1200
G1 X40 Y40
G1 X0 Y40
G1 X0 Y0
M5 S0
"""


def _log_line(text: str) -> str:
    return time.strftime("%H:%M:%S ") + text


class LaserMachine:
    """A laser for the step machine and the dashboard.

    Parameters
    ----------
    name : str
    service : LaserService
        The device service (its transport unopened or open).
    model : str
    stand_in : bool
        When the step has no G-code file (a pipeline without the export stage),
        stream :data:`STAND_IN_GCODE` instead of refusing. Only for mocks.
    poll_s : float
        How often :meth:`run` looks at the service's status.
    stand_in_gcode : str
        The stand-in job's G-code (benchmarks stream a long one).
    """

    kind = "laser"

    def __init__(self, name: str, service: LaserService, *, model: str = "GRBL 1.1",
                 stand_in: bool = False, poll_s: float = 0.02, stand_in_gcode: str = STAND_IN_GCODE) -> None:
        self.name, self.service, self.model = name, service, model
        self.stand_in, self.poll_s, self.stand_in_gcode = stand_in, poll_s, stand_in_gcode
        self.log: collections.deque[str] = collections.deque(maxlen=200)
        self.job_id: int | None = None
        self.step: str | None = None
        self.connected = False
        self.message = ""
        self._last_job: MachineJob | None = None
        service.on_status = self._on_status

    def _on_status(self, status: LaserStatus) -> None:
        if status.job is not self._last_job:
            self._last_job = status.job
            self.log.append(_log_line(f"{status.job.value} ({status.machine})"
                                      + (f": {status.last_error}" if status.last_error else "")))
        if status.job is MachineJob.INTERRUPTED:
            self.connected = False
            self.message = ("Connection to the laser lost: the job is halted and nothing is resent. "
                            "Check the cable; the machine's position is unknown.")

    def connect(self) -> None:
        """Connect to the laser and read its state (raises ``DeviceError``)."""
        info = self.service.connect()
        self.connected = True
        self.message = ""
        self.log.append(_log_line(f"connected: GRBL {info.version}, state {info.state}"))

    def close(self) -> None:
        """Abort any job (laser off) and close the link."""
        try:
            self.service.close()
        except DeviceError as exc:
            self.log.append(_log_line(f"closing: {exc}"))

    # ----------------------------------------------------------- step machine
    def run(self, step: Any, files: list[Path], settings: dict[str, Any], progress: Progress,
            cancel: CancelToken) -> str:
        """Stream the step's G-code and wait for the end (see ``jobs.machine.MachineAdapter``)."""
        gcode = [f for f in files if f.suffix.lower() in (".gcode", ".nc", ".gc")]
        if gcode:
            program: Any = gcode[0]
        elif self.stand_in:
            program = prepare_text(self.stand_in_gcode, name="stand-in job")
            self.log.append(_log_line("no G-code file from the pipeline: streaming the mock's stand-in square"))
        else:
            raise DeviceError(f"Step '{step}' has no G-code file to send to the laser.",
                              "Recompute the job with the export stage.")
        self.message = ""
        # The step machine's token may ask the database (one connection per thread),
        # so it is polled here, in the caller's thread; the service's thread gets its own.
        own = CancelToken()
        self.service.start(program, cancel=own)
        self.connected = True
        try:
            while self.service.running:
                if cancel.cancelled and not own.cancelled:
                    own.cancel(cancel.reason or "the job was cancelled")
                    self.log.append(_log_line("job cancelled: aborting (laser off)"))
                status = self.service.status
                progress(str(step), status.fraction, status.machine)
                time.sleep(self.poll_s)
        finally:
            self.service.wait(timeout=10.0)
        status = self.service.status
        if status.job is MachineJob.DONE:
            return f"streamed {status.lines_acked} lines to {self.name}"
        if status.job is MachineJob.ABORTED:
            self.message = "Aborted. The laser is off."
            raise Cancelled(f"aborted on {self.name}; the laser is off", "Confirm or redo the step.")
        if status.job is MachineJob.INTERRUPTED:
            raise ConnectionLost(f"The link to {self.name} was lost mid-job; nothing was resent.",
                                 "Reconnect, check the work, then confirm or redo the step.")
        self.message = status.last_error or "The laser job failed."
        raise DeviceError(f"The laser job on {self.name} failed: {status.last_error}", "See the device log.")

    # --------------------------------------------------------------- controls
    def pause(self) -> None:
        self.service.pause()
        self.log.append(_log_line("feed hold (laser off while held)"))

    def resume(self) -> None:
        self.service.resume()
        self.log.append(_log_line("resume"))

    def abort(self) -> DeviceInfo:
        """Abort, wait for the controller to report the end, and return the state after."""
        self.service.abort()
        self.log.append(_log_line("abort requested: feed hold, soft reset"))
        self.service.wait(timeout=10.0)
        return self.info()

    def continue_colour_stop(self) -> None:
        raise DeviceError("The laser has no colour stop.", "Use it on the embroidery machine.")

    def laser_off(self, status: LaserStatus) -> bool | None:
        """Whether the laser is known to be off (``None``: unknown, the link is down)."""
        if status.job is MachineJob.INTERRUPTED or not self.connected:
            return None
        if status.job in (MachineJob.RUNNING, MachineJob.CHECKING, MachineJob.ABORTING):
            return False
        return True

    def info(self) -> DeviceInfo:
        status = self.service.status
        busy = self.service.running
        machine = status.machine if self.connected else "disconnected"
        state = status.machine if busy else machine
        if busy and status.job is MachineJob.PAUSED:
            state = "Hold"
        elif busy and not state.startswith(("Run", "Hold", "Jog", "Home")):
            state = "Run"  # streaming has begun; the first status report is on its way
        fill = None if status.rx_free is None else max(0.0, 1.0 - status.rx_free / RX_BUFFER)
        message = self.message or (status.last_error or "" if status.job.final else "")
        return DeviceInfo(self.name, "laser", self.connected, state, position=status.position,
                          buffer_fill=fill, progress=status.fraction if busy or status.job.final else None,
                          eta_s=status.eta_s if busy else None, job_id=self.job_id if busy else None,
                          step=self.step if busy else None, laser_off=self.laser_off(status),
                          message=message, log=tuple(self.log)[-40:])


class StandInEmbroidery:
    """A simulated embroidery machine: takes the design file, stitches, stops at the colour change.

    Parameters
    ----------
    name : str
    volume : Path
        The folder that plays the machine's USB storage.
    stitches_per_s : float
        Stitching speed.
    stitches : int
        Stitches of a design when the file does not say (both blocks together).
    """

    kind = "embroidery"

    def __init__(self, name: str, volume: Path, *, stitches_per_s: float = 400.0, stitches: int = 400,
                 model: str = "stand-in embroidery machine (mock)") -> None:
        self.name, self.volume, self.model = name, Path(volume), model
        self.stitches_per_s, self.stitches = stitches_per_s, stitches
        self.log: collections.deque[str] = collections.deque(maxlen=200)
        self.connected = True
        self.state = "idle"
        self.message = ""
        self.done = 0
        self.job_id: int | None = None
        self.step: str | None = None
        self._lock = threading.Lock()
        self._paused = threading.Event()
        self._aborted = threading.Event()
        self._colour_ok = threading.Event()
        self._lost = threading.Event()

    def connect(self) -> None:
        self.volume.mkdir(parents=True, exist_ok=True)

    def close(self) -> None:
        self._aborted.set()

    def disconnect(self) -> None:
        """Fault injection: the machine's link drops."""
        self._lost.set()

    def run(self, step: Any, files: list[Path], settings: dict[str, Any], progress: Progress,
            cancel: CancelToken) -> str:
        if not self.connected or self._lost.is_set():
            self.connected = False
            raise ConnectionLost(f"{self.name} is not connected.", "Check its USB link.")
        for flag in (self._paused, self._aborted, self._colour_ok):
            flag.clear()
        self.volume.mkdir(parents=True, exist_ok=True)
        design = next((f for f in files if f.is_file()), None)
        self.state, self.done, self.message = "delivering", 0, ""
        if design is not None:
            shutil.copyfile(design, self.volume / design.name)
            self.log.append(_log_line(f"delivered {design.name}"))
        else:
            self.log.append(_log_line("no design file from the pipeline: stitching the mock's stand-in design"))
        half = self.stitches // 2
        self.state = "stitching"
        self._stitch(0, half, progress, cancel, str(step))
        self.state = "colour_stop"
        self.message = ("Colour stop: change the top thread to the tunnel thread and the bobbin to a "
                        "regular bobbin, then continue.")
        self.log.append(_log_line("colour stop after block 1 (lacing)"))
        while not self._colour_ok.wait(0.02):
            self._check(cancel)
        self.state, self.message = "stitching", ""
        self.log.append(_log_line("block 2 (tunnels)"))
        self._stitch(half, self.stitches, progress, cancel, str(step))
        self.state = "finished"
        self.log.append(_log_line(f"finished {self.stitches} stitches"))
        return f"stitched {self.stitches} stitches in 2 colour blocks on {self.name}"

    def _check(self, cancel: CancelToken) -> None:
        if self._lost.is_set():
            self.connected, self.state = False, "disconnected"
            self.message = "Connection to the embroidery machine lost; it stopped. Nothing is resent."
            self.log.append(_log_line("connection lost"))
            raise ConnectionLost(f"The link to {self.name} was lost mid-design.", "Check it, then confirm or redo.")
        if self._aborted.is_set() or cancel.cancelled:
            self.state, self.message = "idle", "Aborted by the operator; the machine stopped."
            self.log.append(_log_line("aborted"))
            raise Cancelled(f"aborted on {self.name}", "Confirm or redo the step.")

    def _stitch(self, start: int, end: int, progress: Progress, cancel: CancelToken, step: str) -> None:
        self.done = start
        t = time.monotonic()
        while self.done < end:
            time.sleep(0.01)
            self._check(cancel)
            now = time.monotonic()
            if not self._paused.is_set():
                self.done = min(end, self.done + max(1, int((now - t) * self.stitches_per_s)))
            t = now
            progress(step, self.done / self.stitches, self.state)

    def pause(self) -> None:
        if self.state != "stitching":
            raise DeviceError(f"{self.name} is not stitching.", "Nothing to pause.")
        self._paused.set()
        self.state = "paused"

    def resume(self) -> None:
        if not self._paused.is_set():
            raise DeviceError(f"{self.name} is not paused.", "Nothing to resume.")
        self._paused.clear()
        self.state = "stitching"

    def abort(self) -> DeviceInfo:
        self._aborted.set()
        end = time.monotonic() + 2.0
        while self.state in ("stitching", "paused", "colour_stop", "delivering") and time.monotonic() < end:
            time.sleep(0.01)
        return self.info()

    def continue_colour_stop(self) -> None:
        if self.state != "colour_stop":
            raise DeviceError(f"{self.name} is not at a colour stop.", "Nothing to continue.")
        self._colour_ok.set()

    def info(self) -> DeviceInfo:
        busy = self.state in ("stitching", "paused", "colour_stop", "delivering")
        left = (self.stitches - self.done) / self.stitches_per_s if busy else None
        return DeviceInfo(self.name, "embroidery", self.connected and not self._lost.is_set(),
                          self.state, progress=self.done / self.stitches if self.stitches else None,
                          eta_s=left, job_id=self.job_id if busy else None, step=self.step if busy else None,
                          message=self.message, log=tuple(self.log)[-40:])
