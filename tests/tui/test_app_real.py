"""The dashboard driven like an operator against the real job database and the mock machines.

The job database is a fresh one in ``tmp_path``; compute runs in a real
``embroform worker`` process (stopping after the mesh stage to stay quick);
the laser is controller's GRBL simulator behind the real ``LaserService``.
"""

from __future__ import annotations

import pytest

from jobs import steps
from jobs.db import JobDB
from tests.tui.conftest import wait_until
from tui.screens.modals import ConfirmScreen, SubmitScreen

pytestmark = pytest.mark.asyncio


def laser_of(backend):
    return backend.machines["laser"]


async def answer_yes(pilot, app) -> None:
    await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen), what="a question")
    await pilot.press("y")
    await wait_until(pilot, lambda: not isinstance(app.screen, ConfirmScreen), what="the question to close")


async def tick_all(pilot, app) -> None:
    checklist = app.job_pane.query_one("#checklist")
    checklist.focus()
    await pilot.pause()
    for i in range(len(checklist.items)):
        checklist.highlighted = i
        await pilot.press("space")


async def submit_and_open(pilot, app, backend, mesh) -> int:
    await wait_until(pilot, lambda: app.started, what="backend started")
    await pilot.press("n")
    await wait_until(pilot, lambda: isinstance(app.screen, SubmitScreen))
    app.screen.query_one("#path").value = str(mesh)
    await pilot.click("#ok")
    await wait_until(pilot, lambda: backend.jobs(), what="job submitted")
    job_id = backend.jobs()[0].id
    await wait_until(pilot, lambda: backend.job(job_id).job.state == "ready", timeout=30, what="computed")
    await wait_until(pilot, lambda: app.queue_pane.selected_job_id() == job_id)
    app.queue_pane.query_one("#queue-table").focus()
    await pilot.press("enter")
    await wait_until(pilot, lambda: app.detail is not None and app.detail.job.state == "ready")
    return job_id


def ready_job(backend, mesh) -> int:
    """Submit ``mesh`` and compute it right here (jobs' own worker loop, in process, one job)."""
    from jobs.worker import work

    (job_id,) = backend.submit([mesh], "cotton", "bernina-jumbo")
    work(backend.data_dir, burst=True, max_jobs=1)
    assert backend.job(job_id).job.state == "ready"
    return job_id


async def open_ready(pilot, app, job_id: int) -> None:
    await wait_until(pilot, lambda: app.started and app.jobs_seen, what="jobs shown")
    app.open_job(job_id)
    await wait_until(pilot, lambda: app.detail is not None and app.detail.job.state == "ready")


async def start_cutting(pilot, app, backend, job_id: int):
    """Open a ready job, start its laser cut and wait until the simulated laser fires; returns the simulator."""
    await open_ready(pilot, app, job_id)
    await pilot.press("s")
    await answer_yes(pilot, app)
    sim = laser_of(backend).simulator
    await wait_until(pilot, lambda: sim.laser_on, what="the laser firing")
    return sim


async def drive_to_done(pilot, app) -> list[str]:
    """Walk the open job through every physical step with keys; returns the embroidery waits seen."""
    seen: list[str] = []
    for step in ("laser_cut", "stabiliser", "engrave", "embroider", "wash"):
        await wait_until(pilot, lambda s=step: app.detail.current.name == s
                         and app.job_pane.query_one("#checklist").items, what=f"at {step}")
        await tick_all(pilot, app)
        if app.detail.current.kind == "machine":
            await pilot.press("s")
            await answer_yes(pilot, app)
            if step == "embroider":
                # The session waits for the operator: hoop and calibration, start, the colour
                # stop (thread and bobbin), completion; each is shown and continued with k.
                while app.detail.step("embroider").state != "done":
                    await wait_until(pilot, lambda: app.detail.step("embroider").state == "done"
                                     or any(d.waiting_for for d in app.devices_seen), timeout=20,
                                     what="the embroidery machine to wait or finish")
                    dev = next((d for d in app.devices_seen if d.waiting_for), None)
                    if dev is None:
                        break
                    seen.append(dev.state)
                    banner = str(app.job_pane.query_one("#job-colour-stop").render())
                    if dev.state == "colour_stop":
                        assert "COLOUR STOP" in banner and "bobbin" in banner
                    elif "colour change" in dev.waiting_for:  # a machine that reports nothing
                        assert "bobbin" in banner and "10 cm" in banner
                    await pilot.press("k")
                    await answer_yes(pilot, app)
                    await wait_until(pilot, lambda d=dev: not any(
                        e.waiting_for == d.waiting_for for e in app.devices_seen), what="went on")
        else:
            await pilot.press("y")
        await wait_until(pilot, lambda s=step: app.detail.step(s).state == "done", timeout=30,
                         what=f"{step} done")
    await wait_until(pilot, lambda: app.detail.job.state == "done")
    return seen


async def test_whole_job_submit_to_done_with_the_colour_stop(make_real, make_app, mesh_file, tmp_path) -> None:
    backend = make_real()
    app = make_app(backend, start_dir=tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        job_id = await submit_and_open(pilot, app, backend, mesh_file)
        assert await drive_to_done(pilot, app) == ["delivered", "ready", "colour_stop", "finished"]
    with JobDB.in_folder(backend.data_dir) as db:
        kinds = [(e["kind"], e["step"]) for e in db.events(job_id)]
        assert ("step_finished", "laser_cut") in kinds and ("step_finished", "embroider") in kinds
        embroidered = next(e for e in db.events(job_id) if e["kind"] == "step_finished" and e["step"] == "embroider")
        assert "1 colour stop" in embroidered["detail"]["message"]
        assert ("step_confirmed", "wash") in kinds
        confirmed = [e for e in db.events(job_id) if e["kind"] == "step_confirmed" and e["step"] == "wash"]
        wash_lines = db.step(job_id, "wash")["instructions"]["checklist"]
        assert confirmed[0]["detail"]["ticked"] == list(range(len(wash_lines)))
    sim = laser_of(backend).simulator
    assert len([line for line in sim.received_lines if line.startswith("G1")]) >= 8  # two jobs streamed
    assert not sim.laser_on


async def test_abort_asks_says_the_laser_is_off_and_the_step_waits_for_redo(make_real, make_app, mesh_file,
                                                                            tmp_path) -> None:
    backend = make_real(time_scale=0.5, workers=0)  # the stand-in square takes ~16 s: time to abort
    job_id = ready_job(backend, mesh_file)
    app = make_app(backend, start_dir=tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        sim = await start_cutting(pilot, app, backend, job_id)
        await pilot.press("3")
        await wait_until(pilot, lambda: app.tabs.active == "devices")
        await pilot.press("a")
        await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        assert "laser is switched off" in str(app.screen.question)
        await pilot.press("n")  # the first answer is no: nothing happens
        await pilot.pause(0.2)
        assert sim.laser_on and backend.job(job_id).job.state == "laser_cut"
        await pilot.press("a")
        await answer_yes(pilot, app)
        await wait_until(pilot, lambda: any("The laser is off" in t for ok, t in app.reports), what="laser off")
        assert not sim.laser_on
        await wait_until(pilot, lambda: backend.job(job_id).job.state == "needs_attention")
        await pilot.press("2")
        await wait_until(pilot, lambda: app.detail.job.state == "needs_attention")
        assert "NEEDS ATTENTION" in str(app.job_pane.query_one("#job-attention").render())
        await pilot.press("r")
        await answer_yes(pilot, app)
        await wait_until(pilot, lambda: app.detail.step("laser_cut").state == "pending", what="redo")
        assert backend.job(job_id).job.state == "laser_cut"


async def test_a_lost_laser_link_is_shown_and_the_step_is_not_resent(make_real, make_app, mesh_file,
                                                                     tmp_path) -> None:
    backend = make_real(time_scale=0.5, workers=0)
    job_id = ready_job(backend, mesh_file)
    app = make_app(backend, start_dir=tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        sim = await start_cutting(pilot, app, backend, job_id)
        sent = len(sim.received_lines)
        sim.disconnect()
        await wait_until(pilot, lambda: any("disconnected" in t for ok, t in app.reports if not ok),
                         what="the operator told")
        await wait_until(pilot, lambda: backend.job(job_id).job.state == "needs_attention")
        await pilot.press("3")
        await wait_until(pilot, lambda: app.tabs.active == "devices")
        panel = app.devices_pane.query_one("#dev-laser")
        assert "DISCONNECTED" in str(panel.query_one(".device-status").render())
        assert panel.has_class("-disconnected")
        assert "lost" in str(panel.query_one(".device-message").render()).lower()
        await pilot.pause(0.5)
        assert len(sim.received_lines) == sent  # nothing resent
        assert "needs_attention" in backend.job(job_id).steps[1].state


async def test_restart_shows_a_step_the_dead_dashboard_left_started_as_needs_attention(
        make_real, make_app, mesh_file, tmp_path) -> None:
    first = make_real(workers=0)
    job_id = ready_job(first, mesh_file)
    # The dashboard that drove the laser dies right after recording the step as started;
    # the new one starts before the dead one's lease has run out.
    steps.start_step(first.db, job_id, "laser_cut", operator="dashboard", lease_s=1.5)
    first.close()
    second = make_real(workers=0)
    app = make_app(second, start_dir=tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_until(pilot, lambda: app.started and app.jobs_seen, what="jobs shown")
        assert app.jobs_seen[0].state == "laser_cut"  # still held by the dead process's lease
        await wait_until(pilot, lambda: app.jobs_seen[0].state == "needs_attention", timeout=8,
                         what="the expired step flagged")
        app.open_job(job_id)
        await wait_until(pilot, lambda: app.detail is not None)
        banner = str(app.job_pane.query_one("#job-attention").render())
        assert "never resent" in banner and "Confirm" in banner
        assert app.job_pane.query_one("#confirm").display and app.job_pane.query_one("#redo").display
        await pilot.press("y")
        await answer_yes(pilot, app)  # the checklist was not ticked: asked first
        await wait_until(pilot, lambda: app.detail.step("laser_cut").state == "done", what="confirmed")
        assert app.detail.current.name == "stabiliser"


async def test_submit_dialog_takes_the_options_of_run(make_real, make_app, mesh_file) -> None:
    backend = make_real()
    app = make_app(backend)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_until(pilot, lambda: app.started, what="backend started")
        await pilot.press("n")
        await wait_until(pilot, lambda: isinstance(app.screen, SubmitScreen))
        app.screen.query_one("#path").value = str(mesh_file)
        app.screen.query_one("#options").value = "--criteria top10 --size-mm 80 --set nonsense"
        await pilot.click("#ok")
        await pilot.pause()
        assert isinstance(app.screen, SubmitScreen)
        assert "is not GROUP.KEY=VALUE" in str(app.screen.query_one("#submit-error").render())
        app.screen.query_one("#options").value = "--criteria top10 --size-mm 80 --set layout.anneal_max_iter=50"
        # a button ignores clicks while it shows its press (Textual's active effect, 0.2 s): click again after it
        ok = app.screen.query_one("#ok")
        await wait_until(pilot, lambda: not ok.has_class("-active"), what="the Submit button to come up again")
        await pilot.click("#ok")
        await wait_until(pilot, lambda: backend.jobs(), what="job submitted")
    with JobDB.in_folder(backend.data_dir) as db:
        params = db.jobs()[0]["params"]
    assert (params["criteria"], params["size_mm"], params["set"]) == ("top10", 80.0, ["layout.anneal_max_iter=50"])


async def test_a_station_s_real_laser_and_volume_driven_to_done(make_app, tmp_path, monkeypatch) -> None:
    """``dashboard --station``: the laser is the GRBL simulator on a real pseudo-terminal, opened by
    its name through the real serial transport; the embroidery volume is a folder."""
    from controller.grbl.program import load
    from controller.mock import GrblSimulator
    from embroform.examples import write_example
    from jobs import queue, stations
    from tests.jobs.test_station_steps import streamed_whole
    from tui.adapters import open_backend
    from tui.cli import main

    sim = GrblSimulator(baud=None, time_scale=200.0)
    port = sim.attach_pty()
    data, stick = tmp_path / "data", tmp_path / "stick"
    stick.mkdir()
    mesh = tmp_path / "pebble.obj"
    write_example("pebble", mesh)
    with JobDB.in_folder(data) as db:
        stations.add_station(db, stations.Station("S", port, 115200, str(stick), "bernina-jumbo", "felt"))
        job_id = queue.submit(db, [mesh], roots=[tmp_path], recipe={
            "set": ["layout.spanning_trees=3", "layout.anneal_max_iter=300"]}).job_ids[0]
    assert main(["--data-dir", str(data), "-q", "worker", "--burst"]) == 0
    backend = open_backend(data, mock=False, workers=0, station="S")
    app = make_app(backend)
    try:
        async with app.run_test(size=(80, 24)) as pilot:
            await open_ready(pilot, app, job_id)
            seen = await drive_to_done(pilot, app)
            await pilot.press("3")
            await wait_until(pilot, lambda: app.query("#dev-S-laser") and app.query("#dev-S-embroidery"),
                             what="the station's machines on the Devices screen")
        assert seen == ["delivered", "ready", "stitching", "stitching"]
    finally:
        backend.close()
        sim.stop()
    out = data / JobDB.in_folder(data).job(job_id)["folder"] / "out"
    for name in ("cut.gcode", "engrave.gcode"):
        lines = [line.text for line in load(out / name).lines]
        assert streamed_whole(sim.received_lines, lines) == 2, name  # the check pass, then the job
    assert not sim.laser_on
    assert (stick / "design.exp").read_bytes() == (out / "design.exp").read_bytes()
