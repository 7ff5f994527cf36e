"""Stopping a real `embroform worker` mid-layout is bounded, and gives the job back."""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from embroform.examples import write_example
from jobs import queue
from tests.jobs.jobfakes import alive

pytestmark = [pytest.mark.timeout(240), pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")]

BOUND_S = 10.0


def _ours(data_dir: Path) -> list[int]:
    """Processes whose command line names this data folder (forked children keep their parent's)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                cmd = fh.read()
        except OSError:
            continue
        if str(data_dir).encode() in cmd and alive(int(entry)):
            found.append(int(entry))
    return found


@pytest.fixture
def worker_mid_layout(db, data_dir, tmp_path):
    """A real worker process computing the pebble, once its job reached the layout stage."""
    roots = tmp_path / "meshes"
    roots.mkdir()
    write_example("pebble", roots / "pebble.obj")
    job_id = queue.submit(db, [roots / "pebble.obj"], roots=[roots], until="layout").job_ids[0]
    proc = subprocess.Popen([sys.executable, "-m", "tui", "--data-dir", str(data_dir), "-q", "worker"],
                            stdin=subprocess.DEVNULL, start_new_session=True)
    try:
        end = time.monotonic() + 180
        while db.job(job_id)["progress_stage"] != "layout":
            assert time.monotonic() < end and proc.poll() is None, "the worker never reached the layout"
            time.sleep(0.05)
        yield proc, job_id
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)  # its own session: the worker and its children
            proc.wait()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_mid_layout_ends_the_worker_within_the_bound(worker_mid_layout, db, data_dir, sig):
    proc, job_id = worker_mid_layout
    assert len(_ours(data_dir)) >= 3  # the parent, its worker, the compute process (and its pool)
    t0 = time.monotonic()
    proc.send_signal(sig)
    proc.wait(timeout=BOUND_S + 5)
    assert time.monotonic() - t0 < BOUND_S and proc.returncode == 0
    job = db.job(job_id)
    assert job["state"] == "queued" and job["lease_owner"] is None
    assert db.events(job_id)[-1]["kind"] == "released"
    end = time.monotonic() + 2
    while _ours(data_dir) and time.monotonic() < end:
        time.sleep(0.05)
    assert _ours(data_dir) == []


def test_a_second_signal_ends_the_worker_at_once(worker_mid_layout, db, data_dir):
    proc, job_id = worker_mid_layout
    lock = sqlite3.connect(data_dir / "jobs.db", timeout=30, isolation_level=None)
    lock.execute("BEGIN IMMEDIATE")  # the first stop's release now waits for the database
    try:
        proc.send_signal(signal.SIGTERM)
        time.sleep(1.5)
        assert proc.poll() is None
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=BOUND_S)
        assert time.monotonic() - t0 < 3.0 and proc.returncode != 0
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    assert db.job(job_id)["state"] == "computing"  # its lease runs out and another worker takes it
    end = time.monotonic() + 2
    while _ours(data_dir) and time.monotonic() < end:
        time.sleep(0.05)
    assert _ours(data_dir) == []
