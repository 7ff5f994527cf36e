"""Sample content for ``embroform dashboard --demo``, the snapshots and the docs' screenshot."""

from __future__ import annotations

from pathlib import Path

from .fake import FakeBackend

T0 = 1_800_000_000.0
"""A fixed time for repeatable screens (2027-01-15 08:00 UTC)."""


class FixedClock:
    """A clock that advances one second per call from ``start``."""

    def __init__(self, start: float = T0) -> None:
        self.t = start

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def demo_backend(data_dir: Path | str = ".", *, fixed_time: bool = False, machine_s: float = 20.0,
                 compute_s: float = 3.0, auto_compute: bool = True) -> FakeBackend:
    """A fake backend holding a few jobs in different states.

    Parameters
    ----------
    fixed_time : bool
        Stamp events from :class:`FixedClock` (for snapshots) instead of the wall clock.
    machine_s, compute_s : float
        Duration of a simulated machine run and of a simulated compute.
    auto_compute : bool
        Compute queued jobs once the dashboard starts (off for still screens).
    """
    fake = FakeBackend(data_dir, clock=FixedClock() if fixed_time else None,
                       machine_s=machine_s, compute_s=compute_s, auto_compute=auto_compute)
    fake.add_job("pebble", material="cotton", priority=2, state="embroider")
    fake.add_job("egg", material="felt", priority=1, state="ready", batch_id="b-0001")
    fake.add_job("cone", material="cotton", state="needs_attention", step="laser_cut", batch_id="b-0001")
    fake.add_job("bunny", material="leather", state="queued", batch_id="b-0001")
    fake.add_job("teapot", material="paper", state="done")
    return fake


def freeze_running(fake: FakeBackend) -> FakeBackend:
    """Show the machines mid-job: the laser cutting job 2, the embroidery machine at its colour stop."""
    fake._dev("laser", state="Run", position=(112.5, 40.25, 0.0), buffer_fill=0.62, progress=0.42,
              eta_s=125.0, job_id=2, step="laser_cut", laser_off=False,
              log=("job 2 laser_cut: started", "streaming 1834 lines"))
    fake._dev("embroidery", state="colour_stop", progress=0.5, eta_s=310.0, job_id=1, step="embroider",
              waiting_for="change the top thread to the tunnel thread and the bobbin to a regular bobbin",
              message="Colour stop: change the top thread to the tunnel thread and the bobbin to a regular "
                      "bobbin, then continue.", log=("job 1 embroider: started", "colour stop after block 1"))
    fake._set_step(1, "embroider", state="started", attempts=1, device="embroidery")
    return fake


def write_screenshot(path: Path | str, *, tab: str = "job", job: int | None = 1,
                     size: tuple[int, int] = (100, 30)) -> Path:
    """Save an SVG screenshot of the dashboard over the demo content (Textual's ``save_screenshot``).

    ``python -c "from tui.demo import write_screenshot; write_screenshot('docs/dashboard.svg')"``
    """
    import asyncio
    import tempfile
    import time
    from datetime import UTC

    from .app import DashboardApp

    path = Path(path).resolve()

    async def shoot() -> None:
        with tempfile.TemporaryDirectory() as tmp:
            fake = freeze_running(demo_backend(tmp, fixed_time=True, auto_compute=False))
            app = DashboardApp(fake, poll_interval=0.05, tz=UTC)
            async with app.run_test(size=size) as pilot:
                end = time.monotonic() + 20
                while not (app.started and app.snapshots) and time.monotonic() < end:
                    await pilot.pause(0.05)
                if job is not None:
                    app.open_job(job)
                    while (app.detail is None or app.detail.job.id != job) and time.monotonic() < end:
                        await pilot.pause(0.05)
                app.action_show_tab(tab)
                n = app.snapshots
                while app.snapshots < n + 2 and time.monotonic() < end:
                    await pilot.pause(0.05)
                await pilot.pause()
                app.save_screenshot(path.name, path=str(path.parent))
            fake.close()

    asyncio.run(shoot())
    return path
