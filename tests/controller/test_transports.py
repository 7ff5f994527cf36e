"""Transports: DTR handling, error translation, the pseudo-terminal and the pipe."""

from __future__ import annotations

import os
import time

import pytest
import serial

from controller.errors import ConnectionLost, TransportError
from controller.transports import PseudoTerminal, SerialTransport, pipe_pair


class RecordingSerial:
    """Stands in for ``serial.Serial()``: records every attribute set and the open."""

    def __init__(self) -> None:
        object.__setattr__(self, "events", [])
        object.__setattr__(self, "is_open", False)

    def __setattr__(self, name, value):
        self.events.append(("set", name, value))
        object.__setattr__(self, name, value)

    def open(self):
        self.events.append(("open",))
        object.__setattr__(self, "is_open", True)

    def close(self):
        self.events.append(("close",))


def test_dtr_and_rts_are_set_low_before_the_port_opens():
    made = []

    def factory():
        made.append(RecordingSerial())
        return made[-1]

    transport = SerialTransport("/dev/ttyFAKE", 115200, serial_factory=factory)
    transport.open()
    events = made[0].events
    opened = events.index(("open",))
    before = {e[1]: e[2] for e in events[:opened] if e[0] == "set"}
    assert before["dtr"] is False and before["rts"] is False
    assert before["port"] == "/dev/ttyFAKE" and before["baudrate"] == 115200
    assert before["dsrdtr"] is False and before["rtscts"] is False
    assert before["exclusive"] is True
    assert not [e for e in events[opened:] if e[0] == "set" and e[1] in ("dtr", "rts")]
    # the factory built the port unopened: no port was passed to its constructor
    assert events[0][0] == "set"


def test_real_pyserial_applies_dtr_on_open_not_before():
    port = serial.Serial()
    port.dtr = False
    assert port._dtr_state is False and not port.is_open


def test_a_second_program_cannot_open_the_same_port():
    pty = PseudoTerminal()
    first = SerialTransport(pty.path)
    first.open()
    try:
        with pytest.raises(TransportError, match="Cannot open"):
            SerialTransport(pty.path).open()
    finally:
        first.close()
        pty.close()


def test_missing_port_raises_transport_error_with_a_hint():
    transport = SerialTransport("/dev/does-not-exist-embroform")
    with pytest.raises(TransportError) as err:
        transport.open()
    assert "/dev/does-not-exist-embroform" in err.value.message
    assert "embroform devices" in err.value.hint
    assert isinstance(err.value.__cause__, serial.SerialException)


def test_pty_round_trip_through_pyserial_and_loss():
    pty = PseudoTerminal()
    transport = SerialTransport(pty.path, read_timeout=0.05)
    transport.open()
    try:
        transport.write(b"G1X1\n")
        assert os.read(pty.master_fd, 100) == b"G1X1\n"
        os.write(pty.master_fd, b"ok\r\n")
        deadline = time.monotonic() + 1.0
        got = b""
        while b"\n" not in got and time.monotonic() < deadline:
            got += transport.read(0.05)
        assert got == b"ok\r\n"
        pty.close()
        with pytest.raises(ConnectionLost):
            for _ in range(20):
                transport.read(0.05)
                transport.write(b"?")
    finally:
        transport.close()
        pty.close()


def test_pipe_transport_round_trip_and_eof():
    host, (dev_r, dev_w) = pipe_pair()
    host.open()
    host.write(b"?")
    assert os.read(dev_r, 10) == b"?"
    os.write(dev_w, b"ok\r\n")
    assert host.read(1.0) == b"ok\r\n"
    assert host.read(0.01) == b""
    os.close(dev_w)
    with pytest.raises(ConnectionLost):
        host.read(1.0)
    os.close(dev_r)
    with pytest.raises(ConnectionLost):
        host.write(b"G1X1\n" * 20000)
    host.close()
    host.close()
    with pytest.raises(TransportError, match="cannot be reopened"):
        host.open()
