"""An in-process byte link over two OS pipes (for tests and the in-process simulator)."""

from __future__ import annotations

import os
import select
import threading

from ..errors import ConnectionLost, TransportError


class PipeTransport:
    """Host end of a pipe pair; see :func:`pipe_pair`.

    Parameters
    ----------
    read_fd, write_fd : int
        File descriptors to read from and write to. The transport owns them
        and closes them on :meth:`close`.
    """

    def __init__(self, read_fd: int, write_fd: int, name: str = "pipe") -> None:
        self.name = name
        self._rfd: int | None = read_fd
        self._wfd: int | None = write_fd
        self._opened = False
        self._lock = threading.Lock()

    @property
    def is_open(self) -> bool:
        return self._opened and self._rfd is not None

    def open(self) -> None:
        if self._rfd is None:
            raise TransportError("The pipe was closed and cannot be reopened.", "Make a new pipe pair.")
        self._opened = True

    def close(self) -> None:
        self._opened = False
        for attr in ("_rfd", "_wfd"):
            fd = getattr(self, attr)
            setattr(self, attr, None)
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass  # already closed by the other side's teardown

    def write(self, data: bytes) -> None:
        with self._lock:
            self._send(data)

    def write_realtime(self, data: bytes) -> None:
        """Send realtime bytes now, without waiting for a line write in progress."""
        self._send(data)

    def _send(self, data: bytes) -> None:
        fd = self._wfd
        if fd is None or not self._opened:
            raise ConnectionLost("The pipe link is closed.", "Connect again.")
        view = memoryview(data)
        try:
            while view:
                written = os.write(fd, view)
                view = view[written:]
        except OSError as exc:
            raise ConnectionLost(f"The pipe link broke while writing: {exc}.", "Connect again.") from exc

    def read(self, timeout: float) -> bytes:
        fd = self._rfd
        if fd is None or not self._opened:
            raise ConnectionLost("The pipe link is closed.", "Connect again.")
        try:
            ready, _, _ = select.select([fd], [], [], timeout)
            if not ready:
                return b""
            data = os.read(fd, 4096)
        except (OSError, ValueError) as exc:
            raise ConnectionLost(f"The pipe link broke while reading: {exc}.", "Connect again.") from exc
        if not data:
            raise ConnectionLost("The other end of the pipe link closed it.", "Connect again.")
        return data


def pipe_pair() -> tuple[PipeTransport, tuple[int, int]]:
    """Two pipes crossed over: the host's transport and the device's ``(read_fd, write_fd)``."""
    host_r, dev_w = os.pipe()
    dev_r, host_w = os.pipe()
    return PipeTransport(host_r, host_w), (dev_r, dev_w)
