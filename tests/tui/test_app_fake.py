"""The dashboard's own behaviour (quit, filters, palette, questions), over the in-memory fake.

The whole job, abort, lost link and restart are driven against the real job
database and mock machines in test_app_real.py.
"""

from __future__ import annotations

import pytest

from tests.tui.conftest import wait_until
from tui.screens.modals import ConfirmScreen, HelpScreen

pytestmark = pytest.mark.asyncio


async def started(pilot, app) -> None:
    await wait_until(pilot, lambda: app.started and app.snapshots > 0, what="first snapshot")


async def test_quit_asks_while_a_machine_runs_and_stopping_leaves_it_safe(still_demo, make_app) -> None:
    still_demo._dev("laser", state="Run", job_id=2, step="laser_cut", laser_off=False)
    app = make_app(still_demo)
    async with app.run_test(size=(80, 24)) as pilot:
        await started(pilot, app)
        await pilot.press("q")
        await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        assert "machine is running (laser)" in app.screen.question
        await pilot.press("n")
        await pilot.pause(0.1)
        assert app.is_running and not isinstance(app.screen, ConfirmScreen)
        await pilot.press("q")
        await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await wait_until(pilot, lambda: not app.is_running, what="the app to exit")
    assert still_demo._stop.is_set()  # close() was called: machines told to stop


async def test_quit_without_a_running_machine_does_not_ask(still_demo, make_app) -> None:
    app = make_app(still_demo)
    async with app.run_test(size=(80, 24)) as pilot:
        await started(pilot, app)
        await pilot.press("q")
        await wait_until(pilot, lambda: not app.is_running, what="the app to exit")


async def test_state_filter_priority_and_cancel(still_demo, make_app) -> None:
    app = make_app(still_demo)
    async with app.run_test(size=(80, 24)) as pilot:
        await started(pilot, app)
        await pilot.press("f")  # the first filter after 'all' is 'queued'
        await wait_until(pilot, lambda: app.state_filter == "queued" and len(app.jobs_seen) == 1)
        assert app.jobs_seen[0].name == "bunny"
        table = app.queue_pane.query_one("#queue-table")
        await wait_until(pilot, lambda: table.row_count == 1)
        await pilot.press("plus")
        await wait_until(pilot, lambda: still_demo.job(4).job.priority == 1, what="priority raised")
        await pilot.press("c")
        await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("n")
        await pilot.pause(0.1)
        assert still_demo.job(4).job.state == "queued"
        await pilot.press("c")
        await wait_until(pilot, lambda: isinstance(app.screen, ConfirmScreen))
        await pilot.press("y")
        await wait_until(pilot, lambda: still_demo.job(4).job.state == "cancelled")
        await wait_until(pilot, lambda: table.row_count == 0, what="the cancelled job filtered out")


async def test_refusals_are_shown_with_their_hint(still_demo, make_app) -> None:
    app = make_app(still_demo)
    async with app.run_test(size=(80, 24)) as pilot:
        await started(pilot, app)
        app.open_job(5)  # done: nothing to start
        await wait_until(pilot, lambda: app.detail is not None and app.detail.job.id == 5)
        app.call_backend("start", still_demo.run_step, 5, "wash")
        await wait_until(pilot, lambda: any(not ok for ok, _ in app.reports), what="an error shown")
        text = next(t for ok, t in app.reports if not ok)
        assert "not at 'wash'" in text and "Steps are done in order" in text


async def test_help_and_command_palette(still_demo, make_app) -> None:
    app = make_app(still_demo)
    async with app.run_test(size=(80, 24)) as pilot:
        await started(pilot, app)
        await pilot.press("question_mark")
        await wait_until(pilot, lambda: isinstance(app.screen, HelpScreen))
        await pilot.press("escape")
        await wait_until(pilot, lambda: not isinstance(app.screen, HelpScreen))
        titles = [c.title for c in app.get_system_commands(app.screen)]
        for title in ("Submit meshes", "Abort machine", "Continue machine", "Confirm step", "Log"):
            assert title in titles
        await pilot.press("ctrl+p")
        await pilot.pause(0.2)
        await pilot.press(*"devices")
        await pilot.pause(0.3)
        await pilot.press("enter")
        await wait_until(pilot, lambda: app.tabs.active == "devices", what="palette switched tab")
