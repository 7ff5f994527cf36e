"""Helpers shared by the subcommand modules."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from jobs.db import JobDB

DATABASE_ENV = "EMBROFORM_DATABASE"


def data_dir(args: argparse.Namespace) -> Path:
    """The application's state folder: ``--data-dir``, ``$EMBROFORM_DATA``,
    or ``$XDG_DATA_HOME/embroform`` (``~/.local/share/embroform``)."""
    if getattr(args, "data_dir", None):
        return Path(args.data_dir).expanduser().resolve()
    env = os.environ.get("EMBROFORM_DATA")
    if env:
        return Path(env).expanduser().resolve()
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "embroform"


def database(args: argparse.Namespace) -> str | None:
    """The shared job database: ``--database URL`` or ``$EMBROFORM_DATABASE``; ``None``: the
    SQLite file of the data folder."""
    return getattr(args, "database", None) or os.environ.get(DATABASE_ENV) or None


def open_db(args: argparse.Namespace) -> JobDB:
    """The job database the command line names (see :func:`data_dir` and :func:`database`)."""
    return JobDB.in_folder(data_dir(args), database=database(args))
