"""The step machine: legal order, refused skips and going back, redo, confirm, audit events."""

from __future__ import annotations

import pytest

from jobs import queue, states, steps
from jobs.errors import TransitionError
from jobs.machine import run_machine_step
from jobs.states import PHYSICAL_STEPS, JobState, StepName
from tests.jobs.jobfakes import FakeMachine, computed

BACKENDS = ("sqlite", "postgresql")


def test_state_table_forward_and_back():
    assert states.allowed("queued", "computing")
    assert states.allowed("ready", "laser_cut")
    assert states.allowed("wash", "done")
    assert not states.allowed("ready", "engrave")  # skipping
    assert not states.allowed("laser_cut", "engrave")
    assert not states.allowed("engrave", "laser_cut")  # back without redo
    assert states.allowed("engrave", "laser_cut", redo=True)
    assert not states.allowed("laser_cut", "engrave", redo=True)  # redo never skips ahead
    assert not states.allowed("done", "laser_cut", redo=True)  # terminal
    assert not states.allowed("cancelled", "queued", redo=True)
    assert states.allowed("needs_attention", "embroider")
    assert states.allowed("failed", "queued")
    with pytest.raises(TransitionError, match="redo"):
        states.check("stabiliser", "laser_cut", job_id=3)


def _walk(db, job_id, until=None):
    for step in PHYSICAL_STEPS:
        steps.start_step(db, job_id, step, operator="ana")
        steps.confirm(db, job_id, step, operator="ana")
        if step == until:
            return


def test_full_walk_records_one_event_per_transition(db, submitted):
    computed(db, submitted)
    assert db.job(submitted)["state"] == "ready"
    before = len(db.events(submitted))
    _walk(db, submitted)
    job = db.job(submitted)
    assert job["state"] == JobState.DONE and job["finished_at"]
    assert [s["state"] for s in db.steps(submitted)] == ["done"] * 6
    kinds = [e["kind"] for e in db.events(submitted)[before:]]
    assert kinds == ["step_started", "step_confirmed"] * 5
    assert all(s["operator"] == "ana" for s in db.steps(submitted)[1:])


def test_instructions_carry_material_settings(db, submitted):
    computed(db, submitted)
    by = {s["name"]: s["instructions"] for s in db.steps(submitted)}
    felt = db.material("felt")
    assert by["laser_cut"]["settings"]["cut"] == felt["cut"]
    assert by["engrave"]["settings"]["engrave"]["power_pct"] == 2.0
    assert dict(by["stabiliser"]["settings_text"])["Stabiliser"].endswith("layer 1 of 2, on top of the sheet")
    assert "layer 2 of 2, beneath the sheet" in dict(by["engrave"]["settings_text"])["Stabiliser"]
    assert dict(by["laser_cut"]["settings_text"])["Laser cut"].startswith(f"{felt['cut']['power_pct']:g} % power")
    assert all("{" not in value for s in by.values() for _label, value in s.get("settings_text", []))
    text = " ".join(by["embroider"]["checklist"]).lower()
    assert "engraved centre cross" in text and "colour stop" in text and "bobbin" in text
    assert "bobbin" in " ".join(by["wash"]["checklist"]) and "stabiliser" in by["wash"]["summary"]
    for step in ("laser_cut", "stabiliser", "engrave", "embroider", "wash"):
        assert by[step]["settings"]["material"]["key"] == "felt"
        assert by[step]["settings"]["material"]["bending_rigidity_mN_m"] == felt["bending_rigidity_mN_m"]


def test_material_edit_reaches_instructions_of_later_jobs(db, meshes):
    db.update_material("felt", cut={"power_pct": 51.0, "speed_mm_min": 700.0, "speed_pct": 25.0,
                                    "passes": 1, "frequency_hz": 1000.0})
    job = queue.submit(db, [meshes / "ball.obj"], roots=[meshes]).job_ids[0]
    assert db.step(job, "laser_cut")["instructions"]["settings"]["cut"]["power_pct"] == 51.0
    assert any(e["kind"] == "material_edited" for e in db.events())
    # and the pipeline's laser files are made with the edited setting
    from jobs.worker import job_params

    params = job_params(db, db.job(job))
    assert params.material == "felt" and params.material_preset.cut.power_pct == 51.0
    assert params.material_preset.cut.speed_mm_min == 700.0


@pytest.mark.parametrize("bad", [StepName.STABILISER, StepName.ENGRAVE, StepName.WASH])
def test_skipping_a_step_is_refused(db, submitted, bad):
    computed(db, submitted)
    with pytest.raises(TransitionError):
        steps.start_step(db, submitted, bad)
    assert db.job(submitted)["state"] == "ready"


def test_physical_step_before_compute_is_refused(db, submitted):
    with pytest.raises(TransitionError):
        steps.start_step(db, submitted, "laser_cut")


def test_started_step_is_not_started_again_and_next_needs_it_done(db, submitted):
    computed(db, submitted)
    steps.start_step(db, submitted, "laser_cut")
    with pytest.raises(TransitionError, match="never sent twice"):
        steps.start_step(db, submitted, "laser_cut")
    with pytest.raises(TransitionError):
        steps.start_step(db, submitted, "stabiliser")
    with pytest.raises(TransitionError):
        steps.confirm(db, submitted, "stabiliser")


def test_going_back_needs_redo_and_resets_later_steps(db, submitted):
    computed(db, submitted)
    _walk(db, submitted, until=StepName.ENGRAVE)
    with pytest.raises(TransitionError):
        steps.start_step(db, submitted, "laser_cut")
    steps.redo(db, submitted, "stabiliser", operator="ana", note="layer wrinkled")
    by = {s["name"]: s for s in db.steps(submitted)}
    assert db.job(submitted)["state"] == "stabiliser"
    assert by["laser_cut"]["state"] == "done"
    assert by["stabiliser"]["state"] == by["engrave"]["state"] == "pending"
    steps.start_step(db, submitted, "stabiliser")
    assert db.step(submitted, "stabiliser")["attempts"] == 2
    with pytest.raises(TransitionError, match="nothing to redo"):
        steps.redo(db, submitted, "wash")


def test_redo_compute_requeues(db, submitted):
    computed(db, submitted)
    steps.redo(db, submitted, "compute", operator="ana")
    assert db.job(submitted)["state"] == "queued"


def test_cancelled_is_terminal(db, submitted):
    queue.cancel(db, submitted, reason="customer changed mind")
    with pytest.raises(TransitionError):
        queue.cancel(db, submitted)
    with pytest.raises(TransitionError):
        queue.requeue(db, submitted)
    assert queue.claim(db, "w") is None


def test_events_are_append_only(db, submitted):
    with pytest.raises(db.backend.errors, match="append-only"):
        db.conn.execute("UPDATE events SET kind = 'x'")
    with pytest.raises(db.backend.errors, match="append-only"):
        db.conn.execute("DELETE FROM events")


def test_machine_fault_needs_attention_and_is_not_resent(db, submitted, tmp_path):
    computed(db, submitted)
    laser = FakeMachine("laser", tmp_path / "laser.log", fault="ALARM:3 reset while in motion")
    assert run_machine_step(db, submitted, "laser_cut", laser) == "needs_attention"
    assert db.job(submitted)["state"] == "needs_attention"
    assert "ALARM:3" in db.step(submitted, "laser_cut")["message"]
    with pytest.raises(TransitionError):
        run_machine_step(db, submitted, "laser_cut", FakeMachine("laser", tmp_path / "laser.log"))
    assert len(laser.sends()) == 1
    steps.redo(db, submitted, "laser_cut", operator="ana", note="new sheet")
    assert run_machine_step(db, submitted, "laser_cut", FakeMachine("laser", tmp_path / "laser.log")) == "done"
    assert len(laser.sends()) == 2
    assert db.job(submitted)["state"] == "laser_cut"
    assert db.step(submitted, "laser_cut")["device_id"] == db.devices()[0]["id"]


def test_machine_step_needs_the_right_machine(db, submitted, tmp_path):
    computed(db, submitted)
    with pytest.raises(TransitionError, match="laser"):
        run_machine_step(db, submitted, "laser_cut", FakeMachine("embroidery", tmp_path / "x.log"))
    with pytest.raises(TransitionError, match="by hand"):
        run_machine_step(db, submitted, "stabiliser", FakeMachine("laser", tmp_path / "x.log"))


def test_notes_are_kept(db, submitted):
    steps.add_note(db, submitted, "laser_cut", "sheet slightly warped", operator="ana")
    steps.add_note(db, submitted, "laser_cut", "used weights", operator="ana")
    assert db.step(submitted, "laser_cut")["note"] == "sheet slightly warped\nused weights"


def test_cancel_aborts_a_running_machine_step(db, submitted, tmp_path, data_dir):
    import threading
    import time


    computed(db, submitted)
    machine = FakeMachine("laser", tmp_path / "laser.log", seconds=30.0)
    result = {}

    def run():
        with db.reopen() as own:
            result["end"] = run_machine_step(own, submitted, "laser_cut", machine)

    t = threading.Thread(target=run)
    t0 = time.monotonic()
    t.start()
    while not machine.sends():
        time.sleep(0.01)
    queue.cancel(db, submitted, reason="stop")
    t.join(timeout=10)
    assert result["end"] == "cancelled" and time.monotonic() - t0 < 5
    assert db.step(submitted, "laser_cut")["state"] == "cancelled"
    assert len(machine.sends()) == 1


def test_confirm_records_ticked_items(db, submitted):
    computed(db, submitted)
    steps.start_step(db, submitted, "laser_cut")
    steps.confirm(db, submitted, "laser_cut", operator="ana", ticked=[0, 2])
    ev = db.events(submitted)[-1]
    assert ev["kind"] == "step_confirmed" and ev["detail"]["ticked"] == [0, 2] and ev["detail"]["was"] == "started"


def test_step_is_on_disk_as_started_before_the_machine_gets_anything(db, submitted, data_dir, tmp_path):

    computed(db, submitted)
    seen = {}

    class Watching(FakeMachine):
        def run(self, step, files, settings, progress, cancel):
            with db.reopen() as other:  # another connection sees only committed data
                row = other.step(submitted, step)
                seen["state"], seen["attempts"] = row["state"], row["attempts"]
            return super().run(step, files, settings, progress, cancel)

    assert run_machine_step(db, submitted, "laser_cut", Watching("laser", tmp_path / "l.log")) == "done"
    assert seen == {"state": "started", "attempts": 1}
