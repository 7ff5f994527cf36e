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
