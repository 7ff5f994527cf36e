"""Running one machine step through a device adapter, at most once.

:func:`run_machine_step` is what the dashboard and ``embroform simulate`` call
to send a job's file to a machine. Order matters: the step is committed as
``started`` first; only then is anything sent. While the machine works, a
heartbeat renews the step's lease. Any fault, a lost link, an abort, or the
job being cancelled ends the step in ``needs_attention`` (or ``cancelled``),
never in a silent resend: a process that died leaves an expired lease that
:func:`jobs.steps.recover` turns into ``needs_attention``.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any, Protocol

from embroform.errors import Cancelled, EmbroFormError
from embroform.progress import CancelToken, Progress, no_progress

from . import blobs, steps
from .db import JobDB
from .errors import JobError, LeaseLost, TransitionError
from .states import DEVICE_KIND, StepName

DEFAULT_STEP_LEASE_S = 15.0
WATCH_S = 0.25
"""Seconds between the heartbeat's looks at whether the job was cancelled."""


class MachineAdapter(Protocol):
    """What the step machine needs of a machine; see :mod:`jobs.devices`.

    Attributes
    ----------
    name : str
        Unique device name (registered in the ``devices`` table).
    kind : str
        ``laser`` or ``embroidery``.
    model : str
    """

    name: str
    kind: str
    model: str

    def run(self, step: StepName, files: list[Path], settings: dict[str, Any],
            progress: Progress, cancel: CancelToken) -> str:
        """Send the step's job to the machine and wait until it reports the end.

        Returns a short message for the step record. Raises an
        ``EmbroFormError`` (such as controller's ``DeviceError``) on a fault
        and :class:`~embroform.errors.Cancelled` after aborting on ``cancel``.
        Must turn the laser off / stop the machine on every abort path.
        """
        ...


class _StepHeartbeat(threading.Thread):
    def __init__(self, db: JobDB, lease: steps.StepLease, lease_s: float, token: CancelToken) -> None:
        super().__init__(daemon=True, name=f"step-heartbeat-{lease.job_id}")
        self.parent, self.lease, self.lease_s, self.token = db, lease, lease_s, token
        self.stop = threading.Event()

    def run(self) -> None:
        # Its own connection: the machine's threads poll the token, never the database.
        db = self.parent.reopen(actor=self.lease.owner)
        renew_at = time.monotonic() + self.lease_s / 3.0
        try:
            while not self.stop.wait(min(WATCH_S, self.lease_s / 3.0)):
                try:
                    if db.job(self.lease.job_id)["state"] == "cancelled":
                        self.token.cancel("The job was cancelled.")
                        return
                    if time.monotonic() >= renew_at:
                        self.lease = steps.renew_step(db, self.lease, self.lease_s)
                        renew_at = time.monotonic() + self.lease_s / 3.0
                except LeaseLost as exc:
                    self.token.cancel(exc.message)
                    return
                except JobError:
                    continue
        finally:
            db.close()


def step_files(db: JobDB, job_id: int, step: StepName) -> list[Path]:
    """Absolute paths of the files the step's instructions name, each checked against its recorded
    hash (and fetched from a shared database when this host lacks it; :mod:`jobs.blobs`)."""
    instr = db.step(job_id, step)["instructions"] or {}
    return blobs.verified_files(db, job_id, list(instr.get("files", [])))


def run_machine_step(db: JobDB, job_id: int, step: StepName | str, adapter: MachineAdapter, *,
                     operator: str | None = None, lease_s: float = DEFAULT_STEP_LEASE_S,
                     progress: Progress = no_progress, files: list[Path] | None = None,
                     cancel: CancelToken | None = None) -> str:
    """Start a machine step, send it through ``adapter``, and record how it ended.

    files : list of Path, optional
        What to send; default: the files the step's instructions name.
    cancel : CancelToken, optional
        Cancelling it aborts the machine (a signal, the operator); the job being
        cancelled or the step's lease lost cancel it too.

    Returns
    -------
    str
        The step's final state: ``done``, ``needs_attention`` or ``cancelled``.

    Raises
    ------
    TransitionError
        If the step cannot start (not next, already started or needing attention).
    """
    step = StepName(str(step))
    want = DEVICE_KIND.get(step)
    if want is None:
        raise TransitionError(f"Step '{step}' is done by hand, not on a machine.",
                              f"Start it and confirm it: embroform step {job_id} start {step}.")
    if adapter.kind != want:
        raise TransitionError(f"Step '{step}' needs a {want} machine; '{adapter.name}' is a {adapter.kind}.")
    steps.recover(db)
    send = files if files is not None else step_files(db, job_id, step)  # checked before the step is recorded
    device_id = db.add_device(adapter.name, adapter.kind, model=adapter.model)
    lease = steps.start_step(db, job_id, step, operator=operator, device_id=device_id, lease_s=lease_s)
    # From here on the step is on disk as started: whatever happens, it is not sent again by itself.
    token = cancel or CancelToken()  # the heartbeat cancels it too: job cancelled, lease lost
    beat = _StepHeartbeat(db, lease, lease_s, token)
    beat.start()
    try:
        settings = db.step(job_id, step)["instructions"].get("settings", {})
        message = adapter.run(step, send, settings, progress, token)
    except Cancelled as exc:
        if db.job(job_id)["state"] == "cancelled":
            return "cancelled"
        return _attention(db, lease, f"Aborted on the machine: {exc.message}")
    except EmbroFormError as exc:
        return _attention(db, lease, f"The machine reported a fault: {exc}")
    except Exception as exc:  # noqa: BLE001 - any failure while sending leaves the step for the operator
        return _attention(db, lease, f"Sending the step failed ({type(exc).__name__}: {exc})")
    finally:
        beat.stop.set()
        beat.join(timeout=5)
    try:
        steps.finish_step(db, lease, message=message)
    except LeaseLost:
        return db.step(job_id, step)["state"]
    return "done"


def _attention(db: JobDB, lease: steps.StepLease, message: str) -> str:
    try:
        steps.attention(db, lease, message)
    except LeaseLost:
        pass
    return db.step(lease.job_id, lease.step)["state"]


def run_station_step(db: JobDB, job_id: int, step: StepName | str, adapter: MachineAdapter, station: str, *,
                     cancel: CancelToken | None = None, poll_s: float = 0.2, **kwargs: Any) -> str:
    """:func:`run_machine_step` on a station, through its queue when the database is on PostgreSQL.

    On PostgreSQL the step becomes a task of the station's queue, locked by
    the station (:mod:`jobs.engine`): while another process runs a step on the
    same station this one waits, and the task is never retried by the engine,
    whatever its end. On SQLite (one station) the step runs at once.

    Returns
    -------
    str
        As :func:`run_machine_step`; ``cancelled`` if ``cancel`` fired while waiting.
    """
    if not db.database:
        return run_machine_step(db, job_id, step, adapter, cancel=cancel, **kwargs)
    from .engine import BEAT_S, Engine, station_queue

    token = cancel or CancelToken()
    mine = {"job_id": int(job_id), "step": str(step), "station": station}
    with Engine(db) as engine:
        worker = engine.register_worker()
        try:
            engine.defer_step(job_id, str(step), station)
            task = None
            while task is None:
                if token.cancelled:
                    return "cancelled"
                engine.heartbeat(worker)
                task = engine.fetch([station_queue(station)], worker)
                if task is not None and dict(task.task_kwargs) != mine:
                    engine.retry(task)  # another terminal's step of this station: not ours to run
                    task = None
                if task is None:
                    time.sleep(poll_s)
            ok = False
            try:
                with engine.beating(worker, BEAT_S):
                    state = run_machine_step(db, job_id, step, adapter, cancel=token, **kwargs)
                ok = state == "done"
            finally:
                engine.finish(task, ok=ok)  # never retried: a machine step is sent at most once
            return state
        finally:
            engine.unregister_worker(worker)
