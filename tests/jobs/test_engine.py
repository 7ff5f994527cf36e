"""Procrastinate as the engine on PostgreSQL: compute tasks, station queues, the reaper.

The in-memory connector checks the engine's queue rules fast; the rest runs
on the session's PostgreSQL server (and is skipped with the reason without one).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
import time
from pathlib import Path

import pytest

from jobs import queue, steps, worker
from jobs.engine import COMPUTE_QUEUE, Engine, station_queue
from jobs.errors import TransitionError
from jobs.machine import run_station_step
from tests.jobs.jobfakes import FakeMachine, computed, fake_runner, wait_until

BACKENDS = ("postgresql",)

LEASE = 1.0


def test_station_queue_runs_one_step_at_a_time_and_refuses_a_second_waiting_copy(data_dir):
    from procrastinate.testing import InMemoryConnector

    from jobs.db import JobDB

    with JobDB.in_folder(data_dir) as db, Engine(db, connector=InMemoryConnector()) as engine:
        first = engine.defer_step(1, "laser_cut", "bench-1")
        assert engine.defer_step(1, "laser_cut", "bench-1") is None  # queueing_lock: one waiting copy
        second = engine.defer_step(2, "laser_cut", "bench-1")
        other = engine.defer_step(3, "laser_cut", "bench-2")
        w = engine.register_worker()
        got = engine.fetch([station_queue("bench-1")], w)
        assert got.id == first and got.lock == "station-bench-1"
        assert engine.fetch([station_queue("bench-1")], w) is None  # the station is busy
        assert engine.fetch([station_queue("bench-2")], w).id == other
        engine.finish(got, ok=False)
        assert engine.fetch([station_queue("bench-1")], w).id == second
        assert engine.defer_compute(7) and not engine.defer_compute(7)


def _tasks(db):
    return db.query("SELECT queue_name, status, attempts, args FROM procrastinate_jobs ORDER BY id")


def test_worker_runs_compute_tasks_fed_from_the_job_table(db, meshes):
    ids = queue.submit(db, [meshes], roots=[meshes], until="mesh").job_ids
    assert worker.work(db.data_dir, burst=True, runner=fake_runner(), database=db.database) == 2
    assert [db.job(i)["state"] for i in ids] == ["ready", "ready"]
    tasks = _tasks(db)
    assert [(t["queue_name"], t["status"]) for t in tasks] == [(COMPUTE_QUEUE, "succeeded")] * 2
    queue.requeue(db, ids[0], reason="again")  # a retry reaches the engine through the job table
    assert worker.work(db.data_dir, burst=True, runner=fake_runner(), database=db.database) == 1
    assert len(_tasks(db)) == 3 and db.job(ids[0])["state"] == "ready"


def _slow_worker(data_dir: str, database: str) -> None:
    worker.work(data_dir, burst=True, lease_s=LEASE, runner=fake_runner(delay=60.0), database=database)


def test_killed_worker_is_reaped_and_its_job_recomputed_by_another(db, submitted):
    proc = multiprocessing.get_context("fork").Process(target=_slow_worker, args=(str(db.data_dir), db.database))
    proc.start()
    wait_until(lambda: db.job(submitted)["state"] == "computing")
    dead = db.job(submitted)["lease_owner"]
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    killed = time.monotonic()
    stop = threading.Event()
    rescuer = threading.Thread(target=worker.work, args=(db.data_dir,), kwargs={
        "lease_s": LEASE, "poll_s": 0.1, "runner": fake_runner(), "shutdown": stop, "max_jobs": 1,
        "database": db.database})
    rescuer.start()
    try:
        wait_until(lambda: db.job(submitted)["state"] == "ready")
    finally:
        stop.set()
        rescuer.join(timeout=30)
    assert time.monotonic() - killed < 20 * LEASE
    job = db.job(submitted)
    assert job["attempts"] == 2 and job["token"] == 2
    assert [e["detail"]["previous_owner"] for e in db.events(submitted) if e["kind"] == "reclaimed"] == [dead]
    (task,) = _tasks(db)
    assert task["status"] == "succeeded" and task["attempts"] >= 1


def _slow_station_step(data_dir: str, database: str, job_id: int, log: str) -> None:
    from jobs.db import JobDB

    with JobDB.in_folder(data_dir, database=database) as db:
        run_station_step(db, job_id, "laser_cut", FakeMachine("laser", Path(log), seconds=60.0), "S", lease_s=LEASE)


def test_station_step_runs_once_and_a_killed_one_is_never_resent(db, submitted, tmp_path):
    computed(db, submitted)
    log = tmp_path / "laser.log"
    proc = multiprocessing.get_context("fork").Process(
        target=_slow_station_step, args=(str(db.data_dir), db.database, submitted, str(log)))
    proc.start()
    wait_until(lambda: log.exists() and log.read_text())
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    time.sleep(LEASE + 0.5)
    with Engine(db) as engine:
        reaped = engine.reap(LEASE, station_s=LEASE)
        assert len(reaped["ended"]) == 1 and reaped["retried"] == []
        assert engine.reap(LEASE, station_s=LEASE) == {"retried": [], "ended": []}
    (task,) = _tasks(db)
    assert (task["queue_name"], task["status"]) == ("station-S", "failed")
    step = db.step(submitted, "laser_cut")
    assert step["state"] == "needs_attention" and "not resent" in step["message"]
    machine = FakeMachine("laser", log)
    with pytest.raises(TransitionError, match="never sent twice"):
        run_station_step(db, submitted, "laser_cut", machine, "S")
    assert len(machine.sends()) == 1
    steps.confirm(db, submitted, "laser_cut", operator="ana", note="it had finished")
    assert db.job(submitted)["state"] == "laser_cut"


def test_station_step_through_the_queue_ends_done(db, submitted, tmp_path):
    computed(db, submitted)
    machine = FakeMachine("laser", tmp_path / "laser.log")
    assert run_station_step(db, submitted, "laser_cut", machine, "S") == "done"
    assert [(t["queue_name"], t["status"]) for t in _tasks(db)] == [("station-S", "succeeded")]
    assert len(machine.sends()) == 1
