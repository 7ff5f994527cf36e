"""Discovery of serial ports, USB devices and removable volumes (with injected system views)."""

from __future__ import annotations

from types import SimpleNamespace

import usb.core

from controller.discovery import (
    _disk_of,
    discover,
    removable_volumes,
    serial_candidates,
    usb_candidates,
)


def _ports():
    return [
        SimpleNamespace(device="/dev/ttyUSB0", vid=0x1A86, pid=0x7523, description="USB Serial", product=None),
        SimpleNamespace(device="/dev/ttyACM0", vid=0x2341, pid=0x0043, description="Arduino Uno", product=None),
        SimpleNamespace(device="/dev/ttyS0", vid=None, pid=None, description="n/a", product=None),
    ]


def test_serial_ports_with_vid_pid_and_role():
    found = serial_candidates(_ports)
    assert [(c.path, c.vid_pid, c.chip, c.role) for c in found] == [
        ("/dev/ttyUSB0", "1a86:7523", "CH340", "laser"),
        ("/dev/ttyACM0", "2341:0043", "Arduino Uno R3", "laser"),
        ("/dev/ttyS0", None, None, "unknown"),
    ]


def test_usb_devices_without_backend_give_a_clear_note():
    def no_backend(**kwargs):
        raise usb.core.NoBackendError("No backend available")

    found, notes = usb_candidates(no_backend)
    assert found == [] and "libusb" in notes[0] and "serial ports" in notes[0]


def test_usb_mass_storage_and_bridges():
    intf = SimpleNamespace(bInterfaceClass=8)
    devices = [
        SimpleNamespace(idVendor=0x0403, idProduct=0x6001, bDeviceClass=0, bus=1, address=2),
        _Iterable(0x0781, 0x5567, [[intf]]),
        _Iterable(0x046D, 0xC52B, [[SimpleNamespace(bInterfaceClass=3)]]),
    ]
    found, notes = usb_candidates(lambda **kw: devices)
    assert [(c.description, c.role, c.path) for c in found] == [
        ("FTDI FT232R", "laser", "1:2"),
        ("USB mass storage", "storage", "1:9"),
    ]
    assert len(notes) == 1 and "inspected" in notes[0]  # the FTDI object could not be iterated


class _Iterable:
    def __init__(self, vid, pid, configs):
        self.idVendor, self.idProduct, self.bDeviceClass = vid, pid, 0
        self.bus, self.address = 1, 9
        self._configs = configs

    def __iter__(self):
        return iter(self._configs)


def test_removable_volumes_from_mounts(tmp_path):
    media = tmp_path / "media"
    media.mkdir()
    mounts = tmp_path / "mounts"
    mounts.write_text(
        "/dev/sda2 / ext4 rw 0 0\n"
        f"/dev/sdb1 {media} vfat rw 0 0\n"
        "/dev/mmcblk0p1 /media/user/CARD vfat rw 0 0\n"
        "tmpfs /tmp tmpfs rw 0 0\n"
    )
    sys_block = tmp_path / "block"
    for disk, flag in (("sda", "0"), ("sdb", "1"), ("mmcblk0", "0")):
        (sys_block / disk).mkdir(parents=True)
        (sys_block / disk / "removable").write_text(flag + "\n")
    found = removable_volumes(mounts, sys_block)
    assert [c.path for c in found] == [str(media), "/media/user/CARD"]
    assert "free" in found[0].description and found[0].role == "volume"
    assert _disk_of("nvme0n1p2") == "nvme0n1" and _disk_of("sdc") == "sdc"


def test_discover_merges_and_notes(tmp_path):
    result = discover(comports=_ports, usb_find=lambda **kw: [], mounts=tmp_path / "none", sys_block=tmp_path)
    assert len(result.candidates) == 3
    data = result.to_dict()
    assert data["candidates"][0]["vid_pid"] == "1a86:7523"
    empty = discover(comports=list, usb_find=lambda **kw: [], mounts=tmp_path / "none", sys_block=tmp_path)
    assert empty.candidates == () and "simulate" in empty.notes[-1]


def test_discover_on_this_machine_does_not_fail():
    result = discover()
    assert isinstance(result.notes, tuple)
