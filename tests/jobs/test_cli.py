"""The job commands through the real argument parser, on a temporary --data-dir (and --database)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tui.cli import main

BACKENDS = ("sqlite", "postgresql")


@pytest.fixture
def cli(data_dir, database, meshes, monkeypatch, capsys):
    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", str(meshes))

    def run(*argv: str) -> tuple[int, str, str]:
        code = main(["--data-dir", str(data_dir), *(["--database", database] if database else []), *argv])
        out = capsys.readouterr()
        return code, out.out, out.err

    return run


def test_submit_worker_jobs_job_and_steps(cli, meshes, data_dir):
    code, out, _ = cli("submit", str(meshes), "--until", "mesh", "--material", "tpu", "--json")
    assert code == 0
    sub = json.loads(out)
    assert len(sub["job_ids"]) == 2 and sub["batch_id"]
    assert cli("-q", "worker", "-j", "2", "--burst")[0] == 0
    code, out, _ = cli("jobs", "--json")
    listed = json.loads(out)
    assert [j["state"] for j in listed] == ["ready", "ready"]
    assert {j["batch_id"] for j in listed} == {sub["batch_id"]}
    job_id = str(sub["job_ids"][0])
    assert "laser_cut" in cli("job", job_id)[1]
    assert cli("step", job_id, "start")[0] == 0
    code, out, err = cli("step", job_id, "start", "engrave")
    assert code == 2 and "cannot" in err
    assert cli("step", job_id, "confirm", "-m", "clean cut", "--operator", "ana")[0] == 0
    assert cli("step", job_id, "note", "laser_cut", "-m", "sheet was warped")[0] == 0
    rep = json.loads(cli("job", job_id, "--json")[1])
    laser = next(s for s in rep["steps"] if s["name"] == "laser_cut")
    assert laser["state"] == "done" and laser["operator"] == "ana" and "warped" in laser["note"]
    assert rep["next_step"] == "stabiliser" and rep["files"]
    assert [e["kind"] for e in rep["events"]][-3:] == ["step_started", "step_confirmed", "note"]
    text = cli("job", job_id)[1]
    assert "next: stabiliser" in text and "sticky water-soluble stabiliser" in text


def test_bad_submission_exits_nonzero_with_nothing_queued(cli, meshes, tmp_path):
    code, _, err = cli("submit", str(meshes / "ball.obj"), "--material", "cardboard")
    assert code == 2 and "Unknown material" in err
    (meshes / "bad.obj").write_text("v 0 0 0\nf 1 1 1\n")
    code, _, err = cli("submit", str(meshes))
    assert code == 2 and "refused" in err
    assert cli("jobs")[1].strip() == "no jobs"


def test_cancel_and_retry(cli, meshes):
    job_id = cli("submit", str(meshes / "ball.obj"))[1].strip()
    assert cli("cancel", job_id, "--reason", "test")[0] == 0
    assert json.loads(cli("job", job_id, "--json")[1])["state"] == "cancelled"
    code, _, err = cli("retry", job_id)
    assert code == 2 and "cannot go from 'cancelled'" in err


def test_unknown_job(cli):
    code, _, err = cli("job", "99")
    assert code == 2 and "no job 99" in err


def test_materials_list_and_edit(cli):
    code, out, _ = cli("materials")
    assert code == 0 and "faux-leather" in out and "0.328" in out
    assert cli("materials", "--set", "felt", "cut.power_pct=48", "thickness_mm=1.6")[0] == 0
    felt = next(m for m in json.loads(cli("materials", "--json")[1]) if m["key"] == "felt")
    assert felt["cut"]["power_pct"] == 48.0 and felt["thickness_mm"] == 1.6
    code, _, err = cli("materials", "--set", "felt", "cut.power_pct=140")
    assert code == 2 and "percentage" in err
    code, _, err = cli("materials", "--set", "felt", "colour=red")
    assert code == 2 and "no field 'colour'" in err


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def test_worker_processes_stop_on_sigterm(data_dir):
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-m", "tui", "--data-dir", str(data_dir), "-q", "worker", "-j", "2",
                             "--poll", "0.1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while len(_children(proc.pid)) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    kids = _children(proc.pid)
    if not kids and not Path("/proc").is_dir():
        pytest.skip("no /proc to watch the worker processes")
    assert len(kids) == 2
    proc.send_signal(signal.SIGTERM)
    try:
        _, err = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    assert proc.returncode == 0, err.decode()
    assert not any(Path(f"/proc/{k}").exists() for k in kids)
