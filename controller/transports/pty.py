"""A pseudo-terminal: the device side keeps the master, the host opens the slave path."""

from __future__ import annotations

import os
import tty


class PseudoTerminal:
    """An ``os.openpty()`` pair in raw mode.

    The device (a simulator) reads and writes :attr:`master_fd`; a host opens
    :attr:`path` with :class:`~controller.transports.SerialTransport`, so the
    real pyserial code runs. The slave descriptor is kept open here so that the
    master does not see end-of-file between host connections.
    """

    def __init__(self) -> None:
        self.master_fd, self._slave_fd = os.openpty()
        tty.setraw(self._slave_fd)
        self.path = os.ttyname(self._slave_fd)

    def close(self) -> None:
        """Close both ends: a connected host sees the link drop."""
        for attr in ("master_fd", "_slave_fd"):
            fd = getattr(self, attr)
            if fd is not None and fd >= 0:
                setattr(self, attr, -1)
                try:
                    os.close(fd)
                except OSError:
                    pass  # already closed
