"""The shop end to end on both backends: a batch computed by two worker processes, one job cut.

On PostgreSQL the office that submits, the two compute hosts and the station
each have a data folder of their own and share only the database: the
station streams a ``cut.gcode`` that only a compute host wrote, fetched from
the database and checked against its hash. On SQLite (one host) they share
the data folder.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.synchronize
from pathlib import Path

import pytest

from controller.grbl.program import load
from controller.mock import GrblSimulator
from jobs import worker
from jobs.db import JobDB
from tests.jobs.jobfakes import fake_runner
from tests.jobs.test_station_steps import streamed_whole
from tui.cli import main

BACKENDS = ("sqlite", "postgresql")


def _compute_host(data: str, database: str | None, ready: multiprocessing.synchronize.Barrier) -> None:
    # Both hosts start together and each job takes 2 s, so on a loaded machine too the second
    # host makes its first claim long before the first one could empty the queue of four.
    ready.wait(timeout=60)
    worker.work(data, burst=True, runner=fake_runner(delay=2.0, outputs=["cut.gcode"]), database=database)


@pytest.mark.timeout(180)
def test_a_batch_computed_on_two_hosts_and_cut_on_a_third(database, meshes, tmp_path, monkeypatch, capsys):
    names = ("office", "compute-1", "compute-2", "station")
    office, *computers, station = [tmp_path / (n if database else "data") for n in names]

    def cli(data: Path, *args: str) -> int:
        return main(["--data-dir", str(data), *(["--database", database] if database else []), "-q", *args])

    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", str(meshes))
    for copy in range(2):
        (meshes / f"ball-{copy}.obj").write_bytes((meshes / "ball.obj").read_bytes())
    assert cli(office, "submit", str(meshes), "--until", "mesh") == 0
    ctx = multiprocessing.get_context("fork")
    ready = ctx.Barrier(len(computers))
    procs = [ctx.Process(target=_compute_host, args=(str(c), database, ready)) for c in computers]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
    assert [p.exitcode for p in procs] == [0, 0]
    with JobDB.in_folder(office, database=database) as db:
        jobs = db.jobs()
        assert len(jobs) == 4 and {j["state"] for j in jobs} == {"ready"}
        owners = {e["actor"].split(":")[-1] for e in db.events() if e["kind"] == "claimed"}
        assert len(owners) == 2  # both compute hosts took part
        job = jobs[0]
        cut = next(a for a in db.artifacts(job["id"]) if a["path"].endswith("/cut.gcode"))
    made = next(c / cut["path"] for c in computers if (c / cut["path"]).is_file())
    assert (station / cut["path"]).is_file() == (not database)  # only a compute host wrote it
    sim = GrblSimulator(baud=None, time_scale=200.0)
    port = sim.attach_pty()
    try:
        volume = tmp_path / "stick"
        volume.mkdir()
        assert cli(station, "station", "add", "S", "--laser", port, "--embroidery", str(volume)) == 0
        assert cli(station, "step", str(job["id"]), "start", "laser_cut", "--station", "S") == 0, capsys.readouterr()
        lines = [line.text for line in load(made).lines]
        assert streamed_whole(sim.received_lines, lines) == 2  # the check pass, then the job
        assert not sim.laser_on
    finally:
        sim.stop()
    assert (station / cut["path"]).read_bytes() == made.read_bytes()
    with JobDB.in_folder(station, database=database) as db:
        assert db.job(job["id"])["state"] == "laser_cut"
