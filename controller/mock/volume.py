"""A USB volume with faults: full, read-only, vanishing, corrupting.

:class:`FaultyFs` is injected into :class:`~controller.transports.FolderTransport`
in place of the real file-system calls; it raises the ``OSError`` a real
stick would (``ENOSPC``, ``EROFS``, ``EIO``) at the moment it would.
"""

from __future__ import annotations

import errno
import shutil
from dataclasses import dataclass
from pathlib import Path

from ..transports import FsOps


@dataclass(frozen=True)
class VolumeFaults:
    """What goes wrong with the volume.

    Attributes
    ----------
    full_after : int or None
        Writes fail with ENOSPC once this many bytes were written.
    free_bytes : int or None
        Free space to report (the real figure otherwise).
    read_only : bool
        Creating a file fails with EROFS (a write-protected stick).
    vanish_after : int or None
        After this many bytes the volume is unplugged: its folder disappears
        and the write fails with EIO.
    corrupt_readback : bool
        Reads return the data with one byte changed (a failing stick).
    """

    full_after: int | None = None
    free_bytes: int | None = None
    read_only: bool = False
    vanish_after: int | None = None
    corrupt_readback: bool = False


class FaultyFs(FsOps):
    """File-system calls that fail as :class:`VolumeFaults` says."""

    def __init__(self, root: str | Path, faults: VolumeFaults) -> None:
        self.root = Path(root)
        self.faults = faults
        self.written = 0

    def create_exclusive(self, path: Path) -> int:
        if self.faults.read_only:
            raise OSError(errno.EROFS, "Read-only file system", str(path))
        if not self.root.exists():
            raise OSError(errno.ENOENT, "No such file or directory", str(path))
        return super().create_exclusive(path)

    def write(self, fd: int, data: bytes) -> int:
        faults = self.faults
        limit = None
        for cap in (faults.full_after, faults.vanish_after):
            if cap is not None:
                limit = cap if limit is None else min(limit, cap)
        if limit is not None and self.written + len(data) > limit:
            room = max(0, limit - self.written)
            if room:
                self.written += super().write(fd, bytes(data[:room]))
            if faults.vanish_after is not None and limit == faults.vanish_after:
                shutil.rmtree(self.root, ignore_errors=True)
                raise OSError(errno.EIO, "Input/output error")
            raise OSError(errno.ENOSPC, "No space left on device")
        count = super().write(fd, data)
        self.written += count
        return count

    def free_bytes(self, root: Path) -> int:
        if not self.root.exists():
            raise OSError(errno.ENOENT, "No such file or directory", str(root))
        if self.faults.free_bytes is not None:
            return self.faults.free_bytes
        return super().free_bytes(root)

    def read_bytes(self, path: Path) -> bytes:
        data = super().read_bytes(path)
        if self.faults.corrupt_readback and data:
            middle = len(data) // 2
            data = data[:middle] + bytes([data[middle] ^ 0x55]) + data[middle + 1:]
        return data
