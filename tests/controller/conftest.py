"""Fixtures for the controller tests: simulators, drivers and small jobs.

Motion runs in scaled time (``time_scale``) and most links are unpaced, so the
tests are quick; the pseudo-terminal tests use the real SerialTransport.
"""

from __future__ import annotations

import time

import pytest

from controller.grbl.driver import GrblDriver
from controller.grbl.program import Program, prepare
from controller.mock import GrblSimulator
from controller.transports import SerialTransport

FAST = dict(banner_timeout=0.4, poll_interval=0.05, stall_timeout=1.0, reply_timeout=2.0, hold_timeout=0.5)


def until(predicate, timeout: float = 3.0) -> bool:
    """Poll ``predicate`` until it holds (``True``) or ``timeout`` passes (``False``)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return bool(predicate())


def job_text(n: int = 100, *, feed: float = 3000.0, power: float = 500.0, step: float = 2.0) -> str:
    """A laser job of ``n`` short G1 moves in a zig-zag, laser on (M4)."""
    lines = ["G90 G21 ; absolute, mm", f"M4 S{power:g}", "G0 X0 Y0"]
    for i in range(n):
        x = (i % 20) * step
        y = (i // 20) * step + (step / 2 if i % 2 else 0.0)
        lines.append(f"G1 X{x:.3f} Y{y:.3f} F{feed:g}")
    lines.append("M5")
    return "\n".join(lines) + "\n"


def job(n: int = 100, **kwargs) -> Program:
    return prepare(job_text(n, **kwargs), name="test.gcode")


@pytest.fixture
def make_sim():
    sims: list[GrblSimulator] = []

    def make(**kwargs) -> GrblSimulator:
        kwargs.setdefault("time_scale", 50.0)
        sim = GrblSimulator(**kwargs)
        sims.append(sim)
        return sim

    yield make
    for sim in sims:
        sim.stop()


@pytest.fixture
def make_driver(make_sim):
    drivers: list[GrblDriver] = []

    def make(sim: GrblSimulator | None = None, *, pty: bool = False, connect: bool = True, **options):
        sim = sim or make_sim()
        transport = SerialTransport(sim.attach_pty()) if pty else sim.attach_pipe()
        opts = dict(FAST)
        opts.update(options)
        driver = GrblDriver(transport, **opts)
        drivers.append(driver)
        if connect:
            driver.connect()
        return driver, sim

    yield make
    for driver in drivers:
        driver.close()
