"""Crash recovery: a killed worker's job is reclaimed; a killed machine step is never resent."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time

import pytest

from jobs import queue, steps, worker
from jobs.db import JobDB
from jobs.errors import TransitionError
from jobs.machine import run_machine_step
from tests.jobs.jobfakes import FakeMachine, computed, fake_runner, wait_until

LEASE = 2.0
"""Seconds of the workers' leases here: the heartbeat renews every third of it, so one late beat on a busy machine does not let the lease lapse."""


def _slow_worker(data_dir: str) -> None:
    worker.work(data_dir, burst=True, lease_s=LEASE, runner=fake_runner(delay=60.0))


def test_killed_worker_job_is_reclaimed_after_lease_expiry(db, submitted, data_dir):
    proc = multiprocessing.get_context("fork").Process(target=_slow_worker, args=(str(data_dir),))
    proc.start()
    wait_until(lambda: db.job(submitted)["state"] == "computing")
    dead_owner = db.job(submitted)["lease_owner"]
    time.sleep(LEASE)  # the heartbeat keeps the lease alive while the worker lives
    assert queue.claim(db, "too-early") is None
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    assert db.job(submitted)["state"] == "computing"  # nobody told the database
    wait_until(lambda: db.job(submitted)["lease_expires"] < time.time(), timeout=5)
    assert worker.work(data_dir, burst=True, lease_s=LEASE, runner=fake_runner()) == 1
    job = db.job(submitted)
    assert job["state"] == "ready" and job["attempts"] == 2 and job["token"] == 2
    reclaim = [e for e in db.events(submitted) if e["kind"] == "reclaimed"]
    assert len(reclaim) == 1 and reclaim[0]["detail"]["previous_owner"] == dead_owner


def _slow_laser(data_dir: str, job_id: int, log: str) -> None:
    from pathlib import Path

    with JobDB.in_folder(data_dir) as db:
        run_machine_step(db, job_id, "laser_cut", FakeMachine("laser", Path(log), seconds=60.0), lease_s=LEASE)


def test_killed_machine_step_needs_attention_and_is_never_resent(db, submitted, data_dir, tmp_path):
    computed(db, submitted)
    log = tmp_path / "laser.log"
    proc = multiprocessing.get_context("fork").Process(target=_slow_laser, args=(str(data_dir), submitted, str(log)))
    proc.start()
    wait_until(lambda: log.exists() and log.read_text())
    assert db.step(submitted, "laser_cut")["state"] == "started"  # recorded before the machine got it
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    assert steps.recover(db) == []  # the lease has not run out yet
    time.sleep(LEASE + 0.1)
    # a worker's loop runs the recovery sweep before claiming
    assert worker.work(data_dir, burst=True, runner=fake_runner()) == 0
    step = db.step(submitted, "laser_cut")
    assert step["state"] == "needs_attention" and "not resent" in step["message"]
    assert db.job(submitted)["state"] == "needs_attention"
    machine = FakeMachine("laser", log)
    for _ in range(2):
        with pytest.raises(TransitionError, match="never sent twice"):
            run_machine_step(db, submitted, "laser_cut", machine)
    assert len(machine.sends()) == 1
    steps.confirm(db, submitted, "laser_cut", operator="ana", note="the cut had finished")
    assert db.job(submitted)["state"] == "laser_cut"
    steps.start_step(db, submitted, "stabiliser", operator="ana")
    assert len(machine.sends()) == 1
