"""Errors raised by the device layer.

Every error derives from :class:`embroform.errors.EmbroFormError`, so the command
line and the dashboard print its message and hint. Only transports catch
pyserial and operating-system errors; they re-raise them as one of these with
``raise ... from exc``.

::

    DeviceError                   anything a machine or its link did
    ├── TransportError            a port or volume could not be opened, read or written
    │   └── ConnectionLost        the link went away during a job (the job is interrupted)
    ├── DeviceStalled             the machine stopped answering (no status, no ``ok``)
    ├── ProtocolError             the machine said something the driver cannot accept
    ├── GrblError                 ``error:N`` for a streamed line (code, line number, line text)
    ├── GrblAlarm                 ``ALARM:N`` (code and meaning)
    ├── LaserNotReady             the controller is not safe to run a laser job (with the fix)
    ├── DeliveryError             a design could not be delivered to a machine's volume
    └── SessionError              an operator confirmation out of order
"""

from __future__ import annotations

from embroform.errors import EmbroFormError


class DeviceError(EmbroFormError):
    """Base of every error raised by ``controller``."""

    exit_code = 3


class TransportError(DeviceError):
    """A port, pipe or volume could not be opened, read or written."""


class ConnectionLost(TransportError):
    """The link to the machine was lost; a running job is marked interrupted.

    Nothing is resent automatically: after a reset the machine's position is
    unknown, so the operator decides what to do.
    """


class DeviceStalled(DeviceError):
    """The machine stopped answering within the stall timeout."""


class ProtocolError(DeviceError):
    """The machine answered in a way the driver cannot accept."""


class GrblError(DeviceError):
    """GRBL rejected a line with ``error:N``.

    Attributes
    ----------
    code : int
        The GRBL 1.1 error code.
    line_no : int
        1-based line number in the source file (0 when not from a file).
    line : str
        The text that was sent.
    meaning : str
        The code's meaning from GRBL 1.1's table.
    """

    def __init__(self, code: int, line_no: int, line: str, meaning: str, hint: str = "") -> None:
        where = f"line {line_no}" if line_no else "a command"
        super().__init__(
            f"GRBL rejected {where} ({line!r}) with error:{code}: {meaning}",
            hint or "Fix that line of the G-code file and run the job again from the start.",
        )
        self.code = code
        self.line_no = line_no
        self.line = line
        self.meaning = meaning


class GrblAlarm(DeviceError):
    """GRBL entered an alarm (``ALARM:N``)."""

    def __init__(self, code: int, meaning: str, hint: str = "") -> None:
        super().__init__(
            f"GRBL raised ALARM:{code}: {meaning}",
            hint or "Check the machine, then unlock it ('embroform laser unlock') or home it "
            "before running a job again.",
        )
        self.code = code
        self.meaning = meaning


class LaserNotReady(DeviceError):
    """The controller is not in a state that is safe for a laser job."""


class DeliveryError(DeviceError):
    """A design file could not be delivered (name, space, read-only, verify)."""


class SessionError(DeviceError):
    """An operator step was confirmed out of order in a machine session."""
