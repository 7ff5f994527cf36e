"""SVG snapshots of every screen at 80×24 (and one larger), over the fixed demo content.

The demo backend has a fixed clock and does not compute, so each screen is the
same on every run. Update after a deliberate change with
``python -m pytest tests/tui/test_snapshots.py --snapshot-update`` and look at
the SVGs before committing them.
"""

from __future__ import annotations

from datetime import UTC
from pathlib import Path

import pytest

from tests.tui.conftest import wait_until
from tui.app import DashboardApp
from tui.demo import demo_backend
from tui.demo import freeze_running as running
from tui.screens.modals import SubmitScreen


@pytest.fixture
def demo(tmp_path):
    backend = demo_backend(tmp_path, fixed_time=True, auto_compute=False)
    yield backend
    backend.close()


def app_for(backend, *, job: int | None = None, tab: str = "queue", **kwargs) -> tuple[DashboardApp, object]:
    app = DashboardApp(backend, poll_interval=0.05, tz=UTC, **kwargs)

    async def ready(pilot) -> None:
        await wait_until(pilot, lambda: app.started and app.snapshots > 0, what="first snapshot")
        if job is not None:
            app.open_job(job)
            await wait_until(pilot, lambda: app.detail is not None and app.detail.job.id == job)
        app.action_show_tab(tab)
        n = app.snapshots
        await wait_until(pilot, lambda: app.snapshots > n + 1, what="a quiet poll")
        await pilot.pause()

    return app, ready


def test_queue(snap_compare, demo) -> None:
    app, ready = app_for(demo)
    assert snap_compare(app, run_before=ready)


def test_job_step_guide_with_the_preview(snap_compare, demo) -> None:
    app, ready = app_for(demo, job=2, tab="job")
    assert snap_compare(app, run_before=ready)


def test_job_needing_attention(snap_compare, demo) -> None:
    app, ready = app_for(demo, job=3, tab="job")
    assert snap_compare(app, run_before=ready)


def test_job_at_the_colour_stop(snap_compare, demo) -> None:
    app, ready = app_for(running(demo), job=1, tab="job")
    assert snap_compare(app, run_before=ready)


def test_devices_running(snap_compare, demo) -> None:
    app, ready = app_for(running(demo), tab="devices")
    assert snap_compare(app, run_before=ready)


def test_devices_after_a_lost_link(snap_compare, demo) -> None:
    demo.disconnect("laser")
    app, ready = app_for(demo, tab="devices")
    assert snap_compare(app, run_before=ready)


def test_log(snap_compare, demo) -> None:
    app, ready = app_for(demo, tab="log")
    assert snap_compare(app, run_before=ready)


def test_help(snap_compare, demo) -> None:
    app, ready = app_for(demo)
    assert snap_compare(app, press=["question_mark"], run_before=ready)


def test_abort_asks_first(snap_compare, demo) -> None:
    app, ready = app_for(running(demo), tab="devices")
    assert snap_compare(app, press=["a"], run_before=ready)


def test_quit_asks_first_while_a_machine_runs(snap_compare, demo) -> None:
    app, ready = app_for(running(demo))
    assert snap_compare(app, press=["q"], run_before=ready)


def test_job_screen_scales_up(snap_compare, demo) -> None:
    app, ready = app_for(demo, job=2, tab="job")
    assert snap_compare(app, run_before=ready, terminal_size=(120, 36))


def test_submit_dialog_with_the_file_picker(snap_compare, demo, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # the picker shows the folder's name as given: keep it relative
    (tmp_path / "meshes" / "batch-1").mkdir(parents=True)
    for name in ("bunny.off", "pebble.obj", "notes.txt", "batch-1/cone.stl"):
        (tmp_path / "meshes" / name).write_text("")
    app, ready = app_for(demo, start_dir=Path("meshes"))

    async def open_dialog(pilot) -> None:
        await ready(pilot)
        await pilot.press("n")
        await wait_until(pilot, lambda: isinstance(app.screen, SubmitScreen))
        tree = app.screen.query_one("#tree")
        await wait_until(pilot, lambda: len(tree.root.children) == 3, what="the folder listed")
        await pilot.pause()

    assert snap_compare(app, run_before=open_dialog)


def test_devices_of_a_station(snap_compare, tmp_path, monkeypatch) -> None:
    """``dashboard --station S``: the station's laser (the GRBL simulator on a real pseudo-terminal)
    and its embroidery volume (a folder), connected and idle."""
    from controller.mock import GrblSimulator
    from jobs import stations
    from jobs.db import JobDB
    from tui.adapters import open_backend

    monkeypatch.setattr("tui.machines._log_line", lambda text: "12:00:00 " + text)
    sim = GrblSimulator(baud=None)
    port = sim.attach_pty()
    (tmp_path / "stick").mkdir()
    with JobDB.in_folder(tmp_path / "data") as db:
        stations.add_station(db, stations.Station("bench-1", port, 115200, str(tmp_path / "stick"),
                                                  "bernina-jumbo", "felt"))
    backend = open_backend(tmp_path / "data", mock=False, workers=0, station="bench-1")
    try:
        app, ready = app_for(backend, tab="devices")
        assert snap_compare(app, run_before=ready)
    finally:
        backend.close()
        sim.stop()
