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
