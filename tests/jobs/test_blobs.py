"""Job files between hosts: stored by hash in a shared database, checked before a machine gets them."""

from __future__ import annotations

import pytest

from jobs import queue, steps, worker
from jobs.blobs import verified_files
from jobs.db import JobDB
from jobs.errors import JobError
from jobs.machine import run_machine_step
from tests.jobs.jobfakes import FakeMachine, computed, fake_runner

BACKENDS = ("sqlite", "postgresql")


@pytest.mark.postgresql_only
def test_a_job_submitted_on_one_host_is_computed_on_another_and_fetched_on_a_third(db, database, meshes, tmp_path):
    job_id = queue.submit(db, [meshes / "ball.obj"], roots=[meshes], until="mesh").job_ids[0]
    compute_host, station_host = tmp_path / "compute", tmp_path / "station"
    assert worker.work(compute_host, burst=True, runner=fake_runner(), database=database) == 1
    assert db.job(job_id)["state"] == "ready"
    arts = db.artifacts(job_id)
    assert arts and all((compute_host / a["path"]).is_file() for a in arts)
    assert not any((db.data_dir / a["path"]).exists() for a in arts)  # nothing written on the submitting host
    with JobDB.in_folder(station_host, database=database) as station:
        rels = [a["path"] for a in arts]
        got = verified_files(station, job_id, rels)
        assert [p.read_bytes() for p in got] == [(compute_host / r).read_bytes() for r in rels]
        got[0].write_text("tampered")  # a local copy that changed is fetched again
        assert verified_files(station, job_id, rels[:1])[0].read_bytes() == (compute_host / rels[0]).read_bytes()


@pytest.mark.postgresql_only
def test_a_damaged_stored_copy_is_refused(db, database, submitted, tmp_path):
    computed(db, submitted)
    art = db.artifacts(submitted)[0]
    with db.write() as conn:
        conn.execute("UPDATE blobs SET content = ? WHERE sha256 = ?", (b"not the bytes", art["sha256"]))
    with JobDB.in_folder(tmp_path / "other", database=database) as other, \
            pytest.raises(JobError, match="damaged stored copy"):
        verified_files(other, submitted, [art["path"]])


@pytest.mark.sqlite_only
def test_a_changed_file_is_refused_before_the_step_is_recorded(db, submitted, tmp_path):
    computed(db, submitted, outputs=["cut.gcode"])
    steps_files = db.step(submitted, "laser_cut")["instructions"]["files"]
    assert steps_files, "the fake pipeline's files reach the laser step"
    (db.data_dir / steps_files[0]).write_text("G1 X999\n")
    laser = FakeMachine("laser", tmp_path / "laser.log")
    with pytest.raises(JobError, match="differs from the one recorded"):
        run_machine_step(db, submitted, "laser_cut", laser)
    assert db.step(submitted, "laser_cut")["state"] == "pending" and laser.sends() == []
    assert steps.next_step(db, submitted) == "laser_cut"
