"""The mocked-device harness end to end, and the laser adapter on controller's GRBL simulator."""

from __future__ import annotations

import json

from jobs.devices import mock_laser
from jobs.machine import run_machine_step
from tests.jobs.jobfakes import computed
from tui.cli import main


def test_simulate_runs_a_job_to_done(data_dir, mesh_path, monkeypatch, capsys):
    knight = mesh_path("decimated-knight.off")
    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", str(knight.parent))
    code = main(["--data-dir", str(data_dir), "simulate", str(knight), "--until", "mesh", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["state"] == "done"
    kinds = [(e["kind"], e["step"]) for e in out["timeline"]]
    order = [k for k in kinds if k[0] in ("computed", "step_started", "step_finished", "step_confirmed")]
    assert order == [("computed", "compute"),
                     ("step_started", "laser_cut"), ("step_finished", "laser_cut"),
                     ("step_started", "stabiliser"), ("step_confirmed", "stabiliser"),
                     ("step_started", "engrave"), ("step_finished", "engrave"),
                     ("step_started", "embroider"), ("step_finished", "embroider"),
                     ("step_started", "wash"), ("step_confirmed", "wash")]
    assert len(out["placeholders"]) == 3  # no export stage ran: stand-in machine files, said so
    assert all((data_dir / p).is_file() for p in out["placeholders"])
    assert (data_dir / "machines" / "embroidery-volume" / "PLACEHOLDER-design.exp").is_file()
    answered = [e["what"] for e in out["timeline"] if e["kind"] == "note" and e["step"] == "embroider"]
    assert any("calibration" in a for a in answered) and any("thread" in a.lower() for a in answered)
    finished = next(e["what"] for e in out["timeline"] if e["kind"] == "step_finished" and e["step"] == "embroider")
    assert "1 colour stop" in finished
    assert [t["t_s"] for t in out["timeline"]] == sorted(t["t_s"] for t in out["timeline"])


def test_laser_alarm_leaves_step_for_the_operator(db, submitted, tmp_path):
    from controller.mock.faults import GrblFaults
    from jobs.devices import placeholder_program
    from jobs.states import StepName

    computed(db, submitted)
    program = placeholder_program(tmp_path, StepName.LASER_CUT, {"power_pct": 30, "speed_mm_min": 1200})
    laser = mock_laser(faults=GrblFaults(alarm_after=6))
    try:
        assert run_machine_step(db, submitted, "laser_cut", laser, files=[program]) == "needs_attention"
    finally:
        laser.close()
    step = db.step(submitted, "laser_cut")
    assert "ALARM" in step["message"] or "alarm" in step["message"].lower()
    assert not laser.simulator.laser_on
    sent = [ln for ln in laser.simulator.received_lines if ln.startswith("G1")]
    assert 0 < len(sent) < 4  # stopped part-way, and nothing was sent again


def test_cancelling_the_job_stops_the_embroidery_machine(db, submitted, data_dir, tmp_path):
    import threading
    import time

    from jobs import queue, steps
    from jobs.db import JobDB
    from jobs.devices import mock_embroidery, placeholder_design

    computed(db, submitted)
    for step in ("laser_cut", "stabiliser", "engrave"):
        steps.start_step(db, submitted, step)
        steps.confirm(db, submitted, step)
    design = placeholder_design(tmp_path / "design")
    waits = []
    machine = mock_embroidery(tmp_path / "volume", lambda stage, text: waits.append(stage), time_scale=0.05)
    result = {}

    def run():
        with JobDB.in_folder(data_dir) as own:
            result["end"] = run_machine_step(own, submitted, "embroider", machine, files=[design])

    t = threading.Thread(target=run)
    t.start()
    while machine.machine.state != "stitching":
        time.sleep(0.01)
    queue.cancel(db, submitted, reason="thread broke")
    t.join(timeout=10)
    assert result["end"] == "cancelled"
    assert machine.machine.state == "stopped" and machine.service.status.stage == "aborted"
    assert waits == ["delivered", "ready"]
    assert (tmp_path / "volume" / design.name).read_bytes() == design.read_bytes()


def test_simulate_the_whole_pipeline_sends_the_real_files(db, tmp_path):
    """All ten stages (short layout schedule), then the real cut/engrave G-code on the GRBL
    simulator and the real design.exp + design.inf on the mock embroidery machine."""
    from embroform.examples import write_example
    from embroform.pipeline import run_pipeline
    from jobs.devices import mock_embroidery
    from jobs.simulate import AutoOperator, simulate

    roots = tmp_path / "meshes"
    roots.mkdir()
    write_example("cone", roots / "cone.obj")

    def short_runner(mesh, out, params, **kw):
        quick = params.replace(layout={"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1})
        return run_pipeline(mesh, out, quick, **kw)

    operator = AutoOperator()
    volume = tmp_path / "volume"
    volume.mkdir()
    laser = mock_laser(time_scale=400.0)
    embroidery = mock_embroidery(volume, operator, time_scale=1600.0)
    try:
        sim = simulate(db, roots / "cone.obj", laser=laser, embroidery=embroidery, roots=[roots],
                       runner=short_runner, operator=operator)
    finally:
        laser.close()
    assert sim.state == "done" and sim.placeholders == []
    job = db.job(sim.job_id)
    assert job["state"] == "done"
    assert sorted(p.name for p in volume.iterdir()) == ["design.exp", "design.inf"]
    finished = {e["step"]: e["what"] for e in sim.timeline if e["kind"] == "step_finished"}
    assert "cut.gcode" in finished["laser_cut"] and "engrave.gcode" in finished["engrave"]
    assert "with design.inf" in finished["embroider"] and "1 colour stop" in finished["embroider"]
