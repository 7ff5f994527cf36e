"""The serial-port transport, over pyserial."""

from __future__ import annotations

import os
import threading
from collections.abc import Callable

import serial

from ..errors import ConnectionLost, TransportError


class SerialTransport:
    """A serial port, opened so that the machine is neither reset nor fired.

    Opening a port normally raises DTR (and RTS). On Arduino-based GRBL boards
    DTR is wired to the reset line, so a plain ``serial.Serial(port)`` resets
    the controller, which loses its position and may leave a spindle or laser
    output in an undefined state for a moment. Here the port object is built
    unopened, the port, baud rate, timeouts and the DTR/RTS levels are set, and
    only then is it opened, so pyserial applies the levels as part of opening.
    (On Linux the kernel may still pulse DTR while opening a device whose
    ``HUPCL`` flag is set; boards where that matters should have their reset
    capacitor or jumper fitted.)

    Parameters
    ----------
    port : str
        Device path (``/dev/ttyUSB0``, ``COM3``, a pseudo-terminal path).
    baud : int
        Link rate; GRBL 1.1 uses 115200.
    read_timeout : float
        Longest a single ``read`` waits, in seconds.
    write_timeout : float
        Longest a ``write`` may block before the link is declared stuck.
    dtr, rts : bool
        Levels to hold the modem lines at (default low: no reset).
    serial_factory : callable
        Builds the unopened port object (``serial.Serial``); tests pass a
        recorder here to check the order of settings and ``open``.
    """

    def __init__(
        self,
        port: str,
        baud: int = 115200,
        *,
        read_timeout: float = 0.05,
        write_timeout: float = 2.0,
        dtr: bool = False,
        rts: bool = False,
        serial_factory: Callable[[], serial.Serial] = serial.Serial,
    ) -> None:
        self.name = port
        self.port = port
        self.baud = baud
        self.read_timeout = read_timeout
        self.write_timeout = write_timeout
        self.dtr = dtr
        self.rts = rts
        self._factory = serial_factory
        self._ser: serial.Serial | None = None
        self._write_lock = threading.Lock()

    @property
    def is_open(self) -> bool:
        return self._ser is not None and bool(self._ser.is_open)

    def open(self) -> None:
        ser = self._factory()
        ser.port = self.port
        ser.baudrate = self.baud
        ser.bytesize = serial.EIGHTBITS
        ser.parity = serial.PARITY_NONE
        ser.stopbits = serial.STOPBITS_ONE
        ser.timeout = self.read_timeout
        ser.write_timeout = self.write_timeout
        ser.xonxoff = False
        ser.rtscts = False
        ser.dsrdtr = False
        ser.dtr = self.dtr
        ser.rts = self.rts
        if os.name == "posix":
            ser.exclusive = True  # a second program streaming to the same laser is refused
        try:
            ser.open()
        except serial.SerialException as exc:
            raise TransportError(
                f"Cannot open serial port {self.port}: {exc}.",
                "Check that the machine is plugged in and switched on, that no other program "
                "(a G-code sender, a serial monitor) holds the port, and that you may use it "
                "(on Linux: membership of the 'dialout' group). 'embroform devices' lists ports.",
            ) from exc
        except (OSError, ValueError) as exc:
            raise TransportError(f"Cannot open serial port {self.port}: {exc}.", "Check the port name.") from exc
        self._ser = ser

    def close(self) -> None:
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass  # closing a port that already went away: nothing left to release

    def _port(self) -> serial.Serial:
        if self._ser is None:
            raise ConnectionLost(f"Serial port {self.port} is not open.", "Connect first.")
        return self._ser

    def write(self, data: bytes) -> None:
        """Send a line (or any bytes) whole: line writes from different threads never interleave."""
        with self._write_lock:
            self._send(data)

    def write_realtime(self, data: bytes) -> None:
        """Send realtime bytes now, without waiting for a line write in progress.

        They may land between two bytes of a line, which GRBL allows: it picks
        realtime bytes out of the stream wherever they fall.
        """
        self._send(data)

    def _send(self, data: bytes) -> None:
        ser = self._port()
        try:
            ser.write(data)
        except serial.SerialTimeoutException as exc:
            raise ConnectionLost(
                f"Writing to {self.port} blocked for over {self.write_timeout:g} s; the link is stuck.",
                "Check the cable and the machine; the job was halted and nothing was resent.",
            ) from exc
        except (serial.SerialException, OSError, TypeError) as exc:
            # pyserial raises TypeError when the port is closed under a blocked write
            raise ConnectionLost(
                f"Lost the connection to {self.port} while writing: {exc}.",
                "Check the cable and power; the job was halted and nothing was resent.",
            ) from exc

    def read(self, timeout: float) -> bytes:
        ser = self._port()
        try:
            if ser.timeout != timeout:
                ser.timeout = timeout
            waiting = ser.in_waiting
            return ser.read(waiting or 1)
        except (serial.SerialException, OSError, TypeError) as exc:
            # pyserial raises TypeError when the port is closed under a blocked read
            raise ConnectionLost(
                f"Lost the connection to {self.port}: {exc}.",
                "Check the cable and power; the job was halted and nothing was resent.",
            ) from exc
