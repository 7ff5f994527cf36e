"""Stations: one laser, one embroidery machine and the terminal in front of them.

A station is a row of the job database (``embroform station add``): the
laser's serial port and rate, the embroidery machine's volume (a mount point,
or ``auto`` for the first removable volume that looks like an embroidery
stick), and the hoop and material loaded there. :func:`check_station` looks at
both machines without changing anything: the laser's port is opened with DTR
low and never reset, GRBL's version, state and the settings that matter are
read (``$30`` full power, ``$32`` laser mode, ``$130``/``$131`` travel against
the hoop); the volume is found and said writable with its free space. Nothing
is written to either machine.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from embroform.errors import EmbroFormError, InputError
from embroform.params import MATERIALS, parse_hoop

from .db import JobDB, now
from .devices import DESIGN_SUFFIXES
from .errors import JobError, JobNotFound

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,39}$")
"""A station's name: letters, digits, ``_ . -``, at most 40 characters."""

STICK_SUFFIXES = (*DESIGN_SUFFIXES, ".inf")
"""Files that make a volume look like an embroidery machine's stick: designs and their INF."""

MIN_FREE_BYTES = 2 * 2**20
"""Free space below which a volume is called full (a design and its INF are far smaller)."""


class StationError(JobError):
    """A station that cannot be added, found or used as asked."""

    exit_code = InputError.exit_code


@dataclass(frozen=True)
class Station:
    """One station's record."""

    name: str
    laser_port: str
    baud: int
    embroidery: str
    """Mount point of the embroidery machine's volume, or ``auto``."""
    hoop: str
    material: str


def add_station(db: JobDB, station: Station) -> Station:
    """Store a new station (refusing a bad name, hoop, material or a name in use)."""
    if not NAME.match(station.name):
        raise StationError(f"'{station.name}' is not a usable station name.",
                           "Use letters, digits, '_', '.' and '-', at most 40 characters (e.g. bench-1).")
    if not station.laser_port.strip():
        raise StationError("The station needs the laser's serial port.", "Give --laser PORT ('embroform devices' lists ports).")
    if station.baud <= 0:
        raise StationError(f"Baud rate {station.baud} is not a rate.", "GRBL 1.1 uses 115200.")
    if station.embroidery != "auto" and not Path(station.embroidery).is_absolute():
        raise StationError(f"The embroidery volume '{station.embroidery}' is not an absolute path.",
                           "Give the volume's mount point (e.g. /media/shop/EMB) or 'auto'.")
    try:
        parse_hoop(station.hoop)
    except EmbroFormError as exc:
        raise StationError(exc.message, exc.hint) from exc
    if station.material not in MATERIALS and not db.query("SELECT key FROM materials WHERE key = ?", (station.material,)):
        raise StationError(f"Unknown material '{station.material}'.", f"Use one of: {', '.join(MATERIALS)}.")
    with db.write("add a station") as conn:
        if conn.execute("SELECT 1 FROM stations WHERE name = ?", (station.name,)).fetchone():
            raise StationError(f"A station named '{station.name}' exists already.",
                               f"Remove it first (embroform station remove {station.name}) or pick another name.")
        conn.execute("INSERT INTO stations (name, laser_port, baud, embroidery, hoop, material, created_at) "
                     "VALUES (?, ?, ?, ?, ?, ?, ?)", (*asdict(station).values(), now()))
        db.event(None, "station_added", **asdict(station))
    return station


def stations(db: JobDB) -> list[Station]:
    """Every station, by name."""
    return [_station(row) for row in db.query("SELECT * FROM stations ORDER BY name")]


def station(db: JobDB, name: str) -> Station:
    """The station called ``name``."""
    rows = db.query("SELECT * FROM stations WHERE name = ?", (name,))
    if not rows:
        known = ", ".join(s.name for s in stations(db)) or "none yet"
        raise JobNotFound(f"There is no station '{name}' (stations: {known}).",
                          "Add it with: embroform station add NAME --laser PORT --embroidery PATH|auto")
    return _station(rows[0])


def remove_station(db: JobDB, name: str) -> None:
    station(db, name)
    with db.write("remove a station") as conn:
        conn.execute("DELETE FROM stations WHERE name = ?", (name,))
        db.event(None, "station_removed", name=name)


def _station(row: dict[str, Any]) -> Station:
    return Station(row["name"], row["laser_port"], int(row["baud"]), row["embroidery"], row["hoop"], row["material"])


# ------------------------------------------------------------------ volumes

def looks_like_a_stick(path: Path) -> bool:
    """Whether a volume holds embroidery designs at its top or one folder down."""
    try:
        entries = list(path.iterdir())
        entries += [e for d in entries if d.is_dir() for e in d.iterdir()]
    except OSError:
        return False
    return any(e.suffix.lower() in STICK_SUFFIXES for e in entries)


def find_volume(spec: str, volumes: Callable[[], list[str]] | None = None) -> Path:
    """The embroidery volume of a station: its path, or with ``auto`` the first removable
    volume holding designs (else the only removable volume).

    Raises
    ------
    StationError
        No such folder, or no removable volume to choose.
    """
    if spec != "auto":
        path = Path(spec)
        if not path.is_dir():
            raise StationError(f"The embroidery volume {path} is not there (no such folder).",
                               "Plug in the machine's stick (or switch the machine on) and check the mount point.")
        return path
    if volumes is None:
        from controller.discovery import removable_volumes

        def volumes() -> list[str]:
            return [c.path for c in removable_volumes()]

    found = [Path(p) for p in volumes()]
    sticks = [p for p in found if looks_like_a_stick(p)]
    if sticks:
        return sticks[0]
    if len(found) == 1:
        return found[0]
    raise StationError(
        "No removable volume looks like an embroidery stick" + (f" (found {', '.join(map(str, found))})" if found else "")
        + ".", "Plug in the stick, or give its mount point with --embroidery PATH instead of 'auto'.")


@dataclass(frozen=True)
class VolumeCheck:
    path: str
    writable: bool
    free_bytes: int
    problems: tuple[str, ...] = ()


def check_volume(path: Path) -> VolumeCheck:
    """Writable and free space of a volume, read without writing to it."""
    problems = []
    try:
        st = os.statvfs(path)
        read_only = bool(st.f_flag & os.ST_RDONLY)
        free = shutil.disk_usage(path).free
    except OSError as exc:
        return VolumeCheck(str(path), False, 0, (f"the volume {path} cannot be read: {exc.strerror}",))
    writable = not read_only and os.access(path, os.W_OK)
    if not writable:
        problems.append(f"the volume {path} is read-only"
                        + (" (mounted read-only, or the stick's lock switch is on)" if read_only else " for this user"))
    if free < MIN_FREE_BYTES:
        problems.append(f"the volume {path} is full ({free / 2**20:.1f} MiB free; a design needs up to "
                        f"{MIN_FREE_BYTES / 2**20:.0f} MiB)")
    return VolumeCheck(str(path), writable, int(free), tuple(problems))


# ------------------------------------------------------------------ lasers

@dataclass(frozen=True)
class LaserCheck:
    port: str
    version: str | None = None
    state: str | None = None
    laser_mode: bool | None = None
    max_power: float | None = None
    travel_mm: tuple[float, float] | None = None
    problems: tuple[str, ...] = ()


def check_laser(port: str, baud: int, hoop: str, transport_factory: Callable[..., Any] | None = None) -> LaserCheck:
    """Connect without resetting, read the version, state and settings; nothing is sent that moves or changes it."""
    from controller.errors import DeviceError
    from controller.grbl.driver import GrblDriver
    from controller.transports import SerialTransport

    factory = transport_factory or SerialTransport
    driver = GrblDriver(factory(port, baud))
    try:
        info = driver.connect(reset_if_silent=False)
    except DeviceError as exc:
        return LaserCheck(port, problems=(f"{exc.message} {exc.hint}".strip(),))
    finally:
        driver.close()
    problems = []
    travel = (float(info.settings.get(130, 0)), float(info.settings.get(131, 0)))
    if not info.laser_mode:
        problems.append(f"laser mode is off ($32={info.settings.get(32, 0):g}): send '$32=1' once")
    if info.max_power <= 0:
        problems.append(f"full power $30 is {info.max_power:g}: set it to the S value of full power ('$30=1000')")
    h = parse_hoop(hoop)
    if travel[0] < h.width_mm or travel[1] < h.height_mm:
        problems.append(f"the travel $130 x $131 = {travel[0]:g} x {travel[1]:g} mm is smaller than the "
                        f"{h.name} hoop's field ({h.width_mm:g} x {h.height_mm:g} mm) that the layout fills")
    if info.state == "Alarm":
        problems.append("the laser is in alarm: check it, then home or unlock it")
    return LaserCheck(port, info.version, info.state, info.laser_mode, info.max_power, travel, tuple(problems))


@dataclass(frozen=True)
class StationCheck:
    station: Station
    laser: LaserCheck
    volume: VolumeCheck | None
    problems: tuple[str, ...] = field(default=())

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict[str, Any]:
        return {"station": asdict(self.station), "laser": asdict(self.laser),
                "embroidery": asdict(self.volume) if self.volume else None,
                "ok": self.ok, "problems": list(self.problems)}


def check_station(st: Station, *, transport_factory: Callable[..., Any] | None = None,
                  volumes: Callable[[], list[str]] | None = None) -> StationCheck:
    """Both machines of a station, looked at without changing them."""
    laser = check_laser(st.laser_port, st.baud, st.hoop, transport_factory)
    problems = [f"laser: {p}" for p in laser.problems]
    volume = None
    try:
        volume = check_volume(find_volume(st.embroidery, volumes))
        problems += [f"embroidery: {p}" for p in volume.problems]
    except StationError as exc:
        problems.append(f"embroidery: {exc.message} {exc.hint}")
    return StationCheck(st, laser, volume, tuple(problems))
