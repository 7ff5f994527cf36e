"""Helpers shared by the subcommand modules."""

from __future__ import annotations

import argparse
import os
from pathlib import Path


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
