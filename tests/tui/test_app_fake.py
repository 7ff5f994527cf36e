"""The dashboard driven like an operator, against the in-memory fake backend."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.tui.conftest import wait_until
from tui.screens.modals import ConfirmScreen, SubmitScreen

pytestmark = pytest.mark.asyncio


def job_state(backend, job_id: int) -> str:
    return backend.job(job_id).job.state


async def tick_all(pilot, app) -> None:
    checklist = app.job_pane.query_one("#checklist")
    checklist.focus()
    await pilot.pause()
    for i in range(len(checklist.items)):
        checklist.highlighted = i
        await pilot.press("space")
    assert checklist.ticked == set(range(len(checklist.items)))


async def test_whole_job_through_the_fake(fake, make_app, tmp_path: Path) -> None:
    mesh = tmp_path / "ball.obj"
    mesh.write_text("o ball\n")
    app = make_app(fake, start_dir=tmp_path)
    async with app.run_test(size=(80, 24)) as pilot:
        await wait_until(pilot, lambda: app.started, what="backend started")
        await pilot.press("n")
        await wait_until(pilot, lambda: isinstance(app.screen, SubmitScreen))
        app.screen.query_one("#path").value = str(mesh)
        await pilot.click("#ok")
        await wait_until(pilot, lambda: fake.jobs(), what="job submitted")
        job_id = fake.jobs()[0].id
        await wait_until(pilot, lambda: job_state(fake, job_id) == "ready", what="computed")
        await wait_until(pilot, lambda: app.queue_pane.selected_job_id() == job_id)
        await pilot.press("enter")
        await wait_until(pilot, lambda: app.detail is not None and app.detail.job.state == "ready")
        for step in ("laser_cut", "stabiliser", "engrave", "embroider", "wash"):
            await wait_until(pilot, lambda s=step: app.detail.current.name == s
                             and app.job_pane.query_one("#checklist").items, what=f"at {step}")
            await tick_all(pilot, app)
            if app.detail.current.kind == "machine":
                await pilot.press("s")
                await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
                await pilot.press("y")
                if step == "embroider":
                    await wait_until(pilot, lambda: any(d.state == "colour_stop" for d in app.devices_seen),
                                     what="colour stop")
                    banner = app.job_pane.query_one("#job-colour-stop")
                    assert banner.display and "bobbin" in str(banner.render())
                    await pilot.press("k")
                    await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
                    await pilot.press("y")
            else:
                await pilot.press("y")
            await wait_until(pilot, lambda s=step: app.detail.step(s).state == "done", what=f"{step} done")
        await wait_until(pilot, lambda: app.detail.job.state == "done")
        assert [s.state for s in fake.job(job_id).steps] == ["done"] * 6
        changes = [(e.step, e.to_state) for e in fake.events() if e.kind == "step_state"]
        assert ("embroider", "started") in changes and ("wash", "done") in changes

