"""Every abort reaches the machine: feed hold, then soft reset, answered, before "the laser is off".

These run the real path: :class:`SerialTransport` opened by port name on a
real pseudo-terminal, the GRBL simulator on the other end, nothing replaced
inside the driver; the command-line tests run ``embroform laser stream`` as a
separate process and signal it. Figures (signal to ``!`` and to Ctrl-X, as
the simulator saw them) are printed; the asserts keep a margin for a loaded
two-core machine.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from controller.errors import DeviceStalled
from controller.grbl.codes import Realtime
from controller.grbl.program import prepare
from controller.laser import LaserService
from controller.mock import GrblFaults
from controller.status import JobState
from controller.transports import PseudoTerminal, SerialTransport
from tui.cli import main

from .conftest import FAST, job, job_text, until

MARGIN_S = 0.5
"""Longest accepted delay from the signal (or abort call) to the feed hold on the wire."""


def _after(sim, t0: float) -> list[tuple[float, int]]:
    return [(t, b) for t, b in sim.realtime_log if t >= t0 and b in (Realtime.HOLD, Realtime.RESET)]


def _hold_then_reset(sim, t0: float, label: str) -> tuple[float, float]:
    """The first ``!`` and the first Ctrl-X after ``t0``, in that order; returns their delays."""
    log = _after(sim, t0)
    hold = next((t for t, b in log if b == Realtime.HOLD), None)
    reset = next((t for t, b in log if b == Realtime.RESET), None)
    assert hold is not None and reset is not None, f"realtime bytes after {label}: {log}"
    assert hold <= reset
    print(f"\n{label}: '!' after {1000 * (hold - t0):.1f} ms, Ctrl-X after {1000 * (reset - t0):.1f} ms")
    return hold - t0, reset - t0


def _laser_left_off(sim) -> None:
    assert not sim.laser_on
    assert sim.planner_blocks == 0
    assert sim.resets >= 1


def _stream_cli(sim, tmp_path, lines: int = 2000) -> subprocess.Popen:
    path = tmp_path / "long.gcode"
    path.write_text(job_text(lines, feed=1200.0))
    port = sim.attach_pty()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tui", "laser", "stream", str(path), "--port", port],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )
    started = until(lambda: len(sim.received_lines) > 40 and sim.state == "Run", timeout=30.0)
    if not started:
        proc.kill()
        pytest.fail(f"the job did not start: {proc.communicate()}")
    return proc


def _exit_of(proc: subprocess.Popen, sim) -> tuple[int, str, bool]:
    """Wait for the process; the exit code, its stderr, and whether the laser was off when it exited."""
    deadline = time.monotonic() + 30.0
    while proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.002)
    off_at_exit = not sim.laser_on and sim.resets >= 1
    _, err = proc.communicate(timeout=10)
    return proc.returncode, err, off_at_exit


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_laser_stream_holds_resets_and_confirms(make_sim, tmp_path, sig):
    sim = make_sim(baud=115200, time_scale=1.0)
    proc = _stream_cli(sim, tmp_path)
    assert sim.laser_on
    t0 = time.monotonic()
    proc.send_signal(sig)
    code, err, off_at_exit = _exit_of(proc, sim)
    hold, _ = _hold_then_reset(sim, t0, sig.name)
    assert hold < MARGIN_S
    _laser_left_off(sim)
    assert off_at_exit  # it exited only after GRBL had reset
    assert code == 130
    assert "the laser is off" in err and "ALARM:3" in err


def test_a_second_ctrl_c_does_not_skip_the_reset(make_sim, tmp_path):
    sim = make_sim(baud=115200, time_scale=1.0)
    proc = _stream_cli(sim, tmp_path)
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    time.sleep(0.003)
    proc.send_signal(signal.SIGINT)
    code, err, off_at_exit = _exit_of(proc, sim)
    _hold_then_reset(sim, t0, "SIGINT twice")
    _laser_left_off(sim)
    assert off_at_exit and code == 130 and "the laser is off" in err


def test_the_port_vanishing_mid_job_is_reported_as_not_confirmed(make_sim, tmp_path):
    sim = make_sim(baud=115200, time_scale=1.0)
    proc = _stream_cli(sim, tmp_path)
    sim.disconnect()  # closes the pseudo-terminal's master: the port is gone
    code, err, _ = _exit_of(proc, sim)
    assert code == 3
    assert "could NOT confirm the laser off" in err and "NOW" in err
    assert "the laser is off" not in err


@pytest.fixture
def pty_service(make_sim):
    made = []

    def make(sim, **options):
        svc = LaserService(SerialTransport(sim.attach_pty()), driver_options=dict(FAST, **options))
        made.append(svc)
        return svc

    yield make
    for svc in made:
        svc.close()


def test_laser_service_abort_over_a_pty(make_sim, pty_service):
    sim = make_sim(baud=115200, time_scale=1.0)
    svc = pty_service(sim)
    svc.start(job(2000, feed=1200.0))
    assert until(lambda: svc.status.lines_acked > 20 and sim.laser_on, timeout=10.0)
    t0 = time.monotonic()
    svc.abort()
    final = svc.wait(10.0)
    hold, _ = _hold_then_reset(sim, t0, "LaserService.abort")
    assert hold < MARGIN_S
    assert final.job is JobState.ABORTED and final.laser_off is True and final.machine == "Alarm"
    assert svc.result.halt.held and svc.result.halt.alarm == 3
    _laser_left_off(sim)


def test_an_abort_while_homing_ends_the_cycle_with_the_same_halt(make_sim, pty_service):
    sim = make_sim(settings={22: 1}, time_scale=0.25)  # homing takes 4 s
    svc = pty_service(sim)
    svc.start(job(5), home=True)
    assert until(lambda: sim.state == "Home", timeout=5.0)
    t0 = time.monotonic()
    svc.abort()
    final = svc.wait(5.0)
    assert time.monotonic() - t0 < 3.0
    _, reset = _hold_then_reset(sim, t0, "abort while homing")
    assert reset < MARGIN_S  # GRBL ignores a hold while homing: the reset does not wait for one
    assert final.job is JobState.ABORTED and final.laser_off is True
    assert sim.state == "Alarm" and not sim.laser_ever_on


def test_frozen_motion_while_run_is_halted_as_a_stall(make_sim, pty_service):
    sim = make_sim(baud=115200, time_scale=5.0, faults=GrblFaults(freeze_after=30))
    svc = pty_service(sim, motion_stall_s=0.6)
    t0 = time.monotonic()
    svc.start(job(300))
    final = svc.wait(15.0)
    assert final.job is JobState.FAILED
    error = svc.result.error
    assert isinstance(error, DeviceStalled)
    assert "without moving" in error.message and "position stuck at X" in error.message
    assert time.monotonic() - t0 > 0.6  # not before the bound
    _hold_then_reset(sim, t0, "frozen motion")
    assert final.laser_off is True
    _laser_left_off(sim)


def test_a_long_dwell_is_not_taken_for_a_stall(make_sim, pty_service):
    sim = make_sim(time_scale=1.0)
    svc = pty_service(sim, motion_stall_s=0.2)
    svc.start(prepare("G90 G21\nG1 X1 F600\nG4 P1.2\nG1 X2\n", name="dwell.gcode"))
    final = svc.wait(10.0)
    assert final.job is JobState.DONE, final.last_error
    assert Realtime.RESET not in sim.realtime_received


def test_a_realtime_byte_is_not_held_behind_a_blocked_line_write():
    pty = PseudoTerminal()
    transport = SerialTransport(pty.path, write_timeout=20.0)
    transport.open()
    payload = b"G1 X1.000 Y1.000\n" * 12000  # about 200 KB: ten times what the pty buffers
    received = bytearray()
    stop = threading.Event()

    def slow_machine() -> None:  # drains the link at about 100 KB/s
        while not stop.is_set():
            try:
                received.extend(os.read(pty.master_fd, 4096))
            except OSError:
                return
            time.sleep(0.04)

    reader = threading.Thread(target=slow_machine, daemon=True)
    reader.start()
    writer = threading.Thread(target=transport.write, args=(payload,), daemon=True)
    writer.start()
    try:
        time.sleep(0.3)
        assert writer.is_alive()  # the line write is blocked on the full link
        t0 = time.monotonic()
        transport.write_realtime(b"!")
        took = time.monotonic() - t0
        print(f"\nrealtime write during a blocked line write: {1000 * took:.1f} ms")
        assert took < MARGIN_S and writer.is_alive()
        writer.join(20.0)
        assert until(lambda: len(received) >= len(payload) + 1, timeout=20.0)
        assert received.index(b"!") < len(payload) * 0.6
    finally:
        stop.set()
        transport.close()
        pty.close()


def test_laser_stream_restores_the_signal_handlers(make_sim, tmp_path):
    path = tmp_path / "short.gcode"
    path.write_text(job_text(5))
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    assert main(["-q", "laser", "stream", str(path), "--port", make_sim().attach_pty()]) == 0
    assert {sig: signal.getsignal(sig) for sig in before} == before
