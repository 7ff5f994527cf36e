"""Worker processes: claim a job, supervise its computation under a lease, record the outcome.

:func:`work` is one worker's loop; :func:`run_workers` starts N of them as
processes (``embroform worker -j N``). A worker:

1. flags expired machine steps (:func:`jobs.steps.recover`), then claims a job;
2. runs :func:`embroform.pipeline.run_pipeline` in a compute process of its
   own (:mod:`jobs.compute`) that writes into the claim's attempt folder; the
   worker relays its progress, publishes each stage's files into ``out/`` and
   records them as content-addressed artifacts, while a heartbeat thread
   renews the lease as long as the computation makes progress;
3. marks the job ``ready``, or ``failed`` with the stage, message and
   traceback; a computation that stalled (the watchdog) or whose process
   died is given back to the queue, and fails the job after
   :data:`jobs.queue.GIVE_BACK_LIMIT` such attempts.

The compute step is idempotent (same inputs, same files), so a job whose worker
died is simply run again by whoever reclaims it after the lease expired.

Stopping is bounded: the first SIGTERM or SIGINT makes a worker kill its
compute process group and give its job back; a second one (more than
:data:`REPEAT_S` later: one stop sent to a whole process group reaches a
process more than once) ends it at once. :func:`run_workers` forwards each
stop to its workers and SIGKILLs those still alive :data:`STOP_BOUND_S` later.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import os
import shutil
import signal
import socket
import threading
import time
import traceback
from collections.abc import Callable
from multiprocessing.connection import wait
from pathlib import Path
from typing import Any

from embroform.params import MATERIALS, RECIPE_KEYS, Params, params_from_recipe
from embroform.procpool import describe_exit
from embroform.progress import CancelToken

from . import blobs, compute, queue
from .compute import (
    CRASHED,
    DIED,
    DONE,
    FACES,
    FAILED,
    FINAL,
    PROGRESS,
    STAGE,
    Compute,
    StallBound,
    Watch,
    describe,
)
from .db import JobDB
from .errors import DatabaseError, JobError, LeaseLost
from .files import attempt_folder
from .instructions import material_of_row
from .queue import Lease
from .steps import recover

WATCH_S = 0.25
"""Seconds between the heartbeat's looks at whether the job is still this worker's."""

PROGRESS_S = 1.0
"""At most one progress write per this many seconds (the lease is renewed with it)."""

CLAIM_RETRIES = 5
"""Consecutive database errors a worker loop waits out before it gives up."""

STOP_BOUND_S = 9.0
"""Seconds :func:`run_workers` gives its workers after the first stop signal before it SIGKILLs them."""

REPEAT_S = 0.5
"""A stop signal this soon after the previous one is the same stop (a group's signal, forwarded)."""

DEFAULT_STALL = StallBound()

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
    """Renews a lease every ``lease_s / 3`` on its own connection while the computation
    makes progress (:meth:`jobs.compute.Watch.stalled` is ``None``), writes that progress
    about once per :data:`PROGRESS_S`, and cancels ``token`` when the job was cancelled
    or the lease lost (looked at every :data:`WATCH_S`)."""

    def __init__(self, db: JobDB, lease: Lease, lease_s: float, token: CancelToken, watch: Watch) -> None:
        super().__init__(daemon=True, name=f"heartbeat-{lease.job_id}")
        self.parent, self.lease, self.lease_s, self.token, self.watch = db, lease, lease_s, token, watch
        self.stop = threading.Event()

    def run(self) -> None:
        try:
            db = self.parent.reopen(actor=self.lease.owner)
        except JobError as exc:
            self.token.cancel(f"heartbeat could not open the database: {exc.message}")
            return
        renew_at = time.monotonic() + self.lease_s / 3.0
        progress_at = time.monotonic() + PROGRESS_S
        written: tuple[str, float] | None = None
        try:
            while not self.stop.wait(min(WATCH_S, self.lease_s / 3.0)):
                try:
                    if not queue.still_held(db, self.lease):
                        self.token.cancel("The job was cancelled or reclaimed.")
                        return
                    if self.watch.stalled() is not None:
                        continue  # no renewal: the worker gives the job back, or the lease runs out
                    t = time.monotonic()
                    last = self.watch.last
                    sent = (last[0], last[1]) if last else None
                    fresh = sent is not None and sent != written and t >= progress_at
                    if t >= renew_at or fresh:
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
            shutdown: threading.Event | None = None, stall: StallBound = DEFAULT_STALL,
            give_back_limit: int = queue.GIVE_BACK_LIMIT) -> str:
    """Run the pipeline of a claimed job in a compute process and record the outcome.

    The compute process writes into the claim's attempt folder; this process
    holds the lease, publishes each stage's files into ``out/``, enforces the
    watchdog (``stall``) and kills the compute process group when the job is
    cancelled, the lease lost, the worker stopped, or progress stalled.

    Returns
    -------
    str
        What happened: ``ready``, ``failed``, ``cancelled``, ``released``,
        ``given_back`` (stalled or crashed; queued again) or ``lost``.
    """
    if runner is None:
        from embroform.pipeline import run_pipeline as runner
    job = db.job(lease.job_id)
    folder = db.data_dir / job["folder"]
    publish = (attempt_folder(folder, lease.token), folder / "out")
    watch = Watch(stall)
    token = CancelToken()
    beat = _Heartbeat(db, lease, lease_s, token, watch)
    compute = None
    try:
        params = job_params(db, job)
        blobs.local_copy(db, job["mesh_file"], job["mesh_sha256"])  # from the database on another host
        compute = Compute(runner, db.data_dir / job["mesh_file"], publish[0], params,
                          {"until": job["params"].get("until"), "repair": bool(job["params"].get("repair"))})
        beat.start()
        end = _supervise(db, lease, compute, watch, token, shutdown, publish)
        compute.kill()
        if shutdown is not None and shutdown.is_set() and end[0] not in (DONE, FAILED):
            end = ("stopped", "worker stopped")  # a compute that died with its worker's stop is no crash
        return _record_end(db, lease, end, watch, publish, give_back_limit)
    except LeaseLost:
        return "lost"
    except DatabaseError:
        raise
    except JobError as exc:  # the job's own data cannot be used (say, an unreadable material)
        return _fail(db, lease, watch.stage, describe(exc), traceback.format_exc())
    finally:
        if compute is not None:
            compute.kill()
        beat.stop.set()
        if beat.is_alive():
            beat.join(timeout=5)
        shutil.rmtree(publish[0], ignore_errors=True)
        try:
            publish[0].parent.rmdir()  # attempts/, once no attempt is left in it
        except OSError:
            pass


def _supervise(db: JobDB, lease: Lease, compute: Compute, watch: Watch, token: CancelToken,
               shutdown: threading.Event | None, publish: tuple[Path, Path]) -> tuple:
    """Relay the compute process's messages until it ends or must be stopped; returns the last word.

    Besides the compute's own final messages (``done``, ``failed``, ``crashed``,
    ``died``), ends with ``("stopped", reason)`` (worker shutting down),
    ``("cancelled", reason)`` (the token) or ``("stalled", reason)``.
    """
    while True:
        for message in compute.receive(WATCH_S):
            kind = message[0]
            if kind == FACES:
                watch.faces = int(message[1])
            elif kind == PROGRESS:
                watch.update(*message[1:])
            elif kind == STAGE:
                queue.record_artifacts(db, lease, message[1], [Path(f) for f in message[2]], publish=publish)
            elif kind in FINAL:
                return message
        if shutdown is not None and shutdown.is_set():
            return ("stopped", "worker stopped")
        if token.cancelled:
            return ("cancelled", token.reason)
        reason = watch.stalled()
        if reason is not None:
            return ("stalled", reason)


def _record_end(db: JobDB, lease: Lease, end: tuple, watch: Watch, publish: tuple[Path, Path],
                give_back_limit: int) -> str:
    """Record the outcome of a supervised computation (the compute process is dead by now)."""
    kind = end[0]
    if kind == DONE:
        metrics, files = end[1], [Path(f) for f in end[2]]
        queue.record_artifacts(db, lease, "metrics", [f for f in files if f.name == "metrics.json"], publish=publish)
        queue.complete(db, lease, metrics)
        return "ready"
    if kind == FAILED:
        queue.record_artifacts(db, lease, "metrics", [publish[0] / "metrics.json"], publish=publish)
        return _fail(db, lease, end[1], end[2], end[3])
    if kind == "stopped":
        queue.release(db, lease, end[1])
        return "released"
    if kind == "cancelled":
        if queue.still_held(db, lease):  # cancelled by its own token for another reason
            return _fail(db, lease, watch.stage, end[1], "")
        return "cancelled" if db.job(lease.job_id)["state"] == "cancelled" else "lost"
    if kind == DIED:
        reason, text = f"The compute process ended with {describe_exit(end[1])} before it finished.", ""
    elif kind == CRASHED:
        reason, text = end[2], end[3]
    else:
        reason, text = end[1], ""
    return queue.give_back(db, lease, watch.stage, reason, text, limit=give_back_limit)


def _fail(db: JobDB, lease: Lease, stage: str | None, message: str, traceback_text: str) -> str:
    try:
        queue.fail(db, lease, stage, message, traceback_text)
    except LeaseLost:
        return "lost"
    return "failed"


def work(data_dir: str | Path, *, index: int = 0, burst: bool = False, lease_s: float = queue.DEFAULT_LEASE_S,
         poll_s: float = 1.0, runner: Runner | None = None, shutdown: threading.Event | None = None,
         max_jobs: int | None = None, log: Callable[[str], None] | None = None,
         job_id: int | None = None, stall: StallBound = DEFAULT_STALL,
         give_back_limit: int = queue.GIVE_BACK_LIMIT, database: str | None = None) -> int:
    """One worker's loop: claim and run jobs until stopped (or, with ``burst``, until none is left).

    ``job_id`` restricts the worker to that one job (the simulator uses it);
    ``stall`` and ``give_back_limit`` are the watchdog's (see :func:`run_job`);
    ``database`` is a PostgreSQL URL (default: the data folder's SQLite file).

    Returns
    -------
    int
        Number of jobs this worker ran.
    """
    shutdown = shutdown or threading.Event()
    owner = worker_name(index)
    db = JobDB.in_folder(data_dir, actor=owner, database=database)
    run = functools.partial(run_job, runner=runner, lease_s=lease_s, shutdown=shutdown, stall=stall,
                            give_back_limit=give_back_limit)
    if database and job_id is None:
        try:
            return _work_on_engine(db, owner, run, burst=burst, lease_s=lease_s, poll_s=poll_s, shutdown=shutdown,
                                   max_jobs=max_jobs, log=log)
        finally:
            db.close()
    done = 0
    try:
        errors = _ClaimErrors(owner, log, shutdown, poll_s)
        while not shutdown.is_set() and (max_jobs is None or done < max_jobs):
            try:
                recover(db)
                lease = queue.claim(db, owner, lease_s=lease_s, job_id=job_id)
                errors.count = 0
            except JobError as exc:  # a long lock held by another process: wait it out a few times
                errors.wait_out(exc)
                continue
            if lease is None:
                if burst:
                    break
                shutdown.wait(poll_s)
                continue
            _run_logged(db, lease, run, log)
            done += 1
    finally:
        db.close()
    return done


class _ClaimErrors:
    """Consecutive errors of a worker loop's claim: each is waited out, the ``CLAIM_RETRIES``-th raised."""

    def __init__(self, owner: str, log: Callable[[str], None] | None, shutdown: threading.Event, poll_s: float) -> None:
        self.owner, self.log, self.shutdown, self.poll_s = owner, log, shutdown, poll_s
        self.count = 0

    def wait_out(self, exc: JobError) -> None:
        self.count += 1
        if self.count >= CLAIM_RETRIES:
            raise exc
        if self.log:
            self.log(f"{self.owner}: {exc.message} (retrying)")
        self.shutdown.wait(self.poll_s)


def _run_logged(db: JobDB, lease: Lease, run: Callable[..., str], log: Callable[[str], None] | None) -> str:
    t0 = time.perf_counter()
    try:
        outcome = run(db, lease)
    except JobError as exc:
        # The outcome could not be written (say the database stayed locked): the job
        # keeps its expired lease and is reclaimed and recomputed, which is safe.
        outcome = f"not recorded ({exc.message})"
    if log:
        log(f"{lease.owner}: job {lease.job_id} {outcome} in {time.perf_counter() - t0:.1f} s")
    return outcome


def _work_on_engine(db: JobDB, owner: str, run: Callable[..., str], *, burst: bool, lease_s: float, poll_s: float,
                    shutdown: threading.Event, max_jobs: int | None, log: Callable[[str], None] | None) -> int:
    """:func:`work` on PostgreSQL: fetch compute tasks from procrastinate, claim their jobs, run them.

    Between tasks the worker flags expired machine steps, reaps the tasks of
    workers silent for a lease (:meth:`jobs.engine.Engine.reap`), and feeds
    the queue from the job table (:meth:`jobs.engine.Engine.sweep`).
    """
    from .engine import BEAT_S, Engine

    engine = Engine(db)
    worker = engine.register_worker()
    done = 0
    try:
        with engine.beating(worker, min(lease_s / 3.0, BEAT_S)):
            done = _engine_loop(db, engine, worker, owner, run, burst=burst, lease_s=lease_s, poll_s=poll_s,
                                shutdown=shutdown, max_jobs=max_jobs, log=log)
    finally:
        with contextlib.suppress(JobError):  # else the reaper prunes the silent worker's row
            engine.unregister_worker(worker)
        engine.close()
    return done


def _engine_loop(db: JobDB, engine: Any, worker: int, owner: str, run: Callable[..., str], *, burst: bool,
                 lease_s: float, poll_s: float, shutdown: threading.Event, max_jobs: int | None,
                 log: Callable[[str], None] | None) -> int:
    from .engine import COMPUTE_QUEUE

    done = 0
    errors = _ClaimErrors(owner, log, shutdown, poll_s)
    while not shutdown.is_set() and (max_jobs is None or done < max_jobs):
        try:
            recover(db)
            engine.reap(lease_s)
            task = engine.fetch([COMPUTE_QUEUE], worker)
            errors.count = 0
        except JobError as exc:  # the server away for a moment: wait it out a few times
            errors.wait_out(exc)
            continue
        if task is None:
            if engine.sweep():
                continue
            # A task another worker deferred in the same moment is not seen yet: burst ends
            # only when no job is left queued.
            if burst and not db.counts().get("queued"):
                break
            shutdown.wait(poll_s)
            continue
        lease = queue.claim(db, owner, lease_s=lease_s, job_id=int(task.task_kwargs["job_id"]))
        if lease is None:
            _settle(engine, db, task)
            continue
        outcome = _run_logged(db, lease, run, log)
        if outcome in ("given_back", "released"):
            engine.retry(task)  # the job table counts the give-backs and fails the job at its limit
        else:
            engine.finish(task, ok=outcome == "ready")
        done += 1
    return done


def _settle(engine: Any, db: JobDB, task: Any) -> None:
    """A compute task whose job could not be claimed: wait for a live lease to run out, else end it."""
    job = db.job(int(task.task_kwargs["job_id"]))
    if job["state"] == "computing" and job["lease_expires"] is not None:
        engine.retry(task, at=job["lease_expires"])  # another worker's lease still runs
    else:
        engine.finish(task, ok=True)  # computed, cancelled or failed meanwhile: nothing to do


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}


class _Stops:
    """Counts stop signals; one that comes within :data:`REPEAT_S` of the previous is the same stop."""

    def __init__(self) -> None:
        self.count = 0
        self.last = -float("inf")

    def note(self) -> bool:
        """Record a signal; whether it is a new stop."""
        t = time.monotonic()
        new = t - self.last > REPEAT_S
        self.last = t
        self.count += new
        return new


def _child(data_dir: str, index: int, burst: bool, lease_s: float, poll_s: float, quiet: bool,
           database: str | None) -> None:
    shutdown = threading.Event()
    stops = _Stops()

    def stop(signum: int, frame: object) -> None:
        if not stops.note():
            return
        if stops.count == 1:
            shutdown.set()  # the loop kills the compute process group and gives the job back
            return
        compute.kill_all()
        os._exit(128 + signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)  # a signal that came during start-up is taken now
    work(data_dir, index=index, burst=burst, lease_s=lease_s, poll_s=poll_s, shutdown=shutdown,
         log=None if quiet else lambda m: print(m, flush=True), database=database)


def run_workers(data_dir: str | Path, n: int = 1, *, burst: bool = False, lease_s: float = queue.DEFAULT_LEASE_S,
                poll_s: float = 1.0, quiet: bool = False, database: str | None = None) -> int:
    """Run ``n`` worker processes until they exit (``burst``) or a signal stops them.

    On SIGINT or SIGTERM every worker stops its computation, gives its job
    back to the queue, and exits; a worker still alive :data:`STOP_BOUND_S`
    later is killed. A second signal ends the workers at once.

    Returns
    -------
    int
        0 if every worker exited cleanly, else 1.
    """
    JobDB.in_folder(data_dir, database=database).close()  # create and migrate once, before the children race
    ctx = multiprocessing.get_context("fork" if hasattr(os, "fork") else "spawn")
    procs: list[Any] = []
    stops = _Stops()
    deadline = [float("inf")]

    def forward(signum: int, frame: object) -> None:
        if not stops.note():
            return
        deadline[0] = time.monotonic() + (STOP_BOUND_S if stops.count == 1 else 1.0)
        for p in procs:
            if p.is_alive() and p.pid:
                os.kill(p.pid, signal.SIGTERM)

    # Handlers first: a signal that arrives while the workers start still reaches all of them.
    old_int = signal.signal(signal.SIGINT, forward)
    old_term = signal.signal(signal.SIGTERM, forward)
    try:
        import embroform.pipeline  # noqa: F401 - import once so forked workers start warm

        for i in range(max(1, n)):
            if stops.count:
                break
            p = ctx.Process(target=_child, args=(str(data_dir), i, burst, lease_s, poll_s, quiet, database),
                            name=f"embroform-worker-{i}")
            # The stop signals stay blocked across the fork: the child inherits the
            # mask and takes a pending signal once its own handlers are in place
            # (_child), so a signal that arrives while it starts is never lost.
            old_mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
            try:
                p.start()
                procs.append(p)
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, old_mask)
        _join_bounded(procs, deadline)
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
    return 0 if all(p.exitcode == 0 for p in procs) else 1


def _join_bounded(procs: list[Any], deadline: list[float]) -> None:
    """Wait for the workers; SIGKILL those alive after ``deadline[0]`` (set by the first stop signal)."""
    while any(p.exitcode is None for p in procs):
        if time.monotonic() >= deadline[0]:
            for p in procs:
                if p.exitcode is None:
                    p.kill()
            for p in procs:
                p.join(1.0)
            return
        wait([p.sentinel for p in procs if p.exitcode is None], timeout=0.2)
