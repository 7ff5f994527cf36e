"""Stations: stored in the job database, and checked on real ports and real file systems.

The laser side runs through the real serial transport opened by port name on
a pseudo-terminal: the project's GRBL simulator, a peer that answers garbage,
or no port at all. The embroidery side is a folder, and (where this process
may mount) small tmpfs volumes that are read-only or full.
"""

from __future__ import annotations

import contextlib
import json
import os
import subprocess
import threading
from pathlib import Path

import pytest

from controller.mock import GrblSimulator
from controller.transports import PseudoTerminal
from jobs import stations
from jobs.errors import JobNotFound
from tui.cli import main


def cli(data: Path, *args: str) -> int:
    return main(["--data-dir", str(data), *args])


@pytest.fixture
def sim():
    s = GrblSimulator(baud=None)
    path = s.attach_pty()
    yield s, path
    s.stop()


@contextlib.contextmanager
def tmpfs(path: Path, options: str):
    path.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip()}); needs root")
    try:
        yield path
    finally:
        subprocess.run(["umount", str(path)], check=False)


def test_add_list_remove_and_refusals(tmp_path, capsys):
    data, vol = tmp_path / "data", tmp_path / "vol"
    vol.mkdir()
    assert cli(data, "station", "add", "bench-1", "--laser", "/dev/ttyUSB0", "--embroidery", str(vol),
               "--hoop", "200x200", "--material", "cotton") == 0
    assert cli(data, "station", "list", "--json") == 0
    listed = json.loads(capsys.readouterr().out.split("\n", 1)[1])
    assert listed == [{"name": "bench-1", "laser_port": "/dev/ttyUSB0", "baud": 115200, "embroidery": str(vol),
                       "hoop": "200x200", "material": "cotton"}]
    for bad, match in ((["bench-1"], "exists already"), (["../x"], "not a usable station name")):
        assert cli(data, "station", "add", *bad, "--laser", "/dev/x", "--embroidery", "auto") == 2
        assert match in capsys.readouterr().err
    assert cli(data, "station", "add", "b2", "--laser", "/dev/x", "--embroidery", "relative/dir") == 2
    assert cli(data, "station", "add", "b3", "--laser", "/dev/x", "--embroidery", "auto", "--hoop", "9x") == 2
    assert cli(data, "station", "remove", "bench-1") == 0
    assert cli(data, "station", "list") == 0 and "no stations" in capsys.readouterr().out


def test_check_reads_grbl_without_resetting_it(tmp_path, sim, capsys):
    s, port = sim
    data, vol = tmp_path / "data", tmp_path / "vol"
    vol.mkdir()
    cli(data, "station", "add", "s", "--laser", port, "--embroidery", str(vol), "--hoop", "200x200")
    capsys.readouterr()
    assert cli(data, "station", "check", "s", "--json") == 0
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] and report["laser"]["version"] == "1.1h" and report["laser"]["state"] == "Idle"
    assert report["laser"]["laser_mode"] is True and report["laser"]["max_power"] == 1000
    assert report["embroidery"]["writable"] and report["embroidery"]["free_bytes"] > 0
    assert 0x18 not in s.realtime_received, "the check reset the controller"
    assert list(vol.iterdir()) == []


def test_check_names_each_laser_problem(tmp_path, capsys):
    sim = GrblSimulator({32: 0, 130: 150.0}, baud=None)
    port = sim.attach_pty()
    try:
        data, vol = tmp_path / "data", tmp_path / "vol"
        vol.mkdir()
        cli(data, "station", "add", "s", "--laser", port, "--embroidery", str(vol), "--hoop", "200x200")
        assert cli(data, "station", "check", "s") == 2
        err = capsys.readouterr().err
        assert "laser mode is off ($32=0)" in err and "travel $130 x $131 = 150 x" in err
    finally:
        sim.stop()


def test_check_a_missing_port(tmp_path, capsys):
    data, vol = tmp_path / "data", tmp_path / "vol"
    vol.mkdir()
    cli(data, "station", "add", "s", "--laser", str(tmp_path / "ttyNONE"), "--embroidery", str(vol))
    assert cli(data, "station", "check", "s") == 2
    err = capsys.readouterr().err
    assert err.count("problem:") == 1 and "Cannot open serial port" in err
    assert list(vol.iterdir()) == []


def test_check_a_port_that_answers_garbage(tmp_path, capsys):
    pty = PseudoTerminal()
    stop = threading.Event()

    def babble() -> None:
        while not stop.wait(0.05):
            with contextlib.suppress(OSError):
                os.write(pty.master_fd, b"\x8f\xff#noise 42\r\n")

    threading.Thread(target=babble, daemon=True).start()
    try:
        data, vol = tmp_path / "data", tmp_path / "vol"
        vol.mkdir()
        cli(data, "station", "add", "s", "--laser", pty.path, "--embroidery", str(vol))
        assert cli(data, "station", "check", "s") == 2
        err = capsys.readouterr().err
        assert err.count("problem:") == 1 and "answered like GRBL" in err
        assert "soft reset" not in err
    finally:
        stop.set()
        pty.close()


@pytest.mark.parametrize("options, match", [("size=4m,ro", "is read-only"), ("size=64k", "is full")])
def test_check_a_read_only_or_full_volume(tmp_path, sim, capsys, options, match):
    _s, port = sim
    with tmpfs(tmp_path / "vol", options) as vol:
        data = tmp_path / "data"
        cli(data, "station", "add", "s", "--laser", port, "--embroidery", str(vol))
        assert cli(data, "station", "check", "s") == 2
        err = capsys.readouterr().err
        assert err.count("problem:") == 1 and match in err
        assert list(vol.iterdir()) == []


def test_auto_finds_the_volume_holding_designs(tmp_path):
    plain, stick = tmp_path / "photos", tmp_path / "stick"
    (stick / "EMB").mkdir(parents=True)
    plain.mkdir()
    (stick / "EMB" / "old.exp").write_bytes(b"\x80\x02")
    assert stations.find_volume("auto", lambda: [str(plain), str(stick)]) == stick
    assert stations.find_volume("auto", lambda: [str(plain)]) == plain
    with pytest.raises(stations.StationError, match="No removable volume"):
        stations.find_volume("auto", lambda: [])


def test_unknown_station_is_named(tmp_path):
    from jobs.db import JobDB

    with JobDB.in_folder(tmp_path) as db, pytest.raises(JobNotFound, match="no station 'x'"):
        stations.station(db, "x")
