"""``embroform station add|list|remove|check``: the shop's stations (see :mod:`jobs.stations`)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from embroform.params import DEFAULT_HOOP, DEFAULT_MATERIAL
from jobs import stations

from .common import open_db

DESCRIPTION = """\
A station is one laser cutter, one embroidery machine and the terminal in front
of them. Jobs' machine steps run on a station's machines:

  embroform station add bench-1 --laser /dev/ttyUSB0 --embroidery /media/shop/EMB
  embroform station check bench-1
  embroform step 12 start laser_cut --station bench-1
  embroform dashboard --station bench-1
"""


def cmd_add(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        st = stations.add_station(db, stations.Station(args.name, args.laser, args.baud, args.embroidery,
                                                       args.hoop, args.material))
    if not args.quiet:
        print(f"station {st.name}: laser {st.laser_port} at {st.baud} baud, embroidery {st.embroidery}, "
              f"hoop {st.hoop}, material {st.material}. Check it: embroform station check {st.name}")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        rows = stations.stations(db)
    if args.json:
        json.dump([asdict(s) for s in rows], sys.stdout, indent=2)
        print()
    elif not rows:
        print("no stations (add one: embroform station add NAME --laser PORT --embroidery PATH|auto)")
    else:
        print(f"{'NAME':<16} {'LASER':<22} {'BAUD':>7}  {'EMBROIDERY':<24} {'HOOP':<16} MATERIAL")
        for s in rows:
            print(f"{s.name:<16} {s.laser_port:<22} {s.baud:>7}  {s.embroidery:<24} {s.hoop:<16} {s.material}")
    return 0


def cmd_remove(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        stations.remove_station(db, args.name)
    if not args.quiet:
        print(f"station {args.name} removed")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    with open_db(args) as db:
        st = stations.station(db, args.name)
    result = stations.check_station(st)
    if args.json:
        json.dump(result.to_dict(), sys.stdout, indent=2)
        print()
    else:
        laser = result.laser
        if laser.version:
            print(f"laser       {laser.port}: GRBL {laser.version}, state {laser.state}, laser mode "
                  f"{'on' if laser.laser_mode else 'OFF'} ($32), full power $30={laser.max_power:g}, "
                  f"travel {laser.travel_mm[0]:g} x {laser.travel_mm[1]:g} mm ($130 x $131)")
        else:
            print(f"laser       {laser.port}: not reached")
        vol = result.volume
        if vol is not None:
            print(f"embroidery  {vol.path}: {'writable' if vol.writable else 'NOT writable'}, "
                  f"{vol.free_bytes / 2**20:,.0f} MiB free")
        for problem in result.problems:
            print(f"problem: {problem}", file=sys.stderr)
        if result.ok:
            print(f"station {st.name} is ready")
    return 0 if result.ok else 2


def register(sub: argparse._SubParsersAction, formatter: type) -> None:
    """Add ``station`` with its actions."""
    p = sub.add_parser("station", formatter_class=formatter, help="the shop's stations (a laser and an embroidery machine)",
                       description=DESCRIPTION)
    ssub = p.add_subparsers(dest="station_command", metavar="ACTION", title="actions")
    ssub.required = True

    a = ssub.add_parser("add", formatter_class=formatter, help="add a station",
                        description="Store a station in the job database (nothing is opened or written on the machines).")
    a.add_argument("name", help="the station's name (letters, digits, '_', '.', '-')")
    a.add_argument("--laser", required=True, metavar="PORT", help="the laser's serial port (see 'embroform devices')")
    a.add_argument("--baud", type=int, default=115200, help="the laser's link rate (GRBL 1.1: 115200)")
    a.add_argument("--embroidery", required=True, metavar="PATH|auto",
                   help="mount point of the embroidery machine's volume, or 'auto' for the first removable "
                   "volume holding embroidery designs")
    a.add_argument("--hoop", default=DEFAULT_HOOP, help=f"the hoop used there (default {DEFAULT_HOOP})")
    a.add_argument("--material", default=DEFAULT_MATERIAL, help=f"the sheet material loaded there (default {DEFAULT_MATERIAL})")
    a.set_defaults(func=cmd_add)

    c = ssub.add_parser("list", formatter_class=formatter, help="list the stations")
    c.add_argument("--json", action="store_true", help="machine-readable output")
    c.set_defaults(func=cmd_list)

    r = ssub.add_parser("remove", formatter_class=formatter, help="remove a station")
    r.add_argument("name")
    r.set_defaults(func=cmd_remove)

    k = ssub.add_parser(
        "check", formatter_class=formatter, help="look at a station's machines without changing them",
        description="Open the laser's port without resetting the controller (DTR low, no Ctrl-X), read\n"
        "GRBL's version, state and the settings that matter ($30 full power, $32 laser mode,\n"
        "$130/$131 travel against the hoop); find the embroidery volume (by path, or with 'auto' the\n"
        "first removable volume holding designs) and say whether it is writable and its free space.\n"
        "Nothing is written to either machine. Exit status 2 when anything is wrong, each problem\n"
        "said on its own line.",
    )
    k.add_argument("name")
    k.add_argument("--json", action="store_true", help="machine-readable output")
    k.set_defaults(func=cmd_check)
