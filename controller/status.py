"""Small immutable status values the device services publish.

They are what the job queue stores and the dashboard draws; each is a
``NamedTuple`` so it can be passed between threads and compared freely.
"""

from __future__ import annotations

from enum import StrEnum
from typing import NamedTuple


class JobState(StrEnum):
    """Where a machine job is. The last four are final."""

    IDLE = "idle"
    CONNECTING = "connecting"
    HOMING = "homing"
    CHECKING = "checking"
    RUNNING = "running"
    PAUSED = "paused"
    ABORTING = "aborting"
    DONE = "done"
    FAILED = "failed"
    ABORTED = "aborted"
    INTERRUPTED = "interrupted"

    @property
    def final(self) -> bool:
        return self in (JobState.DONE, JobState.FAILED, JobState.ABORTED, JobState.INTERRUPTED)


class LaserStatus(NamedTuple):
    """A snapshot of a laser job and its machine."""

    job: JobState = JobState.IDLE
    """Where the job is."""
    machine: str = "unknown"
    """GRBL's state from the last status report (``Idle``, ``Run``, ``Hold:0``, ``Alarm``...)."""
    position: tuple[float, float, float] | None = None
    """Work position, mm (from ``WPos``, or ``MPos`` minus ``WCO``)."""
    planner_free: int | None = None
    """Free planner blocks reported by GRBL (``Bf``), if it reports them."""
    rx_free: int | None = None
    """Free receive-buffer bytes reported by GRBL (``Bf``)."""
    lines_acked: int = 0
    """Job lines GRBL acknowledged."""
    lines_total: int = 0
    bytes_acked: int = 0
    """Job bytes (newlines included) GRBL acknowledged."""
    bytes_total: int = 0
    fraction: float = 0.0
    """Progress 0..1 by estimated machine time (by bytes when the job has no timed moves)."""
    eta_s: float | None = None
    """Estimated seconds to the end of the job, machine time."""
    feed: float | None = None
    """Current feed, mm/min."""
    power: float | None = None
    """Current S value."""
    overrides: tuple[int, int, int] | None = None
    """Feed, rapid and power overrides, percent."""
    last_error: str | None = None
    """Message of the error that ended the job, or the last alarm."""
    alarm: int | None = None
    """Code of the last ``ALARM:N`` seen during this connection."""
    laser_off: bool | None = None
    """After a job that ended by a halt: whether GRBL confirmed the laser off (answered the
    soft reset). ``None`` when no halt ran."""


class EmbroideryStatus(NamedTuple):
    """A snapshot of an embroidery machine session."""

    stage: str = "new"
    """Session stage (see :class:`controller.embroidery.session.Stage`)."""
    design: str | None = None
    """File name on the machine's volume."""
    block: int = 0
    """Colour block being stitched (0-based)."""
    blocks: int = 0
    stitches_done: int = 0
    stitches_total: int = 0
    fraction: float = 0.0
    eta_s: float | None = None
    """Estimated stitching seconds left (from the stitch plan and the machine speed)."""
    waiting_for: str | None = None
    """What the operator must confirm next, in words; ``None`` while the machine works."""
    last_error: str | None = None
