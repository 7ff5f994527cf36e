"""Procrastinate as the task engine of a PostgreSQL job database.

The job table (:mod:`jobs.queue`, states, fencing tokens, events) stays the
record; procrastinate, in the same database, decides which worker runs what:

- the ``compute`` queue holds one task per queued job (``queueing_lock``
  ``compute-ID``: never two waiting for the same job). A worker fetches a task
  (procrastinate's ``FOR UPDATE SKIP LOCKED``), then claims that job in the
  job table under a lease. A computation given back (it stalled or crashed,
  :func:`jobs.queue.give_back`) is retried by procrastinate, up to the job's
  limit, which the job table enforces.
- one queue per station, ``station-NAME``, for machine steps, each with
  ``lock=`` the station: one step at a time per station, and never retried by
  procrastinate.
- :meth:`Engine.reap` looks for tasks of workers whose heartbeat stopped
  (``get_stalled_jobs``): a stalled compute task is retried, so another
  worker reclaims the job once its lease has run out; a stalled machine step
  is ended as failed, never re-sent, and its step becomes ``needs_attention``
  (:func:`jobs.steps.recover`) once the step's lease has run out.

Tasks are fed from the job table (:meth:`Engine.sweep`): every queued job
without a waiting or running compute task gets one, so a submission, a retry
or a give-back needs no second write path.

Procrastinate is asynchronous; :class:`Engine` runs its calls on an event
loop in a thread of its own, so the synchronous worker code and its
heartbeat threads can call it.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
from collections.abc import Awaitable, Iterator
from datetime import UTC, datetime
from typing import Any

from .db import JobDB
from .errors import DatabaseError, JobError

COMPUTE_QUEUE = "compute"
COMPUTE_TASK = "embroform.compute"
STEP_TASK = "embroform.machine_step"

BEAT_S = 10.0
"""Longest pause between two of a worker's heartbeats (shorter with a short lease)."""

STATION_STALL_S = 3 * BEAT_S
"""A machine step's task whose process has been silent this long is ended (never re-sent)."""


def station_queue(station: str) -> str:
    """The queue (and lock) of a station's machine steps."""
    return f"station-{station}"


class Engine:
    """A procrastinate app on the job database's server.

    Parameters
    ----------
    db : JobDB
        A PostgreSQL job database (its URL is the engine's).
    connector : procrastinate connector, optional
        Default: a psycopg connector on ``db.database``; tests pass
        procrastinate's ``InMemoryConnector``.
    """

    def __init__(self, db: JobDB, *, connector: Any = None) -> None:
        import procrastinate

        if connector is None and not db.database:
            raise DatabaseError("The task engine needs a PostgreSQL job database.",
                                "Give --database postgresql://… (or EMBROFORM_DATABASE).")
        self.db = db
        self.app = procrastinate.App(connector=connector or procrastinate.PsycopgConnector(
            conninfo=db.database, kwargs={"application_name": "embroform-engine"}))
        self.app.task(name=COMPUTE_TASK, queue=COMPUTE_QUEUE, pass_context=False)(_never_run)
        self.app.task(name=STEP_TASK, pass_context=False)(_never_run)
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True, name="procrastinate")
        self._thread.start()
        if connector is None:
            self._ensure_schema()
        self._run(self.app.open_async())

    def _run(self, awaitable: Awaitable[Any]) -> Any:
        """Run a procrastinate call on the engine's loop; its database errors become :class:`DatabaseError`."""
        import psycopg
        from procrastinate.exceptions import ConnectorException

        try:
            return asyncio.run_coroutine_threadsafe(_wait(awaitable), self.loop).result()
        except (psycopg.Error, ConnectorException) as exc:
            cause = exc if isinstance(exc, psycopg.Error) else exc.__cause__
            if isinstance(cause, psycopg.Error):
                raise self.db.backend.translate(cause, "reach the task engine") from exc
            raise DatabaseError(f"{self.db.where} failed in the task engine ({exc}).".replace("\n", " "),
                                "Check the server, then retry; rerun with --debug for details.") from exc

    def _ensure_schema(self) -> None:
        """Procrastinate's tables, created once under the exclusive write lock."""
        from .schema import pg_has_table

        if pg_has_table(self.db.conn, "procrastinate_jobs"):
            return
        schema = self.app.schema_manager.get_schema()
        with self.db.write("create the task engine's tables") as conn:
            if not pg_has_table(conn, "procrastinate_jobs"):
                conn.execute(schema)

    def close(self) -> None:
        self._run(self.app.close_async())
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(timeout=5)

    def __enter__(self) -> Engine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ feeding

    @property
    def _manager(self) -> Any:
        return self.app.job_manager

    def defer_compute(self, job_id: int, *, priority: int = 0) -> bool:
        """A compute task for the job; ``False`` if one is already waiting."""
        from procrastinate.exceptions import AlreadyEnqueued

        task = self.app.tasks[COMPUTE_TASK]
        try:
            self._run(task.configure(queueing_lock=f"compute-{int(job_id)}", priority=int(priority))
                      .defer_async(job_id=int(job_id)))
        except AlreadyEnqueued:
            return False
        return True

    def defer_step(self, job_id: int, step: str, station: str) -> int | None:
        """A machine step's task on the station's queue (locked by the station); its task id,
        or ``None`` if that step already has a task waiting."""
        from procrastinate.exceptions import AlreadyEnqueued

        task = self.app.tasks[STEP_TASK]
        queue = station_queue(station)
        try:
            return int(self._run(task.configure(queue=queue, lock=queue, queueing_lock=f"step-{int(job_id)}-{step}")
                                 .defer_async(job_id=int(job_id), step=str(step), station=station)))
        except AlreadyEnqueued:
            return None

    def sweep(self) -> int:
        """Defer a compute task for every queued job that has none waiting or running; how many."""
        rows = self.db.query(
            "SELECT id, priority FROM jobs j WHERE state = 'queued' AND NOT EXISTS ("
            "SELECT 1 FROM procrastinate_jobs p WHERE p.queueing_lock = 'compute-' || j.id "
            "AND p.status IN ('todo', 'doing')) ORDER BY priority DESC, id")
        return sum(self.defer_compute(r["id"], priority=r["priority"]) for r in rows)

    # ------------------------------------------------------------------ running

    def register_worker(self) -> int:
        return int(self._run(self._manager.register_worker()))

    def unregister_worker(self, worker_id: int) -> None:
        self._run(self._manager.unregister_worker(worker_id))

    def heartbeat(self, worker_id: int) -> None:
        self._run(self._manager.update_heartbeat(worker_id))

    @contextlib.contextmanager
    def beating(self, worker_id: int, every_s: float) -> Iterator[None]:
        """Tell the engine every ``every_s`` that the worker lives, for as long as the block runs."""
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(every_s):
                try:
                    self.heartbeat(worker_id)
                except JobError:
                    continue  # the next beat retries; a long silence makes the tasks reapable, which is safe

        thread = threading.Thread(target=beat, daemon=True, name="engine-heartbeat")
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join(timeout=5)

    def fetch(self, queues: list[str], worker_id: int) -> Any:
        """The next task of these queues, now ``doing`` for this worker (or ``None``)."""
        return self._run(self._manager.fetch_job(queues, worker_id))

    def finish(self, task: Any, *, ok: bool) -> None:
        from procrastinate.jobs import Status

        self._run(self._manager.finish_job(task, Status.SUCCEEDED if ok else Status.FAILED, delete_job=False))

    def retry(self, task: Any, at: float | None = None) -> None:
        """Back to ``todo`` (now, or not before epoch seconds ``at``)."""
        when = datetime.fromtimestamp(at, UTC) if at else None
        self._run(self._manager.retry_job(task, retry_at=when))

    def status(self, task_id: int) -> str:
        return str(self._run(self._manager.get_job_status_async(task_id)).value)

    # ------------------------------------------------------------------ reaping

    def reap(self, compute_s: float, station_s: float = STATION_STALL_S) -> dict[str, list[int]]:
        """Recover the tasks of silent workers: compute tasks after ``compute_s`` seconds
        without a heartbeat, machine steps after ``station_s``.

        Returns
        -------
        dict
            ``retried`` (compute tasks back to ``todo``) and ``ended`` (machine
            steps ended as failed, their steps left to the operator) task ids.
        """
        from . import steps

        out: dict[str, list[int]] = {"retried": [], "ended": []}
        for task in self._run(self._manager.get_stalled_jobs(queue=COMPUTE_QUEUE, seconds_since_heartbeat=compute_s)):
            self.retry(task)
            out["retried"].append(int(task.id))
        for task in self._run(self._manager.get_stalled_jobs(task_name=STEP_TASK, seconds_since_heartbeat=station_s)):
            self.finish(task, ok=False)
            out["ended"].append(int(task.id))
        if out["ended"]:
            steps.recover(self.db)
        self._run(self._manager.prune_stalled_workers(max(compute_s, station_s)))
        return out


async def _wait(awaitable: Awaitable[Any]) -> Any:
    return await awaitable


def _never_run(**kwargs: Any) -> None:
    """Tasks are fetched and run by :mod:`jobs.worker` and :mod:`jobs.machine`, never by procrastinate's worker."""
    raise RuntimeError("embroform's tasks are run by 'embroform worker', not by 'procrastinate worker'")
