"""Errors of the export stage (they extend ``embroform.errors``).

::

    StageError
    └── ExportError            a machine file could not be written
        ├── FormatRefused      the format would cut or corrupt this design's lacing
        ├── VerificationError  a written file, read back, does not match the plan
        └── DecodeError        a machine file is malformed (independent decoder)
"""

from __future__ import annotations

from ..errors import StageError


class ExportError(StageError):
    """A machine file could not be written."""

    stage = "export"


class FormatRefused(ExportError):
    """The format cannot carry this design without cutting or corrupting the lacing."""


class VerificationError(ExportError):
    """The file read back by the independent decoder does not match the stitch plan."""


class DecodeError(ExportError):
    """The bytes are not a valid file of the format."""
