"""Finding the shop's machines: serial ports, USB devices, removable volumes.

:func:`discover` lists candidates without opening anything: serial ports with
their USB VID:PID (pyserial's ``list_ports``), USB devices through pyusb
(known laser-controller bridge chips, USB mass storage), and mounted
removable volumes (where an embroidery design goes). Where pyusb has no
backend (libusb missing) the USB part is skipped with a note saying so; the
other two still work.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

KNOWN_CHIPS: dict[tuple[int, int], str] = {
    (0x1A86, 0x7523): "CH340",
    (0x1A86, 0x5523): "CH341",
    (0x1A86, 0x55D4): "CH9102",
    (0x0403, 0x6001): "FTDI FT232R",
    (0x0403, 0x6010): "FTDI FT2232",
    (0x0403, 0x6014): "FTDI FT232H",
    (0x0403, 0x6015): "FTDI FT231X",
    (0x10C4, 0xEA60): "Silicon Labs CP210x",
    (0x2341, 0x0001): "Arduino Uno",
    (0x2341, 0x0043): "Arduino Uno R3",
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2A03, 0x0043): "Arduino Uno R3 (arduino.org)",
}
"""USB-serial bridges and boards that GRBL laser controllers are built on."""

KNOWN_VENDORS = {0x1A86: "WCH", 0x0403: "FTDI", 0x10C4: "Silicon Labs", 0x2341: "Arduino", 0x2A03: "Arduino"}

MASS_STORAGE_CLASS = 0x08

REMOVABLE_FS = {"vfat", "exfat", "msdos", "fat", "fat32", "ntfs", "fuseblk", "hfs", "hfsplus"}


@dataclass(frozen=True)
class Candidate:
    """One thing that may be a machine, or a machine's volume."""

    kind: str
    """``"serial"``, ``"usb"`` or ``"volume"``."""
    path: str
    """Port path, ``bus:address``, or mount point."""
    description: str
    vid: int | None = None
    pid: int | None = None
    chip: str | None = None
    """Name of a known bridge chip or board."""
    role: str = "unknown"
    """Best guess: ``"laser"`` (a GRBL-style bridge), ``"storage"`` (USB stick or
    machine storage), ``"volume"`` (a mounted removable volume), ``"unknown"``."""

    @property
    def vid_pid(self) -> str | None:
        if self.vid is None or self.pid is None:
            return None
        return f"{self.vid:04x}:{self.pid:04x}"

    def to_dict(self) -> dict:
        data = asdict(self)
        data["vid_pid"] = self.vid_pid
        return data


@dataclass(frozen=True)
class Discovery:
    """What :func:`discover` found, and notes on what it could not look at."""

    candidates: tuple[Candidate, ...]
    notes: tuple[str, ...]

    def to_dict(self) -> dict:
        return {"candidates": [c.to_dict() for c in self.candidates], "notes": list(self.notes)}


def _chip(vid: int | None, pid: int | None) -> str | None:
    if vid is None:
        return None
    return KNOWN_CHIPS.get((vid, pid or 0)) or (f"{KNOWN_VENDORS[vid]} device" if vid in KNOWN_VENDORS else None)


def serial_candidates(comports: Callable[[], Iterable] | None = None) -> list[Candidate]:
    """Serial ports, with VID:PID and a role guess for USB-serial bridges."""
    if comports is None:
        from serial.tools import list_ports

        comports = list_ports.comports
    out = []
    for port in comports():
        vid, pid = getattr(port, "vid", None), getattr(port, "pid", None)
        chip = _chip(vid, pid)
        desc = getattr(port, "description", None) or getattr(port, "product", None) or "serial port"
        out.append(Candidate("serial", port.device, str(desc), vid, pid, chip, "laser" if chip else "unknown"))
    return out


def usb_candidates(find: Callable[..., Iterable] | None = None) -> tuple[list[Candidate], list[str]]:
    """USB devices via pyusb: known laser bridges and mass-storage devices.

    Returns the candidates and notes (a missing backend, devices that could
    not be inspected).
    """
    try:
        import usb.core
    except ImportError:  # pragma: no cover - pyusb is a dependency
        return [], ["pyusb is not installed: USB devices are not listed."]
    find = find or usb.core.find
    try:
        devices = list(find(find_all=True))
    except usb.core.NoBackendError:
        return [], [
            "pyusb found no USB backend (libusb is not installed), so USB devices are not listed "
            "directly; serial ports and mounted volumes are still shown. Install libusb "
            "(Debian/Ubuntu: 'apt install libusb-1.0-0'; macOS: 'brew install libusb') to list them."
        ]
    except usb.core.USBError as exc:
        return [], [f"USB devices could not be listed: {exc}."]
    out, notes, private = [], [], 0
    for dev in devices:
        vid, pid = int(dev.idVendor), int(dev.idProduct)
        chip = _chip(vid, pid)
        storage = int(getattr(dev, "bDeviceClass", 0) or 0) == MASS_STORAGE_CLASS
        if not storage:
            try:
                storage = any(
                    intf.bInterfaceClass == MASS_STORAGE_CLASS for cfg in dev for intf in cfg
                )
            except (usb.core.USBError, NotImplementedError, ValueError, TypeError):
                private += 1
        if not (chip or storage):
            continue
        where = f"{getattr(dev, 'bus', '?')}:{getattr(dev, 'address', '?')}"
        role = "laser" if chip else "storage"
        text = chip or "USB mass storage"
        out.append(Candidate("usb", where, text, vid, pid, chip, role))
    if private:
        notes.append(f"{private} USB device(s) could not be inspected (permissions); they may be missing.")
    return out, notes


def removable_volumes(mounts: str | Path = "/proc/mounts", sys_block: str | Path = "/sys/block") -> list[Candidate]:
    """Mounted removable volumes (Linux: ``/proc/mounts`` + ``removable`` flag; macOS: ``/Volumes``)."""
    out = []
    if sys.platform == "darwin":
        for entry in sorted(Path("/Volumes").glob("*")):
            if entry.is_dir() and not entry.is_symlink():
                out.append(Candidate("volume", str(entry), f"volume {entry.name}", role="volume"))
        return out
    try:
        lines = Path(mounts).read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return out
    for line in lines:
        parts = line.split()
        if len(parts) < 3 or not parts[0].startswith("/dev/"):
            continue
        device, point, fstype = parts[0], parts[1].replace("\\040", " "), parts[2]
        disk = _disk_of(Path(device).name)
        flag = Path(sys_block) / disk / "removable"
        removable = False
        try:
            removable = flag.read_text().strip() == "1"
        except OSError:
            removable = False
        media = point.startswith(("/media/", "/run/media/", "/mnt/"))
        if not (removable or (media and fstype in REMOVABLE_FS)):
            continue
        try:
            free = shutil.disk_usage(point).free
            extra = f", {free / 1e9:.1f} GB free"
        except OSError:
            extra = ""
        out.append(Candidate("volume", point, f"{fstype} on {device}{extra}", role="volume"))
    return out


def _disk_of(name: str) -> str:
    """``sdb1`` → ``sdb``, ``mmcblk0p1`` → ``mmcblk0``, ``nvme0n1p2`` → ``nvme0n1``."""
    if name.startswith(("mmcblk", "nvme")) and "p" in name[4:]:
        return name[: name.rindex("p")]
    return name.rstrip("0123456789") or name


def discover(
    *,
    comports: Callable[[], Iterable] | None = None,
    usb_find: Callable[..., Iterable] | None = None,
    mounts: str | Path = "/proc/mounts",
    sys_block: str | Path = "/sys/block",
) -> Discovery:
    """List candidate machines and volumes (nothing is opened or written)."""
    notes: list[str] = []
    candidates = serial_candidates(comports)
    usb, usb_notes = usb_candidates(usb_find)
    notes += usb_notes
    # a bridge already listed as a serial port is not listed again as a USB device
    seen = {(c.vid, c.pid) for c in candidates if c.vid is not None}
    candidates += [c for c in usb if (c.vid, c.pid) not in seen or c.role == "storage"]
    candidates += removable_volumes(mounts, sys_block)
    if sys.platform.startswith("win"):
        notes.append("Removable volumes are not listed on Windows; give the drive letter (E:\\) yourself.")
    if not candidates:
        notes.append("Nothing found. Is the machine plugged in and switched on? "
                     "'embroform laser simulate' starts a simulated laser to try the driver.")
    return Discovery(tuple(candidates), tuple(notes))
