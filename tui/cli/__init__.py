"""The ``embroform`` command line: one entry point for every capability.

Each group of subcommands lives in its own module with a ``register(sub)``
function; this module owns the global options and error handling:
an ``EmbroFormError`` prints one paragraph (what is wrong, what to do) and
exits non-zero; a traceback is shown only with ``--debug``.
"""

from __future__ import annotations

import argparse
import os
import sys
import textwrap
from collections.abc import Sequence

from embroform import __version__
from embroform.errors import EmbroFormError

from . import dashboard_cmd, device_cmds, job_cmds, pipeline_cmds, station_cmds

GROUPS = (pipeline_cmds, job_cmds, station_cmds, device_cmds, dashboard_cmd)

DESCRIPTION = """\
EmbroForm turns a closed 3D mesh into a soft pull-up object: a laser-cut sheet
with a machine-embroidered lacing that, when pulled, seams the sheet back into
the 3D shape (Jiang, Zhang, Steimle: EmbroForm).

Typical use:
  embroform run example:pebble --out out/        the whole pipeline on a built-in shape
  embroform run MESH --out DIR --until flatten   stop after a stage
  embroform submit meshes/ && embroform worker --burst
  embroform dashboard --mock                     the operator's dashboard against mock machines

Every command honours --data-dir (or EMBROFORM_DATA) for the application's state,
and --database (or EMBROFORM_DATABASE) for a shared PostgreSQL job database.
"""


class _Formatter(argparse.RawDescriptionHelpFormatter):
    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=32, width=min(100, _term_width()))


def _term_width() -> int:
    try:
        return os.get_terminal_size().columns
    except OSError:
        return 100


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="embroform",
        description=DESCRIPTION,
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"embroform {__version__}")
    parser.add_argument(
        "--data-dir",
        metavar="DIR",
        default=None,
        help="where the application keeps its state (job database, job files); "
        "default: $EMBROFORM_DATA or the user's data folder",
    )
    parser.add_argument(
        "--database",
        metavar="URL",
        default=None,
        help="a shared PostgreSQL job database (postgresql://USER@HOST:PORT/DBNAME) for several stations "
        "and compute hosts; default: $EMBROFORM_DATABASE, else the SQLite file in the data folder",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", title="commands")
    for group in GROUPS:
        group.register(sub, _Formatter)
    return parser


def format_error(exc: EmbroFormError) -> str:
    text = f"error: {exc.message}"
    if exc.hint:
        text += f" {exc.hint}"
    return textwrap.fill(text, width=min(100, _term_width()), break_on_hyphens=False)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except EmbroFormError as exc:
        if args.debug:
            raise
        print(format_error(exc), file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("error: interrupted.", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - last-resort boundary of the CLI
        if args.debug:
            raise
        print(
            f"error: internal error ({type(exc).__name__}: {exc}). This is a bug in embroform; "
            "rerun with --debug for the traceback and report it.",
            file=sys.stderr,
        )
        return 1


def entry() -> None:  # pragma: no cover - console script shim
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
