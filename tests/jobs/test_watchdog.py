"""The compute watchdog: a stuck or dying computation is given back, then failed with the reason."""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from pathlib import Path

import pytest

from jobs import queue, worker
from jobs.compute import StallBound, Watch
from jobs.db import JobDB
from tests.jobs.jobfakes import alive

pytestmark = pytest.mark.timeout(120)

TINY = StallBound(floor_s=2.0, per_kface_s={})


def stuck_runner(pids: Path, how: str):
    """A stand-in for run_pipeline that reports one stage and then never moves again."""

    def run(mesh_path, out_dir, params, *, progress, on_stage_done, **_kw):
        with open(pids, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        progress("segment", 0.25, "growing patches")
        if how == "python loop":
            while True:  # never looks at its cancel token
                sum(range(1000))
        elif how == "blocking call":
            time.sleep(1e6)
        elif how == "killed":
            os.kill(os.getpid(), signal.SIGKILL)

    return run


@pytest.mark.parametrize("how", ["python loop", "blocking call"])
def test_stuck_compute_is_given_back_then_failed_with_the_reason(db, submitted, data_dir, tmp_path, how):
    pids = tmp_path / "pids"
    t0 = time.monotonic()
    ran = worker.work(data_dir, burst=True, runner=stuck_runner(pids, how), stall=TINY, give_back_limit=2)
    assert ran == 2 and time.monotonic() - t0 < 60
    job = db.job(submitted)
    assert job["state"] == "failed" and job["attempts"] == 2 and job["error_stage"] == "segment"
    assert "no progress for" in job["error_message"] and "growing patches" in job["error_message"]
    assert "Attempt 2 of 2" in job["error_message"]
    back = [e for e in db.events(submitted) if e["kind"] == "given_back"]
    assert len(back) == 1 and "no progress for" in back[0]["detail"]["reason"]
    assert back[0]["to_state"] == "queued" and back[0]["detail"]["stage"] == "segment"
    assert not any(alive(int(p)) for p in pids.read_text().split())  # both compute processes are gone
    # retry starts the count again
    queue.requeue(db, submitted, reason="try again")
    assert worker.work(data_dir, burst=True, runner=stuck_runner(pids, how), stall=TINY, give_back_limit=2,
                       max_jobs=1) == 1
    assert db.job(submitted)["state"] == "queued"


def test_killed_compute_is_given_back_with_its_signal(db, submitted, data_dir, tmp_path):
    assert worker.work(data_dir, burst=True, runner=stuck_runner(tmp_path / "pids", "killed"), max_jobs=1) == 1
    job = db.job(submitted)
    assert job["state"] == "queued"
    assert "signal SIGKILL" in db.step(submitted, "compute")["message"]
    assert db.events(submitted)[-1]["kind"] == "given_back"


def test_the_heartbeat_stops_renewing_a_stalled_lease(db, submitted, data_dir, tmp_path):
    """Even if the worker never gave it back, a stalled job's lease runs out and others may take it."""
    from embroform.progress import CancelToken
    from jobs.worker import _Heartbeat

    lease = queue.claim(db, "w", lease_s=0.9)
    watch = Watch(StallBound(floor_s=0.2, per_kface_s={}))
    beat = _Heartbeat(db, lease, 0.9, CancelToken(), watch)
    beat.start()
    try:
        time.sleep(2.0)
        assert queue.claim(db, "other").job_id == submitted
    finally:
        beat.stop.set()
        beat.join(5)


def test_stall_bound_has_a_floor_and_scales_with_the_faces():
    bound = StallBound()
    assert bound.seconds("layout", 100) == 180.0
    assert bound.seconds(None, 10**6) == 180.0
    assert bound.seconds("route", 100_000) == 3000.0


def _writing_runner(pids: Path):
    def run(mesh_path, out_dir, params, *, progress, on_stage_done, **_kw):
        with open(pids, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        out = Path(out_dir)
        for k in range(10**6):
            progress("layout", k / 1e6, f"state {k}")
            (out / "layout.json").write_text(f'{{"state": {k}}}\n')
            on_stage_done("layout", [out / "layout.json"])
            time.sleep(0.05)

    return run


def _worker_that_writes(data_dir: str, pids: str) -> None:
    worker.work(data_dir, burst=True, lease_s=0.6, runner=_writing_runner(Path(pids)))


def test_compute_of_a_killed_worker_exits_and_writes_nothing_more_into_out(db, submitted, data_dir, tmp_path):
    pids = tmp_path / "pids"
    proc = multiprocessing.get_context("fork").Process(target=_worker_that_writes, args=(str(data_dir), str(pids)))
    proc.start()
    out = data_dir / db.job(submitted)["folder"] / "out"
    end = time.monotonic() + 30
    while not (out / "layout.json").exists() and time.monotonic() < end:
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)
    proc.join()
    compute_pid = int(pids.read_text().split()[0])
    end = time.monotonic() + 5
    while alive(compute_pid) and time.monotonic() < end:
        time.sleep(0.02)
    assert not alive(compute_pid)
    published = (out / "layout.json").read_text()
    time.sleep(0.3)
    assert (out / "layout.json").read_text() == published
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    # the next claim starts clean and publishes its own files only
    with JobDB.in_folder(data_dir) as other:
        time.sleep(0.7)
        lease = queue.claim(other, "next", lease_s=30)
        assert lease is not None and lease.job_id == submitted
        assert worker.run_job(other, lease, runner=_done_runner) == "ready"
    assert (out / "layout.json").read_text() == '{"state": "final"}\n'
    assert not (out.parent / "attempts").exists()


def _done_runner(mesh_path, out_dir, params, *, progress, on_stage_done, **_kw):
    f = Path(out_dir) / "layout.json"
    f.write_text('{"state": "final"}\n')
    on_stage_done("layout", [f])
    return type("R", (), {"metrics": {}, "files": ()})()
