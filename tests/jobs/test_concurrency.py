"""Concurrent claiming: 8 processes, 1 000 jobs, no job claimed twice."""

from __future__ import annotations

import json
import multiprocessing
from pathlib import Path

from jobs import queue
from jobs.db import JobDB

BACKENDS = ("sqlite", "postgresql")

N_JOBS = 1000
N_PROCS = 8


def _claimer(data_dir: str, database: str | None, index: int, out: str, start) -> None:
    db = JobDB.in_folder(data_dir, timeout=30.0, database=database)
    start.wait()
    got = []
    while (lease := queue.claim(db, f"claimer-{index}", lease_s=600)) is not None:
        got.append([lease.job_id, lease.token])
    db.close()
    Path(out).write_text(json.dumps(got))


def test_eight_processes_claim_a_thousand_jobs_once_each(data_dir, database, meshes, tmp_path):
    with JobDB.in_folder(data_dir, database=database) as db:
        mesh = queue.check_mesh(meshes / "ball.obj", [meshes])
        ids = queue.enqueue(db, [mesh] * N_JOBS).job_ids
    assert len(ids) == N_JOBS
    ctx = multiprocessing.get_context("fork")
    start = ctx.Event()
    outs = [tmp_path / f"claims-{i}.json" for i in range(N_PROCS)]
    procs = [ctx.Process(target=_claimer, args=(str(data_dir), database, i, str(outs[i]), start))
             for i in range(N_PROCS)]
    for p in procs:
        p.start()
    start.set()
    for p in procs:
        p.join(timeout=120)
    assert all(p.exitcode == 0 for p in procs)
    claims = [tuple(c) for o in outs for c in json.loads(o.read_text())]
    claimed = [c[0] for c in claims]
    assert len(claimed) == len(set(claimed)) == N_JOBS
    assert set(claimed) == set(ids)
    assert all(token == 1 for _, token in claims)
    assert sum(1 for o in outs if json.loads(o.read_text())) >= 2  # the work really was shared
    with JobDB.in_folder(data_dir, database=database) as db:
        assert db.counts() == {"computing": N_JOBS}
        assert db.query("SELECT COUNT(*) AS n FROM events WHERE kind = 'claimed'")[0]["n"] == N_JOBS


def _opener(data_dir: str, database: str | None, start) -> None:
    start.wait()
    with JobDB.in_folder(data_dir, database=database) as db:
        if database:  # and the task engine's tables, which its first users race to create
            from jobs.engine import Engine

            Engine(db).close()


def test_processes_opening_a_fresh_database_migrate_it_once(data_dir, database):
    ctx = multiprocessing.get_context("fork")
    start = ctx.Event()
    procs = [ctx.Process(target=_opener, args=(str(data_dir), database, start)) for _ in range(6)]
    for p in procs:
        p.start()
    start.set()
    for p in procs:
        p.join(timeout=60)
    assert all(p.exitcode == 0 for p in procs)
    with JobDB.in_folder(data_dir, database=database) as db:
        table = "_migrations" if database else "_sqlite_migrations"
        names = [r["name"] for r in db.query(f"SELECT name FROM {table} ORDER BY name")]
        assert names == ["0001_initial", "0002_lease_index", "0003_stations", "0004_blobs"]
        assert len(db.materials()) == 5
