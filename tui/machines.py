"""The dashboard's machines: each one a ``jobs`` machine adapter with live state.

:class:`LaserMachine` is ``jobs``' one laser adapter
(:class:`~jobs.devices.LaserAdapter`: GRBL's check pass, then the stream, on
controller's :class:`~controller.laser.LaserService`, real laser or simulator)
with live state: :meth:`run` is what :func:`jobs.machine.run_machine_step`
calls once the step is recorded as started; pause, resume and abort go
straight to the service (realtime bytes, any thread). :meth:`info` turns the
service's status into the dashboard's :class:`~tui.backend.DeviceInfo`.

:class:`EmbroideryMachine` runs ``jobs``' :class:`~jobs.devices.EmbroideryAdapter`
(verified delivery through controller's ``EmbroideryService``, then the
machine session) with the dashboard as its operator: each wait of the session
(hoop and calibration, start, the colour stop's thread and bobbin change,
completion) is shown as ``waiting_for`` until the operator continues.

Nothing here decides whether a step may run; ``jobs`` does that.
"""

from __future__ import annotations

import collections
import threading
import time
from pathlib import Path
from typing import Any

from controller.errors import DeviceError
from controller.laser import LaserService
from controller.status import JobState as MachineJob
from controller.status import LaserStatus
from embroform.errors import Cancelled, EmbroFormError
from embroform.progress import CancelToken, Progress
from jobs.devices import (
    DESIGN_SUFFIXES,
    EmbroideryAdapter,
    LaserAdapter,
    ThreadToken,
    placeholder_design,
)

from .backend import DeviceInfo

RX_BUFFER = 128
"""GRBL's receive buffer, bytes (for the fill shown)."""


def _log_line(text: str) -> str:
    return time.strftime("%H:%M:%S ") + text


class LaserMachine(LaserAdapter):
    """A laser for the step machine and the dashboard: ``jobs``' laser adapter with live state.

    Parameters
    ----------
    name : str
    service : LaserService
        The device service (its transport unopened or open).
    model : str
    stand_in_gcode : str, optional
        Mocks only: streamed when the step has no G-code file (a pipeline
        without the export stage) instead of refusing (:data:`jobs.devices.STAND_IN_GCODE`).
    poll_s : float
        How often :meth:`run` looks at the service's status.
    """

    def __init__(self, name: str, service: LaserService, *, model: str = "GRBL 1.1",
                 stand_in_gcode: str | None = None, poll_s: float = 0.02) -> None:
        super().__init__(service, name=name, model=model, poll_s=poll_s, stand_in_gcode=stand_in_gcode)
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
        """Stream the step's G-code after GRBL's check pass (see ``jobs.devices.LaserAdapter``)."""
        if self.uses_stand_in(files):
            self.log.append(_log_line("no G-code file from the pipeline: streaming the mock's stand-in job"))
        self.message = ""
        self.connected = True
        try:
            return super().run(step, files, settings, progress, cancel)
        except Cancelled:
            self.message = "Aborted. The laser is off."
            raise
        except EmbroFormError as exc:
            self.message = self.message or str(exc)
            raise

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


class EmbroideryMachine:
    """An embroidery machine for the step machine and the dashboard.

    Parameters
    ----------
    name : str
    service : controller.embroidery.EmbroideryService
    model : str
    placeholder_dir : Path, optional
        For mocks: when the step has no design file (a pipeline without the
        export stage), deliver ``jobs``' clearly named placeholder design from here.
    """

    kind = "embroidery"

    def __init__(self, name: str, service: Any, *, model: str = "", placeholder_dir: Path | None = None) -> None:
        self.name, self.service, self.model = name, service, model
        self.placeholder_dir = placeholder_dir
        self.adapter = EmbroideryAdapter(service, self._operator, name=name, model=model)
        self.log: collections.deque[str] = collections.deque(maxlen=200)
        self.job_id: int | None = None
        self.step: str | None = None
        self.connected = True
        self.message = ""
        self._running = threading.Event()
        self._go = threading.Event()
        self._abort = threading.Event()
        self._waiting: str | None = None

    def connect(self) -> None:
        """The volume must be reachable (it is checked again at delivery)."""

    def close(self) -> None:
        if self._running.is_set():
            self.abort()

    def _operator(self, stage: str, text: str) -> None:
        """Called by the adapter at each wait of the session: block until the operator continues."""
        self._waiting = text
        self.log.append(_log_line(f"{stage}: waiting for the operator: {text}"))
        try:
            while not self._go.wait(0.02):
                if self._abort.is_set():
                    raise Cancelled(f"aborted on {self.name} while it waited at '{stage}'")
        finally:
            self._waiting = None
            self._go.clear()
        self.log.append(_log_line(f"{stage}: confirmed by the operator"))

    def run(self, step: Any, files: list[Path], settings: dict[str, Any], progress: Progress,
            cancel: CancelToken) -> str:
        if not any(f.suffix.lower() in DESIGN_SUFFIXES and f.is_file() for f in files):
            if self.placeholder_dir is None:
                raise DeviceError(f"Step '{step}' has no embroidery design to deliver.",
                                  "Recompute the job with the export stage.")
            files = [placeholder_design(self.placeholder_dir)]
            self.log.append(_log_line("no design from the pipeline: delivering the mock's PLACEHOLDER design"))
        self._abort.clear()
        self._go.clear()
        self._running.set()
        self.message = ""
        try:
            message = self.adapter.run(step, files, settings, progress, ThreadToken(cancel))
        except Cancelled:
            self.message = "Aborted: the machine was stopped."
            raise
        except EmbroFormError as exc:
            self.message = str(exc)
            raise
        finally:
            self._running.clear()
        self.log.append(_log_line(message))
        return message

    def pause(self) -> None:
        raise DeviceError("The dashboard cannot pause the embroidery machine.",
                          "Use the machine's own start/stop key; abort (a) stops the job here.")

    resume = pause

    def abort(self) -> DeviceInfo:
        self._abort.set()
        self.service.abort("aborted by the operator from the dashboard")
        self.log.append(_log_line("abort: machine stopped"))
        end = time.monotonic() + 5.0
        while self._running.is_set() and time.monotonic() < end:
            time.sleep(0.01)
        return self.info()

    def continue_colour_stop(self) -> None:
        if self._waiting is None:
            raise DeviceError(f"{self.name} is not waiting for the operator.", "Nothing to continue.")
        self._go.set()

    def info(self) -> DeviceInfo:
        st = self.service.status
        running = self._running.is_set()
        state = st.stage if running or st.stage not in ("new", "done") else "idle"
        if running and state in ("new", "done"):
            state = "delivering"
        waiting = self._waiting if running else None
        if waiting and state == "colour_stop":
            waiting = waiting.rstrip(". ")
        message = self.message or (st.last_error or "")
        return DeviceInfo(self.name, "embroidery", self.connected, state,
                          progress=st.fraction if st.stitches_total else None,
                          eta_s=st.eta_s if running else None, job_id=self.job_id if running else None,
                          step=self.step if running else None, message=message, log=tuple(self.log)[-40:],
                          waiting_for=waiting)
