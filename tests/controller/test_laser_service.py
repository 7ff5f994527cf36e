"""The laser device service: background jobs, status, pause/resume/abort."""

from __future__ import annotations

import threading
import time

import pytest

from controller.errors import DeviceError
from controller.grbl.codes import Realtime
from controller.laser import LaserService
from controller.status import JobState, LaserStatus
from controller.transports import SerialTransport

from .conftest import FAST, job, job_text


@pytest.fixture
def service(make_sim):
    made = []

    def make(sim=None, pty=False, **kwargs):
        sim = sim or make_sim(**kwargs)
        transport = SerialTransport(sim.attach_pty()) if pty else sim.attach_pipe()
        statuses: list[LaserStatus] = []
        svc = LaserService(transport, on_status=statuses.append, driver_options=FAST)
        made.append(svc)
        return svc, sim, statuses

    yield make
    for svc in made:
        svc.close()


def _wait_for(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return False


def test_job_from_a_file_runs_to_done(service, tmp_path):
    path = tmp_path / "cut.gcode"
    path.write_text(job_text(120))
    svc, sim, statuses = service(time_scale=100.0, pty=True)
    svc.start(path, check=True)
    final = svc.wait(20.0)
    assert final.job is JobState.DONE and final.fraction == 1.0 and final.eta_s == 0.0
    assert final.lines_acked == final.lines_total == 124
    assert final.last_error is None and final.machine == "Idle"
    jobs = [s.job for s in statuses]
    assert JobState.CONNECTING in jobs and JobState.CHECKING in jobs and JobState.RUNNING in jobs
    assert jobs.index(JobState.CHECKING) < jobs.index(JobState.RUNNING)
    running = [s for s in statuses if s.job is JobState.RUNNING and s.eta_s is not None]
    assert running and running[0].eta_s >= running[-1].eta_s
    assert not sim.laser_on


def test_pause_resume_abort_from_another_thread(service):
    svc, sim, statuses = service(time_scale=2.0)
    svc.start(job(300))
    assert _wait_for(lambda: svc.status.lines_acked > 10 and sim.laser_on)
    threading.Thread(target=svc.pause).start()
    assert _wait_for(lambda: sim.state == "Hold:0")
    assert _wait_for(lambda: svc.status.job is JobState.PAUSED) and not sim.laser_on
    held_at = sim.position
    time.sleep(0.1)
    assert sim.position == held_at
    svc.resume()
    assert _wait_for(lambda: sim.state == "Run" and sim.laser_on)
    assert _wait_for(lambda: svc.status.job is JobState.RUNNING)
    svc.abort()
    final = svc.wait(5.0)
    assert final.job is JobState.ABORTED
    assert final.alarm == 3 and "ALARM:3" in final.last_error
    assert not sim.laser_on and sim.alarms == [3]
    assert JobState.ABORTING in [s.job for s in statuses]


def test_abort_while_paused_keeps_the_laser_off(service):
    svc, sim, _ = service(time_scale=2.0)
    svc.start(job(300))
    assert _wait_for(lambda: svc.status.lines_acked > 10)
    svc.pause()
    assert _wait_for(lambda: sim.state == "Hold:0")
    svc.abort()
    assert svc.wait(5.0).job is JobState.ABORTED
    assert not sim.laser_on
    on_after_pause = [t for t, on in sim.laser_events if on]
    assert len(on_after_pause) == 1  # never re-lit after the pause


def test_laser_mode_off_fails_the_job_before_sending_it(service):
    svc, sim, _ = service(settings={32: 0})
    svc.start(job(20))
    final = svc.wait(5.0)
    assert final.job is JobState.FAILED and "$32=1" in final.last_error
    assert not any(line.startswith("G1") for line in sim.received_lines)
    assert not sim.laser_ever_on


def test_home_before_job_and_unlock(service):
    svc, sim, _ = service(settings={22: 1}, time_scale=50.0)
    svc.start(job(20), home=True)
    assert svc.wait(5.0).job is JobState.DONE
    assert "$H" in sim.received_lines
    svc2, sim2, _ = service(settings={22: 1})
    svc2.unlock()
    assert sim2.state == "Idle" and svc2.refresh().machine == "Idle"


def test_one_job_at_a_time_and_overrides(service):
    svc, sim, _ = service(time_scale=2.0)
    svc.start(job(200))
    with pytest.raises(DeviceError, match="already running"):
        svc.start(job(10))
    svc.override(Realtime.FEED_PLUS_10)
    assert _wait_for(lambda: svc.status.overrides == (110, 100, 100))
    svc.abort()
    svc.wait(5.0)


def test_frame_runs_with_the_laser_off(service):
    svc, sim, _ = service(time_scale=50.0)
    svc.frame(job(40), feed=6000)
    final = svc.wait(5.0)
    assert final.job is JobState.DONE
    assert not sim.laser_ever_on


def test_lost_link_marks_the_job_interrupted(service):
    svc, sim, _ = service(time_scale=2.0)
    svc.start(job(200))
    assert _wait_for(lambda: svc.status.lines_acked > 10)
    sim.disconnect()
    final = svc.wait(5.0)
    assert final.job is JobState.INTERRUPTED and "nothing was resent" in final.last_error.lower()
    assert sim.wait_idle(10.0)
    assert not sim.laser_on


def test_status_is_an_immutable_snapshot(service):
    svc, _, _ = service()
    status = svc.status
    with pytest.raises(AttributeError):
        status.job = JobState.DONE  # type: ignore[misc]
    assert isinstance(status, tuple) and status.job is JobState.IDLE


def test_abort_early_or_during_the_check_pass_runs_nothing(service):
    svc, sim, _ = service(time_scale=2.0, baud=9600)
    svc.start(job(300), check=True)
    assert _wait_for(lambda: svc.status.job in (JobState.CHECKING, JobState.RUNNING), 5.0)
    svc.abort()
    final = svc.wait(10.0)
    assert final.job is JobState.ABORTED
    assert sim.state != "Check" and not sim.laser_on
    if final.lines_acked == 0:
        assert not sim.laser_ever_on
    if sim.state == "Alarm":  # halted while moving: the operator unlocks
        svc.unlock()
    svc.start(job(5))  # the abort does not linger into the next job
    assert svc.wait(10.0).job is JobState.DONE


def test_pause_without_a_job_does_not_hold_the_machine(service):
    svc, sim, _ = service()
    svc.connect()
    svc.pause()
    time.sleep(0.05)
    assert sim.state == "Idle" and ord("!") not in sim.realtime_received
