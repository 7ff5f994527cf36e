"""Claiming order, leases and fencing, artifacts, failures, cancellation, the real pipeline."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from jobs import queue, worker
from jobs.errors import LeaseLost
from tests.jobs.jobfakes import fake_runner

BACKENDS = ("sqlite", "postgresql")


def test_claims_highest_priority_then_oldest(db, meshes):
    low = queue.submit(db, [meshes / "ball.obj"], roots=[meshes]).job_ids[0]
    high = queue.submit(db, [meshes / "box.stl"], roots=[meshes], priority=5).job_ids[0]
    low2 = queue.submit(db, [meshes / "ball.obj"], roots=[meshes]).job_ids[0]
    assert [queue.claim(db, "w").job_id for _ in range(3)] == [high, low, low2]
    assert queue.claim(db, "w") is None


def test_stale_token_writes_are_rejected(db, submitted):
    first = queue.claim(db, "slow-worker", lease_s=0.05)
    time.sleep(0.1)
    second = queue.claim(db, "fast-worker", lease_s=60)
    assert second.job_id == first.job_id and second.token == first.token + 1
    assert second.reclaimed_from == "slow-worker"
    out = db.data_dir / db.job(submitted)["folder"] / "out"
    out.mkdir(parents=True)
    (out / "mesh.json").write_text("{}")
    for late in (lambda: queue.record_artifacts(db, first, "mesh", [out / "mesh.json"]),
                 lambda: queue.complete(db, first),
                 lambda: queue.fail(db, first, "mesh", "late", ""),
                 lambda: queue.renew(db, first),
                 lambda: queue.release(db, first, "bye")):
        with pytest.raises(LeaseLost, match="rejected"):
            late()
    job = db.job(submitted)
    assert (job["state"], job["lease_owner"], job["token"]) == ("computing", "fast-worker", second.token)
    assert db.artifacts(submitted) == []
    queue.complete(db, second)
    assert db.job(submitted)["state"] == "ready"


def test_rerun_with_same_bytes_is_recognised(db, submitted):
    lease = queue.claim(db, "w")
    out = db.data_dir / db.job(submitted)["folder"] / "out"
    out.mkdir(parents=True)
    f = out / "segmentation.json"
    f.write_text('{"labels": [0, 0, 1]}')
    assert queue.record_artifacts(db, lease, "segment", [f]) == (1, 0)
    assert queue.record_artifacts(db, lease, "segment", [f]) == (0, 1)
    f.write_text('{"labels": [0, 1, 1]}')
    assert queue.record_artifacts(db, lease, "segment", [f]) == (1, 0)
    arts = db.artifacts(submitted)
    assert len(arts) == 2 and arts[0]["sha256"] != arts[1]["sha256"]
    # both versions stay readable in the object store
    assert (db.data_dir / arts[0]["object"]).read_text() == '{"labels": [0, 0, 1]}'
    assert (db.data_dir / arts[1]["object"]).read_text() == '{"labels": [0, 1, 1]}'
    assert [a["sha256"] for a in queue.current_artifacts(db, submitted)] == [arts[1]["sha256"]]


def test_failure_records_stage_message_traceback_and_keeps_files(db, submitted):
    lease = queue.claim(db, "w")
    assert worker.run_job(db, lease, runner=fake_runner(fail_at="segment")) == "failed"
    job = db.job(submitted)
    assert job["state"] == "failed" and job["error_stage"] == "segment"
    assert "boom in segment" in job["error_message"]
    assert "Traceback" in job["error_traceback"] and "ValueError" in job["error_traceback"]
    assert [a["stage"] for a in db.artifacts(submitted)] == ["mesh"]
    assert (db.data_dir / db.artifacts(submitted)[0]["path"]).exists()
    queue.requeue(db, submitted, reason="retry")
    assert worker.work(db.data_dir, burst=True, runner=fake_runner(), database=db.database) == 1
    assert db.job(submitted)["state"] == "ready" and db.job(submitted)["error_message"] is None


def test_cancel_stops_the_pipeline_at_the_next_check(db, submitted, data_dir):
    lease = queue.claim(db, "w")
    outcome = {}
    t = threading.Thread(target=lambda: outcome.setdefault(
        "o", worker.run_job(db.reopen(), lease, runner=fake_runner(delay=30.0))))
    t0 = time.monotonic()
    t.start()
    time.sleep(0.2)
    queue.cancel(db, submitted, reason="wrong material")
    t.join(timeout=10)
    assert outcome["o"] == "cancelled" and time.monotonic() - t0 < 5
    job = db.job(submitted)
    assert job["state"] == "cancelled"
    assert db.step(submitted, "compute")["state"] == "cancelled"


def test_stopping_worker_gives_the_job_back(db, submitted, data_dir):
    stop = threading.Event()
    t = threading.Thread(target=worker.work, args=(data_dir,),
                         kwargs={"runner": fake_runner(delay=30.0), "shutdown": stop, "poll_s": 0.05,
                                 "database": db.database})
    t.start()
    end = time.monotonic() + 10
    while db.job(submitted)["state"] != "computing" and time.monotonic() < end:
        time.sleep(0.02)
    stop.set()
    t.join(timeout=10)
    assert db.job(submitted)["state"] == "queued"
    assert db.events(submitted)[-1]["kind"] == "released"


def test_real_pipeline_first_stages(db, data_dir, mesh_path):
    knight = mesh_path("decimated-knight.off")
    job_id = queue.submit(db, [knight], roots=[knight.parent], until="mesh").job_ids[0]
    assert worker.work(data_dir, burst=True, database=db.database) == 1
    job = db.job(job_id)
    assert job["state"] == "ready", job["error_message"]
    arts = db.artifacts(job_id)
    assert {a["stage"] for a in arts} >= {"mesh"}
    assert all(Path(data_dir / a["path"]).stat().st_size == a["size"] for a in arts)


def test_priority_change_and_event_feed(db, meshes):
    a, b = queue.submit(db, [meshes], roots=[meshes]).job_ids
    queue.set_priority(db, b, 9, actor="ana")
    assert queue.claim(db, "w").job_id == b
    feed = db.events_after(0)
    assert [e["id"] for e in feed] == sorted(e["id"] for e in feed)
    assert db.events_after(feed[-2]["id"]) == feed[-1:]
    assert any(e["kind"] == "priority" and e["detail"]["after"] == 9 for e in feed)


def test_expired_lease_is_reclaimed_before_lower_priority_queued_jobs(db, meshes):
    a = queue.submit(db, [meshes / "ball.obj"], roots=[meshes], priority=5).job_ids[0]
    queue.claim(db, "dies", lease_s=0.01)
    b = queue.submit(db, [meshes / "box.stl"], roots=[meshes]).job_ids[0]
    time.sleep(0.05)
    assert queue.claim(db, "w").job_id == a
    assert queue.claim(db, "w").job_id == b


def test_progress_is_written_while_computing(db, submitted, data_dir):
    t = threading.Thread(target=worker.work, args=(data_dir,),
                         kwargs={"runner": fake_runner(delay=1.6), "burst": True, "database": db.database})
    t.start()
    seen = set()
    while t.is_alive():
        job = db.job(submitted)
        if job["state"] == "computing" and job["progress_stage"]:
            seen.add(job["progress_stage"])
        time.sleep(0.05)
    t.join()
    assert seen and seen <= {"mesh", "segment"}
    assert db.job(submitted)["state"] == "ready"
