"""The GRBL simulator behaves like the firmware where a sender can tell."""

from __future__ import annotations

import time

import pytest

from controller.grbl.codes import RX_BUFFER_SIZE, Realtime
from controller.grbl.protocol import StatusReport, parse_line

from .conftest import until


class Raw:
    """A raw host on a simulator's pipe: write bytes, read lines."""

    def __init__(self, sim) -> None:
        self.t = sim.attach_pipe()
        self.t.open()
        self.buf = b""

    def send(self, data: bytes | str) -> None:
        self.t.write(data.encode() if isinstance(data, str) else data)

    def lines(self, until: str | None = None, timeout: float = 2.0, count: int | None = None) -> list[str]:
        out: list[str] = []
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.buf += self.t.read(0.02)
            while b"\n" in self.buf:
                line, self.buf = self.buf.split(b"\n", 1)
                line = line.strip(b"\r").decode("ascii", "replace")
                if line:
                    out.append(line)
                    if until is not None and line.startswith(until):
                        return out
                    if count is not None and len(out) >= count:
                        return out
        if until is None and count is None:
            return out
        raise AssertionError(f"no {until!r} in {out}")

    def status(self) -> StatusReport:
        self.send(b"?")
        for line in self.lines(until="<"):
            if line.startswith("<"):
                report = parse_line(line)
        return report

    def close(self) -> None:
        self.t.close()


@pytest.fixture
def raw(make_sim):
    hosts = []

    def make(**kwargs):
        sim = make_sim(**kwargs)
        hosts.append(Raw(sim))
        return hosts[-1], sim

    yield make
    for host in hosts:
        host.close()


def test_banner_settings_and_info(raw):
    host, sim = raw()
    assert host.lines(until="Grbl")[-1] == "Grbl 1.1h ['$' for help]"
    host.send("$$\n")
    lines = host.lines(until="ok")
    assert "$32=1" in lines and "$30=1000" in lines
    host.send("$I\n")
    assert any(line.startswith("[VER:1.1h") for line in host.lines(until="ok"))
    host.send("$32=0\n")
    assert host.lines(until="ok")[-1] == "ok"
    assert sim.settings[32] == 0
    host.send("$99=1\n$Q\n")
    assert host.lines(count=2) == ["error:3", "error:3"]


def test_receive_buffer_really_drops_bytes_on_overflow(raw):
    host, sim = raw(time_scale=1.0, baud=115200)
    host.lines(until="Grbl")
    blast = "".join(f"G1X{i % 2}.000Y{i:03d}.000F60\n" for i in range(60))  # slow moves fill the planner
    host.send(blast)
    assert until(lambda: sim.bytes_in == len(blast))  # every byte has crossed the wire
    assert sim.planner_blocks == 15
    assert sim.rx_peak == RX_BUFFER_SIZE
    assert sim.rx_dropped > 0
    assert sim.rx_dropped == len(blast) - RX_BUFFER_SIZE - sum(len(line) + 1 for line in sim.received_lines)


def test_realtime_bytes_bypass_a_full_buffer(raw):
    host, sim = raw(time_scale=1.0, baud=115200)
    host.lines(until="Grbl")
    blast = "".join(f"G1X{i % 2}Y{i}F60\n" for i in range(60))
    host.send(blast)
    assert until(lambda: sim.bytes_in == len(blast))
    assert sim.rx_peak == RX_BUFFER_SIZE
    report = host.status()
    assert report.state == "Run" and report.rx_free == 0 and report.planner_free == 0
    host.send(b"!")
    assert until(lambda: sim.state == "Hold:0")
    assert host.status().state == "Hold"
    assert sim.realtime_received.count(ord("?")) == 2 and ord("!") in sim.realtime_received


def test_line_errors(raw):
    host, sim = raw()
    host.lines(until="Grbl")
    host.send("G1X1" + "0" * 80 + "F100\n")
    host.send("G81X1\n")
    host.send("A1\n")
    host.send("G1X\n")
    host.send("G1X5\n")  # no feed rate yet
    host.send("\n")
    assert host.lines(count=6) == ["error:11", "error:20", "error:20", "error:2", "error:22", "ok"]


def test_soft_reset_while_moving_raises_alarm_3_and_laser_goes_off(raw):
    host, sim = raw(time_scale=1.0)
    host.lines(until="Grbl")
    host.send("M3S500\nG1X100F600\n")
    host.lines(count=2)
    assert until(lambda: sim.laser_on)
    host.send(bytes([Realtime.RESET]))
    lines = host.lines(until="[MSG:'$H'")
    assert lines[0] == "ALARM:3" and lines[1].startswith("Grbl 1.1h")
    assert not sim.laser_on and sim.state == "Alarm"
    host.send("G1X1F100\n")
    assert host.lines(count=1) == ["error:9"]
    host.send("$X\n")
    assert host.lines(until="ok") == ["[MSG:Caution: Unlocked]", "ok"]
    assert sim.state == "Idle"
    host.send(bytes([Realtime.RESET]))
    assert host.lines(until="Grbl")[0].startswith("Grbl")  # idle reset: no alarm
    assert sim.alarms == [3]


def test_feed_hold_turns_laser_off_and_resume_back_on(raw):
    host, sim = raw(time_scale=1.0)
    host.lines(until="Grbl")
    host.send("M4S500\nG1X100F600\n")
    host.lines(count=2)
    assert until(lambda: sim.laser_on)
    host.send(b"!")
    assert until(lambda: sim.state == "Hold:0")
    assert not sim.laser_on
    x = sim.position[0]
    time.sleep(0.05)
    assert sim.position[0] == x
    host.send(b"~")
    assert until(lambda: sim.state == "Run" and sim.laser_on)
    assert until(lambda: sim.position[0] > x)


def test_without_laser_mode_the_laser_stays_on_when_stopped(raw):
    host, sim = raw(settings={32: 0})
    host.lines(until="Grbl")
    host.send("M3S500\nG0X1\n")
    host.lines(count=2)
    assert sim.wait_idle(1.0)
    time.sleep(0.02)
    assert sim.laser_on  # the hazard the driver's laser-mode check prevents
    host.send("M5\n")
    host.lines(count=1)
    assert until(lambda: not sim.laser_on)


def test_homing_and_check_mode(raw):
    host, sim = raw(settings={22: 0})
    host.lines(until="Grbl")
    host.send("$H\n")
    assert host.lines(count=1) == ["error:5"]
    host, sim = raw(settings={22: 1}, time_scale=20.0)
    assert host.lines(until="[MSG:'$H'")[-1] == "[MSG:'$H'|'$X' to unlock]"
    assert sim.state == "Alarm"
    host.send("$H\n")
    assert host.lines(until="ok") == ["ok"]
    assert sim.state == "Idle" and sim.position == (0.0, 0.0, 0.0)
    host.send("$C\n")
    assert host.lines(until="ok") == ["[MSG:Enabled]", "ok"]
    host.send("M3S900\nG1X50F100\nG5X1\n")
    assert host.lines(count=3) == ["ok", "ok", "error:20"]
    assert sim.planner_blocks == 0 and not sim.laser_ever_on
    assert host.status().state == "Check"
    host.send("$C\n")
    assert host.lines(until="Grbl")[:2] == ["[MSG:Disabled]", "ok"]
    assert sim.state == "Idle" and sim.alarms == []


def test_overrides_change_speed_and_report(raw):
    host, sim = raw(time_scale=1.0)
    host.lines(until="Grbl")
    for byte in (Realtime.FEED_PLUS_10, Realtime.FEED_PLUS_10, Realtime.FEED_MINUS_1, Realtime.RAPID_25,
                 Realtime.SPINDLE_MINUS_10, Realtime.SPINDLE_PLUS_1):
        host.send(bytes([byte]))
    assert host.status().overrides == (119, 25, 91)
    host.send(bytes([Realtime.FEED_100, Realtime.RAPID_100, Realtime.SPINDLE_100]))
    assert host.status().overrides == (100, 100, 100)
    for _ in range(30):
        host.send(bytes([Realtime.FEED_MINUS_10]))
    assert host.status().overrides[0] == 10
    assert sim.received_lines == []  # none of it entered the line queue


def test_paced_link_runs_at_the_baud_rate(raw):
    host, sim = raw(baud=9600)
    host.lines(until="Grbl")
    payload = "G4P0\n" * 96  # 480 bytes at 960 bytes/s: half a second, however idle the link was
    start = time.monotonic()
    host.send(payload)
    host.lines(count=96, timeout=3.0)
    elapsed = time.monotonic() - start
    assert 0.95 * 480 / 960 < elapsed < 3.0  # the lower bound is the pacing; the upper one only sanity
