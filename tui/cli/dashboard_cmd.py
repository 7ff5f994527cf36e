"""``embroform dashboard``: the operator's terminal dashboard (owner: issue 8).

Textual is imported only inside the handler, so every other command starts
without it.
"""

from __future__ import annotations

import argparse

from embroform.errors import InputError

from .common import data_dir, database

DESCRIPTION = """\
The operator's dashboard at the machines: the job queue, each job's stage
pictures and step guide (what to do, with which material and settings, a
checklist, start on the machine / confirm / redo), the machines' state with
progress, ETA, pause, resume and abort, and the job database's events live.

Keys: 1-4 switch tabs, ? shows every key, ctrl+p opens the command palette,
q quits (asking first while a machine is running).

  embroform dashboard --station bench-1
                                 the real job database with a station's laser
                                 and embroidery machine (embroform station add)
  embroform dashboard --mock     the real job database with the mock laser and
                                 embroidery machine (try everything safely)
  embroform dashboard --demo     sample jobs in memory, nothing is written
"""


def register(sub: argparse._SubParsersAction, formatter: type) -> None:
    """Add ``dashboard`` to the parser."""
    p = sub.add_parser(
        "dashboard",
        help="the operator's terminal dashboard (queue, step guide, machines, log)",
        description=DESCRIPTION,
        formatter_class=formatter,
    )
    p.add_argument("--mock", action="store_true",
                   help="drive the mock laser and mock embroidery machine instead of real ones")
    p.add_argument("--station", metavar="NAME", default=None,
                   help="drive this station's real laser and embroidery machine (see 'embroform station')")
    p.add_argument("--demo", action="store_true",
                   help="show sample jobs held in memory (no database, simulated machines)")
    p.add_argument("--workers", type=int, default=1, metavar="N",
                   help="compute worker processes to run while the dashboard is open (default 1; 0: none)")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    from ..app import run_dashboard

    if args.demo:
        from ..demo import demo_backend

        backend = demo_backend(data_dir(args))
    else:
        try:
            from ..adapters import open_backend
        except ImportError as exc:  # pragma: no cover - until jobs/ and controller/ land
            raise InputError(
                f"The dashboard's link to the job system is not available in this build ({exc}).",
                "Try 'embroform dashboard --demo' to see the dashboard with sample jobs.",
            ) from exc
        backend = open_backend(data_dir(args), mock=args.mock, workers=args.workers, station=args.station,
                               database=database(args))
    run_dashboard(backend)
    return 0
