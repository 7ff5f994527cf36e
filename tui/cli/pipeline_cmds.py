"""``embroform run`` and ``embroform example`` (owner: integrator)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction, formatter: type) -> None:
    pass
