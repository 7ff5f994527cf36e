"""A job made end to end on a station's real path, headless.

The station's laser is the project's GRBL simulator served on a real
pseudo-terminal (the real serial transport opens it by name); its embroidery
volume is a folder. ``submit``, ``worker --burst``, then the machine steps
with ``step ID start STEP --station S`` and the manual ones confirmed, reach
``done``: the simulator received every line of cut.gcode and engrave.gcode
and ends with the laser off, and the volume holds design.exp with its hash.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import pytest

from controller.grbl.program import load
from controller.mock import GrblSimulator
from embroform.examples import write_example
from tui.cli import main

FAST = ["--set", "layout.spanning_trees=3", "--set", "layout.anneal_max_iter=300"]


def streamed_whole(received: list[str], lines: list[str]) -> int:
    """How many times ``lines`` reached the simulator whole and in order (GRBL's check pass counts)."""
    n = len(lines)
    return sum(received[i:i + n] == lines for i in range(len(received) - n + 1))


def cli(data: Path, *args: str) -> int:
    return main(["--data-dir", str(data), "-q", *args])


@pytest.mark.timeout(300)
def test_a_job_made_on_a_station(tmp_path, monkeypatch, capsys):
    sim = GrblSimulator(baud=None, time_scale=200.0)
    port = sim.attach_pty()
    data, volume = tmp_path / "data", tmp_path / "stick"
    volume.mkdir()
    mesh = tmp_path / "pebble.obj"
    write_example("pebble", mesh)
    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", str(tmp_path))
    try:
        assert cli(data, "station", "add", "S", "--laser", port, "--embroidery", str(volume)) == 0
        assert cli(data, "submit", str(mesh), *FAST) == 0
        assert cli(data, "worker", "--burst") == 0
        out = next((data / "jobs").iterdir()) / "out"
        assert cli(data, "step", "1", "start", "laser_cut", "--station", "S") == 0
        for action in ("start", "confirm"):
            assert cli(data, "step", "1", action, "stabiliser") == 0
        assert cli(data, "step", "1", "start", "engrave", "--station", "S") == 0
        monkeypatch.setattr("sys.stdin", io.StringIO("\n" * 8))  # the operator answers each wait
        assert cli(data, "step", "1", "start", "embroider", "--station", "S") == 0
        for action in ("start", "confirm"):
            assert cli(data, "step", "1", action, "wash") == 0
        capsys.readouterr()
        assert cli(data, "job", "1", "--json") == 0
        report = json.loads(capsys.readouterr().out)
        assert report["state"] == "done"
        for name in ("cut.gcode", "engrave.gcode"):
            lines = [line.text for line in load(out / name).lines]
            assert streamed_whole(sim.received_lines, lines) == 2, name  # the check pass, then the job
        assert not sim.laser_on
        delivered = volume / "design.exp"
        assert hashlib.sha256(delivered.read_bytes()).hexdigest() == hashlib.sha256(
            (out / "design.exp").read_bytes()).hexdigest()
        assert (volume / "design.inf").exists()
    finally:
        sim.stop()


def test_a_missing_laser_refuses_before_anything_is_recorded(tmp_path, monkeypatch, capsys):
    from jobs import queue
    from jobs.db import JobDB

    data = tmp_path / "data"
    mesh = tmp_path / "pebble.obj"
    write_example("pebble", mesh)
    with JobDB.in_folder(data) as db:
        job = queue.submit(db, [mesh], roots=[tmp_path]).job_ids[0]
        queue.complete(db, queue.claim(db, "test"), {})
    cli(data, "station", "add", "S", "--laser", str(tmp_path / "ttyGONE"), "--embroidery", str(tmp_path))
    assert cli(data, "step", str(job), "start", "laser_cut", "--station", "S") == 3
    assert "Cannot open serial port" in capsys.readouterr().err
    with JobDB.in_folder(data) as db:
        assert db.step(job, "laser_cut")["state"] == "pending" and db.job(job)["state"] == "ready"


def _ready_job_with_a_cut(data: Path, tmp_path: Path, lines: int) -> int:
    """A ready job whose laser_cut step names a long cut.gcode (no pipeline run)."""
    from jobs import queue
    from jobs.db import JobDB

    mesh = tmp_path / "pebble.obj"
    write_example("pebble", mesh)
    with JobDB.in_folder(data) as db:
        job = queue.submit(db, [mesh], roots=[tmp_path]).job_ids[0]
        lease = queue.claim(db, "test")
        out = data / db.job(job)["folder"] / "out"
        out.mkdir(parents=True, exist_ok=True)
        moves = [f"G1 X{10 + (i % 2) * 30} Y{10 + i * 0.05:.2f} F600" for i in range(lines)]
        (out / "cut.gcode").write_text("\n".join(["G21", "G90", "M4 S300", *moves, "M5", ""]))
        queue.record_artifacts(db, lease, "export", [out / "cut.gcode"])
        queue.complete(db, lease, {})
    return job


@pytest.mark.timeout(120)
def test_the_laser_unplugged_mid_step_leaves_the_step_needing_attention(tmp_path, capsys):
    import threading
    import time

    from jobs.db import JobDB

    sim = GrblSimulator(baud=None, time_scale=1.0)
    port = sim.attach_pty()
    data = tmp_path / "data"
    job = _ready_job_with_a_cut(data, tmp_path, 400)
    cli(data, "station", "add", "S", "--laser", port, "--embroidery", str(tmp_path))

    def unplug() -> None:
        end = time.monotonic() + 60
        while not sim.laser_on and time.monotonic() < end:
            time.sleep(0.02)
        time.sleep(0.3)
        sim.stop()  # the link drops mid-cut, as when the cable is pulled

    threading.Thread(target=unplug, daemon=True).start()
    code = cli(data, "step", str(job), "start", "laser_cut", "--station", "S")
    err = capsys.readouterr().err
    assert code == 1, err
    with JobDB.in_folder(data) as db:
        step = db.step(job, "laser_cut")
        assert step["state"] == "needs_attention" and db.job(job)["state"] == "needs_attention"
        assert "lost" in step["message"].lower() or "connection" in step["message"].lower(), step["message"]
    assert "needs_attention" in err and "could NOT confirm the laser off" in err
