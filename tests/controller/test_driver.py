"""The GRBL driver: connecting, readiness checks, streaming, realtime commands."""

from __future__ import annotations

import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.errors import GrblError, LaserNotReady, ProtocolError
from controller.grbl.codes import Realtime
from controller.grbl.driver import GrblDriver, Outcome, StreamMode
from controller.grbl.program import prepare
from controller.transports import pipe_pair

from .conftest import FAST, job


def test_connect_reads_banner_version_and_settings(make_driver):
    driver, sim = make_driver()
    assert driver.info.version == "1.1h"
    assert driver.info.laser_mode and driver.info.max_power == 1000
    assert driver.info.settings[110] == 6000
    assert driver.info.state == "Idle"
    driver.check_ready(job(5))


def test_connect_over_pty_wakes_grbl_without_a_banner(make_driver):
    # pyserial flushes input on open, so the power-up banner is gone: the driver wakes GRBL with '?'
    driver, sim = make_driver(pty=True)
    assert driver.info.version == "1.1h"
    assert sim.resets == 0  # woken, not reset
    assert ord("?") in sim.realtime_received


def test_connect_to_something_that_is_not_grbl():
    host, (dev_r, dev_w) = pipe_pair()
    driver = GrblDriver(host, **FAST)
    with pytest.raises(ProtocolError, match="answered like GRBL"):
        driver.connect()


def test_old_firmware_is_refused(make_sim, make_driver):
    with pytest.raises(ProtocolError, match="GRBL 0.9j"):
        make_driver(make_sim(version="0.9j"))


def test_laser_mode_off_is_refused_with_the_fix(make_sim, make_driver):
    driver, sim = make_driver(make_sim(settings={32: 0}))
    with pytest.raises(LaserNotReady) as err:
        driver.check_ready(job(5))
    assert "$32=0" in err.value.message and "$32=1" in err.value.hint
    assert sim.received_lines == ["$$"]  # nothing of the job was sent


def test_power_scale_is_checked(make_sim, make_driver):
    driver, _ = make_driver(make_sim(settings={30: 255}))
    with pytest.raises(LaserNotReady) as err:
        driver.check_ready(job(5, power=800))
    assert "S800" in err.value.message and "$30=255" in err.value.message
    driver.check_ready(job(5, power=200))
    driver, _ = make_driver(make_sim(settings={30: 0}))
    with pytest.raises(LaserNotReady, match=r"\$30 is 0"):
        driver.check_ready(job(5))


def test_alarm_at_startup_needs_the_operator(make_sim, make_driver):
    driver, sim = make_driver(make_sim(settings={22: 1}))
    with pytest.raises(LaserNotReady, match="in alarm"):
        driver.check_ready(job(5))
    with pytest.raises(GrblError) as err:
        driver.command("G1X1F100")
    assert err.value.code == 9 and "unlock" in err.value.hint
    driver.home()
    driver.check_ready(job(5))
    assert sim.position == (0.0, 0.0, 0.0)


def test_unlock_only_on_request(make_sim, make_driver):
    driver, sim = make_driver(make_sim(settings={22: 1}))
    assert "$X" not in sim.received_lines
    driver.unlock()
    assert sim.received_lines[-1] == "$X" and sim.state == "Idle"


def test_character_counting_never_overfills_and_sends_each_line_once(make_sim, make_driver):
    sim = make_sim(baud=115200, time_scale=200.0)
    driver, _ = make_driver(sim)
    program = job(400)
    progress = []
    result = driver.stream(program, on_progress=progress.append)
    assert result.outcome is Outcome.DONE
    assert result.lines_acked == len(program.lines) and result.bytes_acked == program.total_bytes
    assert 100 < result.peak_in_flight <= 128
    assert sim.rx_dropped == 0 and sim.rx_peak <= 128
    assert sim.received_lines[-len(program.lines):] == [line.text for line in program.lines]
    assert all(p.in_flight <= 128 for p in progress)
    fractions = [p.fraction for p in progress]
    assert fractions[-1] == 1.0 and fractions == sorted(fractions)
    assert progress[-1].eta_s == 0.0 and progress[0].eta_s > 0
    assert not sim.laser_on and sim.laser_ever_on


def test_send_response_keeps_one_line_in_flight(make_driver):
    driver, sim = make_driver()
    program = job(50)
    result = driver.stream(program, mode=StreamMode.SEND_RESPONSE)
    assert result.outcome is Outcome.DONE
    assert result.peak_in_flight == max(len(line.text) + 1 for line in program.lines)


def test_dollar_lines_in_a_job_are_sent_alone(make_driver):
    driver, sim = make_driver()
    program = prepare("G90\nG1X1F600\n$110=5000\nG1X2\nG1X3\n")
    seen = []
    original = driver.transport.write

    def spy(data):
        if data not in (b"?",):
            with driver._cond:
                seen.append((data, len(driver._replies)))
        original(data)

    driver.transport.write = spy
    result = driver.stream(program)
    assert result.outcome is Outcome.DONE and sim.settings[110] == 5000
    order = [d for d, _ in seen]
    assert order.index(b"$110=5000\n") == 2


def test_check_pass_finds_a_bad_line_before_anything_moves(make_driver):
    driver, sim = make_driver()
    program = prepare("M4S500\nG1X10F600\nG5X1\nG1X20\n", name="bad.gcode")
    result = driver.check_pass(program)
    assert result.outcome is Outcome.FAILED
    assert isinstance(result.error, GrblError)
    assert result.error.line_no == 3 and result.error.line == "G5X1" and result.error.code == 20
    assert not sim.laser_ever_on and sim.position == (0.0, 0.0, 0.0)
    assert driver.query_status().state == "Idle"  # check mode left, no alarm
    assert sim.alarms == []


def test_status_query_and_position(make_driver):
    driver, sim = make_driver()
    driver.stream(prepare("G1X12Y7F6000\n"))
    report = driver.query_status()
    assert report.state == "Idle" and report.mpos == (12.0, 7.0, 0.0)
    assert driver.work_position() == (12.0, 7.0, 0.0)


@pytest.mark.parametrize(
    "byte",
    [Realtime.FEED_PLUS_10, Realtime.FEED_MINUS_10, Realtime.FEED_PLUS_1, Realtime.FEED_MINUS_1,
     Realtime.FEED_100, Realtime.RAPID_50, Realtime.RAPID_25, Realtime.RAPID_100, Realtime.SPINDLE_PLUS_10,
     Realtime.SPINDLE_MINUS_10, Realtime.SPINDLE_PLUS_1, Realtime.SPINDLE_MINUS_1, Realtime.SPINDLE_100,
     Realtime.SPINDLE_STOP, Realtime.JOG_CANCEL, Realtime.STATUS, Realtime.HOLD, Realtime.RESUME],
)
def test_realtime_bytes_go_outside_the_count_during_a_stream(make_sim, make_driver, byte):
    sim = make_sim(baud=115200, time_scale=200.0)
    driver, _ = make_driver(sim)
    program = job(150)

    def poke():
        time.sleep(0.05)
        if byte == Realtime.STATUS:
            driver.query_status()
        elif byte in (Realtime.HOLD, Realtime.RESUME):
            driver.feed_hold() if byte == Realtime.HOLD else driver.resume()
            if byte == Realtime.HOLD:
                time.sleep(0.05)
                driver.resume()
        else:
            driver.override(byte)

    thread = threading.Thread(target=poke)
    thread.start()
    result = driver.stream(program)
    thread.join()
    assert result.outcome is Outcome.DONE
    assert int(byte) in sim.realtime_received
    assert sim.rx_dropped == 0 and result.peak_in_flight <= 128
    assert sim.received_lines[-len(program.lines):] == [line.text for line in program.lines]


def test_override_refuses_non_override_bytes(make_driver):
    driver, _ = make_driver()
    with pytest.raises(ValueError):
        driver.override(Realtime.RESET)


def test_soft_reset_idle_has_no_alarm(make_driver):
    driver, sim = make_driver()
    assert driver.soft_reset() is None
    assert sim.resets == 1


def test_frame_traces_bounds_with_the_laser_off(make_driver):
    driver, sim = make_driver()
    program = prepare("M3S900\nG0X5Y5\nG1X25Y5F600\nG1X25Y15\nG1X5Y5\nM5\n")
    result = driver.frame(program.bounds)
    assert result.outcome is Outcome.DONE
    assert not sim.laser_ever_on
    frame_lines = sim.received_lines[-8:]
    assert frame_lines[0] == "M5" and "G1X25.000Y15.000S0" in frame_lines
    assert sim.position == (5.0, 5.0, 0.0)


def test_check_mode_left_on_is_refused(make_driver):
    driver, sim = make_driver()
    driver.command("$C")
    with pytest.raises(LaserNotReady, match="check mode"):
        driver.check_ready(job(5))


def test_done_only_after_the_last_move_ran(make_sim, make_driver):
    sim = make_sim(time_scale=5.0)
    driver, _ = make_driver(sim)
    result = driver.stream(prepare("M4S300\nG1X10F3000\nG1X20\nM5\n"))
    assert result.outcome is Outcome.DONE
    assert sim.position == (20.0, 0.0, 0.0) and sim.planner_blocks == 0 and not sim.laser_on


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(lengths=st.lists(st.integers(min_value=4, max_value=79), min_size=1, max_size=120),
       response=st.booleans())
def test_property_count_never_exceeds_the_buffer_and_each_line_goes_once(make_sim, make_driver, lengths, response):
    # dwell lines of the given lengths: "G4P0.000..." padded with zeros
    text = "\n".join("G4P0." + "0" * (n - 5) if n > 5 else "G4P0" for n in lengths)
    program = prepare(text)
    sim = make_sim(time_scale=1000.0)
    driver, _ = make_driver(sim)
    mode = StreamMode.SEND_RESPONSE if response else StreamMode.CHARACTER_COUNTING
    result = driver.stream(program, mode=mode)
    assert result.outcome is Outcome.DONE
    assert result.peak_in_flight <= 128 and sim.rx_peak <= 128 and sim.rx_dropped == 0
    assert sim.received_lines[-len(program.lines):] == [line.text for line in program.lines]
    assert len(sim.received_lines) == len(program.lines) + 1  # plus the handshake's '$$'


def test_soft_reset_while_moving_reports_alarm_3_and_the_laser_goes_off(make_sim, make_driver):
    sim = make_sim(time_scale=1.0)
    driver, _ = make_driver(sim)
    driver.stream(prepare("M4S400\nG1X200F600\n"), wait_idle=False)
    deadline = time.monotonic() + 2.0
    while not sim.laser_on and time.monotonic() < deadline:
        time.sleep(0.01)
    assert sim.laser_on
    assert driver.soft_reset() == 3
    assert not sim.laser_on and driver.query_status().state == "Alarm"
    assert Realtime.RESET in sim.realtime_received and any("ALARM:3" in m for m in driver.messages)


def test_reconnect_on_the_same_port(make_driver):
    driver, sim = make_driver(pty=True)
    driver.close()
    info = driver.connect()
    assert info.version == "1.1h" and driver.query_status().state == "Idle"
    assert sim.resets == 0
