"""Subcommands of this group (owner: see the module's issue). Placeholder: registers nothing yet."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction, formatter: type) -> None:
    """Add this group's subcommands to the parser."""
