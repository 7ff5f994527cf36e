"""Transports: bytes in and out of a machine, and nothing else.

A byte transport (:class:`ByteTransport`) is what the GRBL driver talks
through: :class:`SerialTransport` over pyserial for real machines (and for the
simulator on a pseudo-terminal), :class:`PipeTransport` over an in-process
pipe pair. :class:`FolderTransport` is the file transport of USB storage.

Transports are the only code that catches pyserial and operating-system
errors; they raise :mod:`controller.errors` types instead.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from .folder import FolderTransport, FsOps
from .pipe import PipeTransport, pipe_pair
from .pty import PseudoTerminal
from .serial_port import SerialTransport


@runtime_checkable
class ByteTransport(Protocol):
    """What the GRBL driver needs from a link."""

    name: str
    """Human-readable name of the link (port path, ``pipe``)."""

    @property
    def is_open(self) -> bool: ...

    def open(self) -> None:
        """Open the link. Raises :class:`~controller.errors.TransportError`."""

    def close(self) -> None:
        """Close the link; safe to call twice."""

    def write(self, data: bytes) -> None:
        """Send all of ``data`` (a line); writes from several threads never interleave.

        Raises :class:`~controller.errors.ConnectionLost` if the link is gone.
        """

    def write_realtime(self, data: bytes) -> None:
        """Send realtime bytes now, from any thread, never waiting behind a line write.

        Raises :class:`~controller.errors.ConnectionLost` if the link is gone.
        """

    def read(self, timeout: float) -> bytes:
        """Bytes received within ``timeout`` seconds (``b""`` if none).

        Raises :class:`~controller.errors.ConnectionLost` if the link is gone.
        """


__all__ = [
    "ByteTransport",
    "FolderTransport",
    "FsOps",
    "PipeTransport",
    "PseudoTerminal",
    "SerialTransport",
    "pipe_pair",
]
