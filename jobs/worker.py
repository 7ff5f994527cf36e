"""Worker processes: claim a job, run the pipeline under a lease, record the outcome.

:func:`work` is one worker's loop; :func:`run_workers` starts N of them as
processes (``embroform worker -j N``). A worker:

1. flags expired machine steps (:func:`jobs.steps.recover`), then claims a job;
2. runs :func:`embroform.pipeline.run_pipeline` into the job's ``out/`` folder,
   with a heartbeat thread renewing the lease and a cancel token that stops
   the pipeline when the job was cancelled or the lease lost;
3. records each stage's files as content-addressed artifacts, then marks the job
   ``ready``, or ``failed`` with the stage, message and traceback.

The compute step is idempotent (same inputs, same files), so a job whose worker
died is simply run again by whoever reclaims it after the lease expired.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from embroform.errors import Cancelled, EmbroFormError
from embroform.params import MATERIALS, RECIPE_KEYS, Params, params_from_recipe
from embroform.progress import CancelToken

from . import queue
from .db import JobDB
from .errors import JobError, LeaseLost
from .instructions import material_of_row
from .queue import Lease
from .steps import recover

WATCH_S = 0.25
"""Seconds between the heartbeat's looks at whether the job is still this worker's."""

PROGRESS_S = 1.0
"""At most one progress write per this many seconds (the lease is renewed with it)."""

CLAIM_RETRIES = 5
"""Consecutive database errors a worker loop waits out before it gives up."""

Runner = Callable[..., Any]
"""A callable with the signature of :func:`embroform.pipeline.run_pipeline`."""


def worker_name(index: int = 0) -> str:
    """``worker-I@host:pid``."""
    return f"worker-{index}@{socket.gethostname()}:{os.getpid()}"


def job_params(db: JobDB, job: dict[str, Any]) -> Params:
    """The pipeline parameters of a job row, with the job's material as the shop edited it.

    The material row's laser settings (``materials edit``) are what the laser
    files, the PDF's settings note and the report carry.
    """
    row = db.material(job["material"])
    preset = row["preset"] if row["preset"] in MATERIALS else "felt"
    try:
        edited = material_of_row(row)
    except (TypeError, ValueError) as exc:
        raise JobError(
            f"The material '{row['key']}' in the job database has unreadable settings ({exc}).",
            "Edit the material again with power_pct, speed_mm_min, speed_pct, passes and frequency_hz.",
        ) from exc
    recipe = {k: v for k, v in job["params"].items() if k in RECIPE_KEYS}
    return params_from_recipe(recipe, hoop=job["hoop"], material=preset, material_settings=edited)


class _Heartbeat(threading.Thread):
    """Renews a lease every ``lease_s / 3`` on its own connection, and cancels the
    pipeline's token when the job was cancelled or the lease lost (looked at every
    :data:`WATCH_S`). The token itself never touches the database, so stages may
    poll it from any thread."""

    def __init__(self, db_path: Path, lease: Lease, lease_s: float, token: CancelToken,
                 shutdown: threading.Event | None = None) -> None:
        super().__init__(daemon=True, name=f"heartbeat-{lease.job_id}")
        self.db_path, self.lease, self.lease_s, self.token = db_path, lease, lease_s, token
        self.shutdown = shutdown
        self.stop = threading.Event()
        self.progress: tuple[str, float] | None = None

    def run(self) -> None:
        try:
            db = JobDB(self.db_path, actor=self.lease.owner)
        except JobError as exc:
            self.token.cancel(f"heartbeat could not open the database: {exc.message}")
            return
        renew_at = time.monotonic() + self.lease_s / 3.0
        progress_at = time.monotonic() + PROGRESS_S
        written: tuple[str, float] | None = None
        try:
            while not self.stop.wait(min(WATCH_S, self.lease_s / 3.0)):
                if self.shutdown is not None and self.shutdown.is_set():
                    self.token.cancel("worker shutting down")
                    return
                try:
                    if not queue.still_held(db, self.lease):
                        self.token.cancel("The job was cancelled or reclaimed.")
                        return
                    t = time.monotonic()
                    fresh = self.progress is not None and self.progress != written and t >= progress_at
                    if t >= renew_at or fresh:
                        sent = self.progress
                        self.lease = queue.renew(db, self.lease, lease_s=self.lease_s, progress=sent)
                        renew_at, progress_at, written = t + self.lease_s / 3.0, t + PROGRESS_S, sent
                except LeaseLost as exc:
                    self.token.cancel(exc.message)
                    return
                except JobError:
                    continue  # a locked moment; the next beat retries before the lease runs out
        finally:
            db.close()


def run_job(db: JobDB, lease: Lease, *, runner: Runner | None = None, lease_s: float = queue.DEFAULT_LEASE_S,
            shutdown: threading.Event | None = None) -> str:
    """Run the pipeline of a claimed job and record the outcome.

    Returns
    -------
    str
        What happened: ``ready``, ``failed``, ``cancelled``, ``released`` or ``lost``.
    """
    if runner is None:
        from embroform.pipeline import run_pipeline as runner
    job = db.job(lease.job_id)
    folder = db.data_dir / job["folder"]
    token = CancelToken()
    beat = _Heartbeat(db.path, lease, lease_s, token, shutdown)
    current = {"stage": None}

    def progress(stage: str, fraction: float, message: str = "") -> None:
        current["stage"] = stage
        beat.progress = (stage, fraction)
        if shutdown is not None and shutdown.is_set():
            token.cancel("worker shutting down")

    def stage_done(stage: str, files: list[Path]) -> None:
        queue.record_artifacts(db, lease, stage, files)

    beat.start()
    try:
        params = job_params(db, job)
        result = runner(db.data_dir / job["mesh_file"], folder / "out", params,
                        until=job["params"].get("until"), repair=bool(job["params"].get("repair")),
                        progress=progress, cancel=token, on_stage_done=stage_done)
        metrics = getattr(result, "metrics", {}) or {}
        files = [Path(f) for f in getattr(result, "files", ())]
        if files:
            queue.record_artifacts(db, lease, "metrics", [f for f in files if f.name == "metrics.json"])
        queue.complete(db, lease, metrics)
        return "ready"
    except LeaseLost:
        return "lost"
    except Cancelled as exc:
        if shutdown is not None and shutdown.is_set() and queue.still_held(db, lease):
            try:
                queue.release(db, lease, "worker stopped")
            except LeaseLost:
                return "lost"
            return "released"
        if queue.still_held(db, lease):  # cancelled by its own token for another reason
            return _fail(db, lease, current["stage"], exc)
        return "cancelled" if db.job(lease.job_id)["state"] == "cancelled" else "lost"
    except Exception as exc:  # noqa: BLE001 - any pipeline failure is recorded on the job
        return _fail(db, lease, current["stage"], exc)
    finally:
        beat.stop.set()
        beat.join(timeout=5)


def _fail(db: JobDB, lease: Lease, stage: str | None, exc: BaseException) -> str:
    message = exc.message if isinstance(exc, EmbroFormError) else f"{type(exc).__name__}: {exc}"
    if isinstance(exc, EmbroFormError) and exc.hint:
        message = f"{message} {exc.hint}"
    stage = getattr(exc, "stage", None) if stage is None else stage
    try:
        queue.fail(db, lease, stage, message, "".join(traceback.format_exception(exc)))
    except LeaseLost:
        return "lost"
    return "failed"


def work(data_dir: str | Path, *, index: int = 0, burst: bool = False, lease_s: float = queue.DEFAULT_LEASE_S,
         poll_s: float = 1.0, runner: Runner | None = None, shutdown: threading.Event | None = None,
         max_jobs: int | None = None, log: Callable[[str], None] | None = None,
         job_id: int | None = None) -> int:
    """One worker's loop: claim and run jobs until stopped (or, with ``burst``, until none is left).

    ``job_id`` restricts the worker to that one job (the simulator uses it).

    Returns
    -------
    int
        Number of jobs this worker ran.
    """
    shutdown = shutdown or threading.Event()
    owner = worker_name(index)
    db = JobDB.in_folder(data_dir, actor=owner)
    done = 0
    try:
        errors = 0
        while not shutdown.is_set() and (max_jobs is None or done < max_jobs):
            try:
                recover(db)
                lease = queue.claim(db, owner, lease_s=lease_s, job_id=job_id)
                errors = 0
            except JobError as exc:  # a long lock held by another process: wait it out a few times
                errors += 1
                if errors >= CLAIM_RETRIES:
                    raise
                if log:
                    log(f"{owner}: {exc.message} (retrying)")
                shutdown.wait(poll_s)
                continue
            if lease is None:
                if burst:
                    break
                shutdown.wait(poll_s)
                continue
            t0 = time.perf_counter()
            try:
                outcome = run_job(db, lease, runner=runner, lease_s=lease_s, shutdown=shutdown)
            except JobError as exc:
                # The outcome could not be written (say the database stayed locked): the job
                # keeps its expired lease and is reclaimed and recomputed, which is safe.
                outcome = f"not recorded ({exc.message})"
            done += 1
            if log:
                log(f"{owner}: job {lease.job_id} {outcome} in {time.perf_counter() - t0:.1f} s")
    finally:
        db.close()
    return done


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


def _block_stop_signals() -> None:
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)


def _unblock_stop_signals() -> None:
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)


def _child(data_dir: str, index: int, burst: bool, lease_s: float, poll_s: float, quiet: bool) -> None:
    shutdown = threading.Event()

    def stop(signum: int, frame: object) -> None:
        shutdown.set()

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    _unblock_stop_signals()  # a stop signal that came during start-up is delivered to stop() now
    work(data_dir, index=index, burst=burst, lease_s=lease_s, poll_s=poll_s, shutdown=shutdown,
         log=None if quiet else lambda m: print(m, flush=True))


def run_workers(data_dir: str | Path, n: int = 1, *, burst: bool = False, lease_s: float = queue.DEFAULT_LEASE_S,
                poll_s: float = 1.0, quiet: bool = False) -> int:
    """Run ``n`` worker processes until they exit (``burst``) or a signal stops them.

    On SIGINT or SIGTERM every worker finishes its current pipeline check,
    gives its job back to the queue, and exits.

    Returns
    -------
    int
        0 if every worker exited cleanly, else 1.
    """
    JobDB.in_folder(data_dir).close()  # create and migrate once, before the children race
    ctx = multiprocessing.get_context("fork" if hasattr(os, "fork") else "spawn")
    procs: list[Any] = []
    stopping = threading.Event()

    def forward(signum: int, frame: object) -> None:
        stopping.set()
        for p in procs:
            if p.is_alive() and p.pid:
                os.kill(p.pid, signal.SIGTERM)

    # Handlers first: a signal that arrives while the workers start still reaches all of them.
    old_int = signal.signal(signal.SIGINT, forward)
    old_term = signal.signal(signal.SIGTERM, forward)
    try:
        import embroform.pipeline  # noqa: F401 - import once so forked workers start warm

        for i in range(max(1, n)):
            if stopping.is_set():
                break
            p = ctx.Process(target=_child, args=(str(data_dir), i, burst, lease_s, poll_s, quiet),
                            name=f"embroform-worker-{i}")
            # The stop signals stay blocked across the fork: the child inherits the
            # mask and takes a pending signal once its own handlers are in place
            # (_child), so a signal that arrives while it starts is never lost.
            _block_stop_signals()
            try:
                p.start()
                procs.append(p)
            finally:
                _unblock_stop_signals()
        for p in procs:
            p.join()
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return 0 if all(p.exitcode == 0 for p in procs) else 1
