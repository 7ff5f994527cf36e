"""The device commands: laser stream/status/frame/unlock/simulate, embroidery deliver, devices."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from controller.grbl.driver import GrblDriver
from controller.transports import SerialTransport
from tui.cli import main

from .conftest import FAST, job_text
from .test_embroidery import write_design


def test_devices_json(capsys):
    assert main(["devices", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data) == {"candidates", "notes"}


def test_deliver_command(tmp_path, capsys):
    design = write_design(tmp_path / "my pouch.exp")
    stick = tmp_path / "stick"
    stick.mkdir()
    assert main(["embroidery", "deliver", str(design), "--to", str(stick), "--fat83", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["name"] == "MYPOUCH.EXP" and (stick / "MYPOUCH.EXP").read_bytes() == design.read_bytes()
    assert main(["embroidery", "deliver", str(design), "--to", str(stick), "--name", "MYPOUCH.EXP"]) == 3
    err = capsys.readouterr().err
    assert "already exists" in err and "--overwrite" in err


def test_stream_status_frame_unlock_against_the_simulator(tmp_path, make_sim, capsys):
    sim = make_sim(settings={22: 1}, time_scale=200.0)
    port = sim.attach_pty()
    path = tmp_path / "cut.gcode"
    path.write_text(job_text(80))
    assert main(["laser", "status", "--port", port, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["state"] == "Alarm"
    assert main(["laser", "stream", str(path), "--port", port]) == 3
    assert "in alarm" in capsys.readouterr().err
    assert main(["laser", "unlock", "--port", port, "--home"]) == 0
    assert main(["-q", "laser", "stream", str(path), "--port", port, "--check"]) == 0
    assert main(["laser", "frame", str(path), "--port", port]) == 0
    assert "done" in capsys.readouterr().out
    assert not sim.laser_on and sim.rx_dropped == 0


def test_stream_refuses_laser_mode_off(tmp_path, make_sim, capsys):
    sim = make_sim(settings={32: 0})
    path = tmp_path / "cut.gcode"
    path.write_text(job_text(10))
    assert main(["laser", "stream", str(path), "--port", sim.attach_pty()]) == 3
    err = capsys.readouterr().err
    assert "Laser mode is off" in err and "$32=1" in err
    assert not sim.laser_ever_on


def test_stream_reports_the_failing_line(tmp_path, make_sim, capsys):
    from controller.mock import GrblFaults

    sim = make_sim(faults=GrblFaults(error_on_line=30), time_scale=20.0)
    path = tmp_path / "cut.gcode"
    path.write_text(job_text(100))
    assert main(["-q", "laser", "stream", str(path), "--port", sim.attach_pty()]) == 3
    err = capsys.readouterr().err
    assert "line 30" in err and "error:20" in err
    assert not sim.laser_on


def test_simulate_prints_its_path_and_serves_until_interrupted(tmp_path):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "tui", "laser", "simulate", "--no-pacing", "--time-scale", "100"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path,
    )
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/")
        driver = GrblDriver(SerialTransport(path), **FAST)
        info = driver.connect()
        assert info.version == "1.1h" and info.laser_mode
        driver.close()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0
        assert "stopped:" in proc.stderr.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    time.sleep(0)
