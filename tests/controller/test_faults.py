"""Every injected fault is reported by the driver, and the laser is left off."""

from __future__ import annotations

import time

from controller.errors import ConnectionLost, DeviceStalled, GrblAlarm, GrblError
from controller.grbl.driver import Outcome
from controller.mock import GrblFaults

from .conftest import job, until


def _sent_once(sim, program, upto: int) -> None:
    """The first ``upto`` job lines reached the simulator exactly once, in order."""
    lines = [line.text for line in program.lines]
    received = sim.received_lines[sim.received_lines.index("$$") + 1:]  # after the handshake
    assert received[:upto] == lines[:upto]
    assert len(received) <= len(lines)


def test_disconnect_mid_job_interrupts_and_resends_nothing(make_sim, make_driver):
    sim = make_sim(faults=GrblFaults(disconnect_after=60), time_scale=20.0)
    driver, _ = make_driver(sim, pty=True)
    program = job(200)
    result = driver.stream(program)
    assert result.outcome is Outcome.INTERRUPTED
    assert isinstance(result.error, ConnectionLost)
    assert "nothing was resent" in result.error.hint.lower()
    assert 50 <= result.lines_acked <= 61
    assert result.halt is not None and not result.halt.laser_off  # tried, and says it could not confirm
    _sent_once(sim, program, result.lines_acked)
    # the controller finishes what it had queued; laser mode turns the laser off when motion stops
    assert sim.wait_idle(5.0)
    assert until(lambda: not sim.laser_on)


def test_error_on_line_k_stops_feeding_and_halts(make_sim, make_driver):
    sim = make_sim(faults=GrblFaults(error_on_line=40, error_code=33), time_scale=5.0)
    driver, _ = make_driver(sim)
    program = job(200)
    result = driver.stream(program)
    assert result.outcome is Outcome.FAILED
    error = result.error
    assert isinstance(error, GrblError) and error.code == 33
    bad = program.lines[39]
    assert error.line_no == bad.source_line == 40 and error.line == bad.text
    assert "motion target is invalid" in error.message and f"line {bad.source_line}" in error.message
    assert result.alarm == 3  # the reset that stopped the buffered motion
    assert sim.resets == 1 and sim.alarms == [3]
    assert not sim.laser_on
    assert len(sim.received_lines) - 1 < len(program.lines)  # feeding stopped


def test_alarm_mid_job_is_reported_and_laser_is_off(make_sim, make_driver):
    sim = make_sim(faults=GrblFaults(alarm_after=30), time_scale=5.0)
    driver, _ = make_driver(sim)
    result = driver.stream(job(200))
    assert result.outcome is Outcome.FAILED
    assert isinstance(result.error, GrblAlarm) and result.error.code == 1
    assert "hard limit" in result.error.message
    assert result.lines_acked <= 31
    assert not sim.laser_on and sim.state == "Alarm"


def test_stall_is_detected_and_the_machine_is_reset(make_sim, make_driver):
    sim = make_sim(faults=GrblFaults(stall_after=25), time_scale=2.0)
    driver, _ = make_driver(sim, stall_timeout=0.5)
    start = time.monotonic()
    result = driver.stream(job(200))
    assert time.monotonic() - start < 3.0
    assert result.outcome is Outcome.INTERRUPTED
    assert isinstance(result.error, DeviceStalled)
    assert "stopped answering" in result.error.message
    assert result.lines_acked == 24
    halt = result.halt  # the same halt as an abort: sent, but a mute controller cannot confirm it
    assert halt.hold_sent and halt.reset_sent and not halt.laser_off
    assert "could NOT confirm" in halt.describe()
    deadline = time.monotonic() + 1.0
    while sim.resets == 0 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sim.resets == 1 and not sim.laser_on


def test_garbage_lines_are_reported_not_counted(make_sim, make_driver):
    sim = make_sim(faults=GrblFaults(garbage_every=7), time_scale=200.0)
    messages = []
    driver, _ = make_driver(sim, on_message=messages.append)
    program = job(100)
    result = driver.stream(program)
    assert result.outcome is Outcome.DONE and result.lines_acked == len(program.lines)
    assert sum("unrecognised" in m for m in messages) == len(program.lines) // 7
    assert not sim.laser_on


def test_partial_lines_are_reassembled(make_sim, make_driver):
    sim = make_sim(faults=GrblFaults(split_replies=True), time_scale=200.0)
    driver, _ = make_driver(sim, pty=True, poll_interval=0.2)
    program = job(60)
    before = len(driver.messages)  # a banner fragment may precede: the port opened mid-banner
    result = driver.stream(program)
    assert result.outcome is Outcome.DONE and result.lines_acked == len(program.lines)
    assert not [m for m in list(driver.messages)[before:] if "unrecognised" in m]
    assert not sim.laser_on


def test_slow_link_still_counts_correctly(make_sim, make_driver):
    sim = make_sim(baud=9600, faults=GrblFaults(reply_latency=0.01), time_scale=200.0)
    driver, _ = make_driver(sim, pty=True, poll_interval=0.2)
    program = job(40)
    result = driver.stream(program)
    assert result.outcome is Outcome.DONE
    assert result.peak_in_flight <= 128 and sim.rx_dropped == 0
    assert result.elapsed_s > program.total_bytes / 960 * 0.8
    assert not sim.laser_on


def test_cancel_token_aborts_with_laser_off(make_sim, make_driver):
    from embroform.progress import CancelToken

    sim = make_sim(time_scale=2.0)
    driver, _ = make_driver(sim)
    token = CancelToken()

    def on_progress(p):
        if p.lines_acked > 20:
            token.cancel("operator")

    result = driver.stream(job(200), on_progress=on_progress, cancel=token)
    assert result.outcome is Outcome.ABORTED and result.alarm == 3
    assert not sim.laser_on and sim.alarms == [3]


def test_error_hint_says_what_happened_to_the_machine(make_sim, make_driver):
    sim = make_sim(faults=GrblFaults(error_on_line=10), time_scale=5.0)
    driver, _ = make_driver(sim)
    result = driver.stream(job(100))
    assert "stopped at once" in result.error.hint and "alarm" in result.error.hint
