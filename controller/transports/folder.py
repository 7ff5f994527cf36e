"""The file transport of USB storage: a mounted volume (a stick, or a machine's own storage)."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path

from ..errors import DeliveryError


class FsOps:
    """The file-system calls :class:`FolderTransport` makes, as one object.

    The real calls by default; a mock volume subclasses it to inject faults
    (a full or read-only volume, a volume that vanishes, corrupted reads), so
    the delivery code is tested through the same path it uses on a real stick.
    """

    def create_exclusive(self, path: Path) -> int:
        return os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o644)

    def write(self, fd: int, data: bytes) -> int:
        return os.write(fd, data)

    def fsync(self, fd: int) -> None:
        os.fsync(fd)

    def close(self, fd: int) -> None:
        os.close(fd)

    def replace(self, src: Path, dst: Path) -> None:
        os.replace(src, dst)

    def read_bytes(self, path: Path) -> bytes:
        """Read a file, first asking the kernel to drop its cached pages (where it can),
        so that a read-back after a write comes from the device, not from memory."""
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_BINARY", 0))
        try:
            if hasattr(os, "posix_fadvise"):
                os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED)
            chunks = []
            while chunk := os.read(fd, 1 << 20):
                chunks.append(chunk)
            return b"".join(chunks)
        finally:
            os.close(fd)

    def unlink(self, path: Path) -> None:
        path.unlink()

    def free_bytes(self, root: Path) -> int:
        return shutil.disk_usage(root).free

    def fsync_dir(self, root: Path) -> None:
        if sys.platform.startswith("win"):
            return  # directories cannot be opened for fsync on Windows
        fd = os.open(root, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def sync(self) -> None:
        if hasattr(os, "sync"):
            os.sync()


def _explain(exc: OSError, root: Path, action: str) -> DeliveryError:
    code = exc.errno
    if code == errno.ENOSPC or code == getattr(errno, "EDQUOT", -1):
        return DeliveryError(
            f"The volume {root} is full: could not {action}.",
            "Free space on the stick (delete old designs) or use another one; nothing was left "
            "half-written.",
        )
    if code in (errno.EROFS, errno.EACCES, errno.EPERM):
        return DeliveryError(
            f"The volume {root} is read-only or not writable: could not {action}.",
            "Check the stick's write-protect switch and that it is mounted read-write; nothing "
            "was written.",
        )
    if code in (errno.ENOENT, errno.ENODEV, errno.EIO, errno.ENXIO):
        return DeliveryError(
            f"The volume {root} went away: could not {action} ({exc.strerror}).",
            "Plug the stick in again and deliver the design again; a partial file may need "
            "deleting on the machine.",
        )
    return DeliveryError(f"Could not {action} on {root}: {exc.strerror or exc}.", "Check the volume.")


class FolderTransport:
    """A mounted volume reached through files.

    Parameters
    ----------
    root : path
        The volume's mount point (or any folder standing in for it). Nothing
        is written outside it: names are single path components, checked by
        the caller and again here.
    fs : FsOps
        The file-system calls (injected for fault tests).
    """

    def __init__(self, root: str | Path, fs: FsOps | None = None) -> None:
        self.root = Path(root)
        self.name = str(self.root)
        self.fs = fs or FsOps()

    def _path(self, name: str) -> Path:
        if not name or Path(name).name != name or name in (".", ".."):
            raise DeliveryError(f"{name!r} is not a plain file name.", "Give a name without folders.")
        return self.root / name

    def check(self) -> None:
        """Raise :class:`DeliveryError` unless the volume is an existing folder."""
        if not self.root.exists():
            raise DeliveryError(
                f"The target volume {self.root} does not exist (not mounted, or unplugged).",
                "Plug in the stick or the machine's USB storage and give its mount point "
                "('embroform devices' lists removable volumes).",
            )
        if not self.root.is_dir():
            raise DeliveryError(f"The target {self.root} is not a folder.", "Give the volume's mount point.")

    def free_bytes(self) -> int:
        try:
            return self.fs.free_bytes(self.root)
        except OSError as exc:
            raise _explain(exc, self.root, "read its free space") from exc

    def exists(self, name: str) -> bool:
        return self._path(name).exists()

    def list_names(self) -> list[str]:
        try:
            return sorted(p.name for p in self.root.iterdir())
        except OSError as exc:
            raise _explain(exc, self.root, "list its files") from exc

    def write_atomic(self, name: str, data: bytes, tmp_name: str) -> Path:
        """Write ``data`` under ``tmp_name``, fsync it, rename it to ``name``, fsync the folder.

        On any failure the temporary file is removed and a
        :class:`DeliveryError` explains what happened.
        """
        tmp = self._path(tmp_name)
        final = self._path(name)
        fd = None
        try:
            fd = self.fs.create_exclusive(tmp)
            view = memoryview(data)
            while view:
                written = self.fs.write(fd, view)
                if written <= 0:
                    raise OSError(errno.EIO, "short write")
                view = view[written:]
            self.fs.fsync(fd)
            self.fs.close(fd)
            fd = None
            self.fs.replace(tmp, final)
            self.fs.fsync_dir(self.root)
        except OSError as exc:
            if fd is not None:
                try:
                    self.fs.close(fd)
                except OSError:
                    pass  # the descriptor is dead already; the unlink below is what matters
            try:
                self.fs.unlink(tmp)
            except OSError:
                pass  # nothing was created, or the volume is gone with it
            raise _explain(exc, self.root, f"write {name}") from exc
        return final

    def read(self, name: str) -> bytes:
        try:
            return self.fs.read_bytes(self._path(name))
        except OSError as exc:
            raise _explain(exc, self.root, f"read back {name}") from exc

    def remove(self, name: str) -> None:
        try:
            self.fs.unlink(self._path(name))
        except FileNotFoundError:
            return
        except OSError as exc:
            raise _explain(exc, self.root, f"remove {name}") from exc

    def sync(self) -> None:
        try:
            self.fs.sync()
        except OSError as exc:
            raise _explain(exc, self.root, "flush it") from exc

    def eject(self) -> str:
        """Unmount the volume where the platform allows; returns what was done.

        Only a real mount point is ejected (``udisksctl`` on Linux, ``diskutil``
        on macOS); a plain folder is left alone. Failing to eject is reported,
        not raised: the file is already verified and synced.
        """
        if not os.path.ismount(self.root):
            return f"not ejected: {self.root} is not a mount point"
        if sys.platform == "darwin" and shutil.which("diskutil"):
            command = ["diskutil", "eject", str(self.root)]
        elif sys.platform.startswith("linux") and shutil.which("udisksctl"):
            source = _mount_source(self.root)
            if source is None:
                return f"not ejected: no block device found for {self.root}"
            command = ["udisksctl", "unmount", "--block-device", source]
        else:
            return "not ejected: no eject tool on this platform; use the system's safe-removal"
        try:
            done = subprocess.run(command, capture_output=True, text=True, timeout=30, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return f"not ejected: {command[0]} failed ({exc})"
        if done.returncode != 0:
            return f"not ejected: {command[0]} said {done.stderr.strip() or done.stdout.strip()}"
        return f"ejected {self.root}"


def _mount_source(root: Path) -> str | None:
    try:
        with open("/proc/mounts", encoding="utf-8") as handle:
            for line in handle:
                parts = line.split()
                if len(parts) >= 2 and Path(parts[1].replace("\\040", " ")) == root.resolve():
                    return parts[0]
    except OSError:
        return None
    return None
