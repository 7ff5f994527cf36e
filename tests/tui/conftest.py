"""Fixtures of the dashboard tests: apps over the fake or the real job system."""

from __future__ import annotations

from collections.abc import Awaitable, Callable
from datetime import UTC

import pytest

from tui.app import DashboardApp
from tui.demo import demo_backend
from tui.fake import FakeBackend


async def wait_until(pilot, cond: Callable[[], bool], timeout: float = 10.0, what: str = "") -> None:
    """Let the app run until ``cond()`` holds (fails after ``timeout`` seconds)."""
    import time

    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what or cond}")
        await pilot.pause(0.02)


@pytest.fixture
def fake(tmp_path) -> FakeBackend:
    backend = FakeBackend(tmp_path, machine_s=0.4, compute_s=0.2)
    yield backend
    backend.close()


@pytest.fixture
def still_demo(tmp_path) -> FakeBackend:
    """The demo jobs with a fixed clock and no computing: the same screen every run."""
    backend = demo_backend(tmp_path, fixed_time=True, auto_compute=False)
    yield backend
    backend.close()


@pytest.fixture
def make_app() -> Callable[..., DashboardApp]:
    def make(backend, **kwargs) -> DashboardApp:
        kwargs.setdefault("poll_interval", 0.1)
        kwargs.setdefault("tz", UTC)
        return DashboardApp(backend, **kwargs)

    return make


Waiter = Callable[..., Awaitable[None]]


@pytest.fixture
def mesh_file(tmp_path):
    """A small closed mesh (the built-in pebble) in an allowed folder."""
    from embroform.examples import write_example

    folder = tmp_path / "meshes"
    folder.mkdir()
    path = folder / "pebble.obj"
    write_example("pebble", path)
    return path


@pytest.fixture
def make_real(tmp_path):
    """JobsBackend over a fresh database in tmp_path with the mock machines.

    Compute stops after the mesh stage (cheap), in one worker process.
    """
    from tui.adapters import JobsBackend, mock_machines

    made = []

    def make(*, time_scale: float = 40.0, workers: int = 1, step_lease_s: float = 15.0):
        data = tmp_path / "data"
        machines = mock_machines(data, time_scale=time_scale)
        backend = JobsBackend(data, machines, workers=workers, until="mesh", mesh_roots=[tmp_path],
                              worker_poll_s=0.1, step_lease_s=step_lease_s)
        made.append(backend)
        return backend

    yield make
    for backend in made:
        backend.close()
