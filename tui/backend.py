"""What the dashboard needs from the job system and the machines.

The app talks only to a :class:`Backend`: it reads snapshots (jobs, one job's
detail, devices, new events) and asks for changes (submit, cancel, start a
step on its machine, confirm, redo, pause, resume, abort). Every rule (which
transition is legal, when a laser may fire) lives behind this interface in
``jobs`` and ``controller``; a refusal comes back as an ``EmbroFormError``
whose message and hint the dashboard shows to the operator.

Calls may block (database locks, a machine stream that lasts minutes): the
app makes them only from worker threads, never on its event loop. An
implementation must be safe to call from several threads at once.

This module imports neither Textual nor the job system, so adapters and
fakes can be tested without a terminal.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

from .preview_data import Preview

ACTIVE_DEVICE_STATES = frozenset({"run", "hold", "jog", "home", "stitching", "paused", "colour_stop", "delivering",
                                  "delivered", "ready", "finished"})
"""Device states (lower case) in which a machine is busy with a job (or waits for the operator in one)."""


@dataclass(frozen=True)
class JobSummary:
    """One row of the queue.

    Attributes
    ----------
    id : int
    name : str
        The mesh's name.
    state : str
        A ``jobs.states.JobState`` value.
    material, hoop : str
        Material key and hoop name.
    priority : int
        Higher runs first.
    batch_id : str or None
    step : str
        The job's current step (``compute`` until ready).
    progress : float or None
        Fraction done of the current compute stage (0..1).
    progress_stage : str or None
    error : str or None
        Why the job failed or needs attention.
    """

    id: int
    name: str
    state: str
    material: str
    hoop: str
    priority: int = 0
    batch_id: str | None = None
    step: str = "compute"
    progress: float | None = None
    progress_stage: str | None = None
    error: str | None = None


@dataclass(frozen=True)
class StepInfo:
    """One step of a job.

    Attributes
    ----------
    name : str
        ``compute``, ``laser_cut``, ``stabiliser``, ``engrave``, ``embroider``, ``wash``.
    kind : str
        ``compute``, ``machine`` or ``manual``.
    state : str
        ``pending``, ``started``, ``done``, ``failed``, ``needs_attention``, ``cancelled``.
    attempts : int
    instructions : dict
        ``{"title", "summary", "checklist": [str], "settings": dict, "files": [str]}``.
    message : str
        Last note from the machine or the step machine (an error, "interrupted").
    device : str or None
        The machine the step ran on.
    """

    name: str
    kind: str
    state: str
    attempts: int = 0
    instructions: dict[str, Any] = field(default_factory=dict)
    message: str = ""
    device: str | None = None


@dataclass(frozen=True)
class FileInfo:
    """One output file of a job (``path`` relative to the data folder)."""

    path: str
    kind: str
    size: int
    stage: str


@dataclass(frozen=True)
class JobDetail:
    """Everything the job screen shows about one job.

    Attributes
    ----------
    job : JobSummary
    steps : tuple of StepInfo
        In order: compute first.
    files : tuple of FileInfo
    figures : dict
        The pipeline's ``metrics.json`` (empty before compute).
    folder : Path or None
        The job's output folder (stage results for the preview).
    """

    job: JobSummary
    steps: tuple[StepInfo, ...] = ()
    files: tuple[FileInfo, ...] = ()
    figures: dict[str, Any] = field(default_factory=dict)
    folder: Path | None = None

    def step(self, name: str) -> StepInfo | None:
        """The step called ``name``, or ``None``."""
        return next((s for s in self.steps if s.name == name), None)

    @property
    def current(self) -> StepInfo | None:
        """The step the operator is at: the job's ``step``, or the first one not done."""
        return self.step(self.job.step) or next((s for s in self.steps if s.state != "done"), None)


@dataclass(frozen=True)
class EventInfo:
    """One row of the job database's audit log."""

    id: int
    at: float
    kind: str
    job_id: int | None = None
    step: str | None = None
    from_state: str | None = None
    to_state: str | None = None
    actor: str = ""
    detail: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class DeviceInfo:
    """The live state of one machine.

    Attributes
    ----------
    name : str
    kind : str
        ``laser`` or ``embroidery``.
    connected : bool
    state : str
        The machine's own state: GRBL's ``Idle``, ``Run``, ``Hold``, ``Alarm``...;
        the embroidery machine's ``idle``, ``delivering``, ``stitching``,
        ``colour_stop``, ``finished``.
    position : (x, y, z) float or None
        GRBL work position in mm.
    buffer_fill : float or None
        Fraction of the controller's receive buffer in use (0..1).
    progress : float or None
        Fraction of the running job done (0..1).
    eta_s : float or None
        Seconds left in the running job.
    job_id : int or None
    step : str or None
    laser_off : bool or None
        ``True`` once the controller has confirmed the laser is off after an
        abort or a pause; ``None`` for machines without a laser.
    message : str
        What the machine last said that the operator must read (an alarm,
        a lost connection, "change the thread and the bobbin").
    log : tuple of str
        The newest lines of the device's own log, oldest first.
    waiting_for : str or None
        What the machine waits for the operator to do before it goes on (hoop
        and calibrate, start, change thread and bobbin at the colour stop,
        take the work out), in words; ``None`` while it works by itself.
    """

    name: str
    kind: str
    connected: bool
    state: str
    position: tuple[float, float, float] | None = None
    buffer_fill: float | None = None
    progress: float | None = None
    eta_s: float | None = None
    job_id: int | None = None
    step: str | None = None
    laser_off: bool | None = None
    message: str = ""
    log: tuple[str, ...] = ()
    waiting_for: str | None = None

    @property
    def busy(self) -> bool:
        """Whether the machine is running (or holding) a job."""
        return self.connected and self.state.lower().split(":")[0] in ACTIVE_DEVICE_STATES


class Backend(Protocol):
    """The job system and the machines, as the dashboard sees them."""

    data_dir: Path

    # ----------------------------------------------------------------- reading
    def jobs(self, state: str | None = None, batch_id: str | None = None) -> list[JobSummary]:
        """Jobs, by priority then id, optionally filtered."""

    def job(self, job_id: int) -> JobDetail:
        """One job with its steps, files and figures (``JobNotFound`` if none)."""

    def events(self, after_id: int = 0, limit: int = 500) -> list[EventInfo]:
        """Audit events with ``id > after_id``, oldest first, at most ``limit``."""

    def devices(self) -> list[DeviceInfo]:
        """Every machine's live state."""

    def materials(self) -> list[str]:
        """Material keys the job system accepts."""

    def hoops(self) -> list[str]:
        """Hoop names the job system accepts."""

    def preview(self, detail: JobDetail) -> Preview:
        """The job's furthest stage picture (``tui.preview_data.job_preview`` of its folder)."""

    # ---------------------------------------------------------------- changing
    def submit(self, paths: Sequence[Path], material: str, hoop: str, priority: int = 0,
               recipe: dict | None = None) -> list[int]:
        """Queue meshes (a folder is a batch) with a recipe of ``run`` options; returns the new job ids."""

    def cancel(self, job_id: int) -> None:
        """Cancel a job (its compute stops at the next check)."""

    def set_priority(self, job_id: int, priority: int) -> None:
        """Change a job's priority."""

    def run_step(self, job_id: int, step: str) -> None:
        """Carry out a machine step: record it started, then stream or deliver
        to its machine; returns when the machine has finished (blocks)."""

    def confirm_step(self, job_id: int, step: str, ticked: Sequence[int] = (), note: str = "") -> None:
        """The operator says the step is done (``ticked``: checklist items ticked)."""

    def redo_step(self, job_id: int, step: str) -> None:
        """Go back to ``step`` (or recompute with ``compute``) explicitly."""

    def pause(self, device: str) -> None:
        """Feed hold (laser off) or stop the stitching."""

    def resume(self, device: str) -> None:
        """Continue after a pause."""

    def abort(self, device: str) -> DeviceInfo:
        """Stop the job on ``device`` for good; returns the state after (``laser_off``)."""

    def continue_colour_stop(self, device: str) -> None:
        """The operator has done what ``device`` waits for (``DeviceInfo.waiting_for``):
        hooped and calibrated, started, changed thread and bobbin at the colour stop,
        or taken the finished work out."""

    # --------------------------------------------------------------- lifetime
    def start(self) -> None:
        """Begin work: recover interrupted steps, start compute workers, connect machines."""

    def close(self) -> None:
        """Stop workers and leave every machine safe (laser off)."""


def any_busy(devices: Sequence[DeviceInfo]) -> bool:
    """Whether any machine is running or holding a job."""
    return any(d.busy for d in devices)
