"""The laser device service: one object per laser, jobs in a background thread.

:class:`LaserService` is what the job queue and the dashboard use. It connects
(through a transport it is given), checks that the machine is safe for a laser
job, optionally homes it and runs a ``$C`` check pass, then streams the job in
a background thread. Its state is one immutable :class:`~controller.status.LaserStatus`
value, replaced on every change and handed to the ``on_status`` callback.
``pause``, ``resume``, ``abort`` and the overrides may be called from any
thread at any time. Whether a job runs is kept by the service itself (an
event the job thread sets when it ends), not read from ``Thread.is_alive``:
on Python 3.11 a Ctrl-C that interrupts ``Thread.join`` marks the thread dead
while it still runs (CPython gh-90882), and an abort that trusted it would
send nothing.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from embroform.progress import NEVER, CancelToken

from .errors import DeviceError, LaserNotReady
from .grbl.codes import Realtime
from .grbl.driver import GrblDriver, MachineInfo, Outcome, StreamMode, StreamProgress, StreamResult
from .grbl.program import Program, load, prepare
from .grbl.protocol import StatusReport
from .status import JobState, LaserStatus
from .transports import ByteTransport

_OUTCOME_STATE = {
    Outcome.DONE: JobState.DONE,
    Outcome.FAILED: JobState.FAILED,
    Outcome.ABORTED: JobState.ABORTED,
    Outcome.INTERRUPTED: JobState.INTERRUPTED,
}


class LaserService:
    """A GRBL laser and the job running on it.

    Parameters
    ----------
    transport : ByteTransport
        The link to the laser (unopened). A :class:`SerialTransport` for a real
        machine, or a simulator's transport.
    on_status : callable, optional
        Called with each new :class:`LaserStatus`, from the job's thread. The
        dashboard posts it as a message; keep it quick.
    mode : StreamMode
        Streaming mode for jobs.
    driver_options : dict, optional
        Keyword arguments for :class:`GrblDriver` (timeouts, poll interval).
    """

    def __init__(
        self,
        transport: ByteTransport,
        *,
        on_status: Callable[[LaserStatus], None] | None = None,
        mode: StreamMode = StreamMode.CHARACTER_COUNTING,
        driver_options: dict | None = None,
    ) -> None:
        self.driver = GrblDriver(transport, **(driver_options or {}))
        self.mode = mode
        self.on_status = on_status
        self._lock = threading.Lock()
        self._status = LaserStatus()
        self._thread: threading.Thread | None = None
        self._result: StreamResult | None = None
        self._paused = False
        self._connected = False
        self._stop = threading.Event()
        self._done = threading.Event()
        self._done.set()

    # ---------------------------------------------------------------- status
    @property
    def status(self) -> LaserStatus:
        """The latest status snapshot (immutable)."""
        with self._lock:
            return self._status

    @property
    def result(self) -> StreamResult | None:
        """How the last job ended (``None`` while it runs)."""
        with self._lock:
            return self._result

    @property
    def info(self) -> MachineInfo | None:
        return self.driver.info

    def _set(self, **changes) -> None:
        with self._lock:
            self._status = self._status._replace(**changes)
            status = self._status
        if self.on_status is not None:
            self.on_status(status)

    def _report_fields(self, report: StatusReport) -> dict:
        """The status fields a GRBL status report sets."""
        return dict(
            machine=report.state + (f":{report.substate}" if report.substate is not None else ""),
            position=self.driver.work_position(), planner_free=report.planner_free,
            rx_free=report.rx_free, feed=report.feed, power=report.spindle, overrides=report.overrides,
        )

    def _on_progress(self, p: StreamProgress) -> None:
        report = p.report
        changes = dict(
            lines_acked=p.lines_acked, lines_total=p.lines_total, bytes_acked=p.bytes_acked,
            bytes_total=p.bytes_total, fraction=p.fraction, eta_s=p.eta_s,
        )
        if report is not None:
            changes.update(self._report_fields(report))
            if report.state == "Hold" and self.status.job is JobState.RUNNING:
                changes["job"] = JobState.PAUSED
            elif report.state == "Run" and self.status.job is JobState.PAUSED and not self._paused:
                changes["job"] = JobState.RUNNING
        self._set(**changes)

    # ------------------------------------------------------------ connection
    def connect(self) -> MachineInfo:
        """Connect now (jobs connect by themselves when needed)."""
        if not self._connected:
            self._set(job=JobState.CONNECTING)
            try:
                info = self.driver.connect()
            except DeviceError as exc:
                self._set(job=JobState.FAILED, last_error=str(exc))
                raise
            self._connected = True
            self._set(job=JobState.IDLE, machine=info.state)
        assert self.driver.info is not None
        return self.driver.info

    def close(self) -> None:
        """Abort any job, then close the link."""
        if self.running:
            self.abort()
            self.wait(timeout=10.0)
        self.driver.close()
        self._connected = False

    def __enter__(self) -> LaserService:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def unlock(self) -> None:
        """Clear an alarm (``$X``): only on the operator's request."""
        self.connect()
        self.driver.unlock()

    def home(self) -> None:
        """Run the homing cycle (``$H``)."""
        self.connect()
        self.driver.home()

    def refresh(self) -> LaserStatus:
        """Query the machine once and return the updated status."""
        self.connect()
        self._set(**self._report_fields(self.driver.query_status()))
        return self.status

    # ----------------------------------------------------------------- jobs
    @property
    def running(self) -> bool:
        """Whether a job is under way (until its thread has published the final status)."""
        return not self._done.is_set()

    def start(
        self,
        job: Program | str | Path,
        *,
        check: bool = False,
        home: bool = False,
        cancel: CancelToken = NEVER,
    ) -> None:
        """Run a laser job in the background.

        Parameters
        ----------
        job : Program, str or Path
            A prepared program, or the path of a G-code file.
        check : bool
            Run the job through GRBL's check mode (``$C``) first; a line GRBL
            rejects stops the job before anything moves.
        home : bool
            Home (``$H``) before the job.
        cancel : CancelToken
            Cancelling it aborts the job.

        Raises
        ------
        DeviceError
            A job is already running.
        """
        self._start(lambda: self._run_job(job, check, home, cancel))

    def frame(self, job: Program | str | Path, *, feed: float = 3000.0, cancel: CancelToken = NEVER) -> None:
        """Trace the job's bounding rectangle with the laser off, in the background."""
        self._start(lambda: self._run_frame(job, feed, cancel))

    def _start(self, target: Callable[[], None]) -> None:
        if self.running:
            raise DeviceError("A job is already running on this laser.", "Wait for it or abort it first.")
        self._stop.clear()
        self.driver.clear_abort()
        self._paused = False
        with self._lock:
            self._result = None
            self._status = LaserStatus(job=JobState.CONNECTING, machine=self._status.machine)
        self._done.clear()
        self._thread = threading.Thread(target=self._guard(target), name="laser-job", daemon=True)
        self._thread.start()

    def _guard(self, target: Callable[[], None]) -> Callable[[], None]:
        def run() -> None:
            try:
                target()
            except DeviceError as exc:
                halt = self.driver.halt() if self._stop.is_set() else None  # an abort still halts
                self._end(StreamResult(Outcome.FAILED, 0, 0, 0, 0.0, 0, error=exc, halt=halt,
                                       alarm=halt.alarm if halt is not None else None))
            finally:
                self._done.set()
        return run

    def _load(self, job: Program | str | Path, info: MachineInfo) -> Program:
        if isinstance(job, Program):
            return job
        return load(job, rapid=info.rapid)

    def _run_job(self, job, check: bool, home: bool, cancel: CancelToken) -> None:
        info = self.connect()
        program = self._load(job, info)
        self._set(job=JobState.CONNECTING, lines_total=len(program.lines), bytes_total=program.total_bytes,
                  eta_s=program.est_seconds)
        if self._aborted_early(program, cancel):
            return
        if home:
            self._set(job=JobState.HOMING)
            self.driver.home()
            if self._aborted_early(program, cancel):
                return
        self.driver.check_ready(program)
        if check:
            self._set(job=JobState.CHECKING)
            result = self.driver.check_pass(program, mode=self.mode, cancel=cancel)
            if result.outcome is not Outcome.DONE:
                self._end(result)
                return
        if self._aborted_early(program, cancel):
            return
        self._set(job=JobState.RUNNING)
        result = self.driver.stream(program, mode=self.mode, on_progress=self._on_progress, cancel=cancel)
        self._end(result)

    def _aborted_early(self, program: Program, cancel: CancelToken) -> bool:
        """An abort between phases: none of the job was sent, but a feed hold (or homing) may be
        under way, so the machine is halted and its answer awaited as on every abort."""
        if not (self._stop.is_set() or cancel.cancelled):
            return False
        halt = self.driver.halt()
        outcome = Outcome.ABORTED if halt.laser_off else Outcome.INTERRUPTED
        self._end(StreamResult(outcome, 0, 0, len(program.lines), 0.0, 0, error=halt.error, alarm=halt.alarm,
                               halt=halt))
        return True

    def _run_frame(self, job, feed: float, cancel: CancelToken) -> None:
        info = self.connect()
        program = self._load(job, info)
        if program.bounds is None:
            raise LaserNotReady(f"{program.name} has no cutting moves to frame.", "Check the file.")
        state = self.driver.query_status().state
        if state not in ("Idle",):
            raise LaserNotReady(f"The laser is not idle ({state}); cannot frame.", "Unlock or home it first.")
        self._set(job=JobState.RUNNING)
        result = self.driver.frame(program.bounds, feed=feed, on_progress=self._on_progress, cancel=cancel)
        self._end(result)

    def _end(self, result: StreamResult) -> None:
        message = str(result.error) if result.error else None
        if result.alarm is not None and message is None:
            message = f"ALARM:{result.alarm} after the reset (expected; position must be re-established)"
        with self._lock:
            self._result = result
        if result.halt is not None and not result.halt.laser_off:
            message = f"{result.halt.describe()} {message or ''}".strip()
        changes = dict(job=_OUTCOME_STATE[result.outcome], last_error=message, alarm=result.alarm,
                       laser_off=None if result.halt is None else result.halt.laser_off)
        if result.halt is not None and result.halt.state is not None:
            changes["machine"] = result.halt.state
        if result.lines_total:
            changes.update(lines_acked=result.lines_acked, bytes_acked=result.bytes_acked)
        if result.outcome is Outcome.DONE:
            changes.update(fraction=1.0, eta_s=0.0)
        else:
            changes.update(eta_s=None)
        if result.outcome is Outcome.INTERRUPTED:
            self._connected = False
        self._set(**changes)

    def wait(self, timeout: float | None = None) -> LaserStatus:
        """Wait for the job to end (at most ``timeout`` seconds); returns the status then."""
        self._done.wait(timeout)
        return self.status

    # -------------------------------------------------------------- control
    def pause(self) -> None:
        """Feed hold: motion decelerates to a stop; in laser mode the laser is off while held.

        Does nothing when no job is running (a held idle machine would refuse the next job).
        """
        if not self.running:
            return
        self._paused = True
        self.driver.feed_hold()
        if self.status.job is JobState.RUNNING:
            self._set(job=JobState.PAUSED)

    def resume(self) -> None:
        """Resume after :meth:`pause` (a ``~`` is harmless when nothing is held)."""
        self._paused = False
        self.driver.resume()
        if self.status.job is JobState.PAUSED:
            self._set(job=JobState.RUNNING)

    def abort(self) -> None:
        """Stop the job, from any thread; returns at once.

        The feed hold is written now; the job's thread then waits for the hold,
        sends the soft reset and waits for GRBL's answer (:meth:`GrblDriver.halt`),
        and only then ends the job: :meth:`wait` for it, and read
        ``status.laser_off`` (``result.halt``) for whether GRBL confirmed the laser
        off. A second call during the halt writes the reset at once.
        """
        again = self._stop.is_set()
        self._stop.set()
        if self.running:
            self._set(job=JobState.ABORTING)
            self.driver.request_abort(reset_now=again)

    def override(self, byte: Realtime) -> None:
        """Send a feed, rapid or power override byte (see :data:`controller.grbl.driver.OVERRIDES`)."""
        self.driver.override(byte)


def prepare_text(text: str, name: str = "<text>") -> Program:
    """Prepare G-code text as a job (convenience for callers that build G-code in memory)."""
    return prepare(text, name=name)
