"""Reading an external segmentation: one integer label per face.

This is the format EvoDevelop (the segmentation the paper uses) writes: the
patch label of every face of the mesh, in the mesh's face order, separated by
whitespace or newlines. :func:`embroform.segment.segmentation_from_labels`
then checks the labels against the mesh.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import LabelsError


def read_labels(path: str | Path) -> np.ndarray:
    """Read a face-labels file.

    Parameters
    ----------
    path : str or Path
        Text file with one non-negative integer per face, separated by
        whitespace or newlines.

    Returns
    -------
    (m,) int64
        The labels in file order.

    Raises
    ------
    LabelsError
        For a missing, unreadable or empty file, or a value that is not a
        non-negative integer (the message gives its line and position).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError as exc:
        raise LabelsError(f"Labels file '{path}' does not exist.", "Check the path given to --labels.") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise LabelsError(f"Labels file '{path}' could not be read: {exc}.", "Give a plain text file with one integer per face.") from exc
    values: list[int] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        for token in line.split():
            try:
                value = int(token)
            except ValueError:
                raise LabelsError(
                    f"Labels file '{path.name}', line {lineno}: '{token[:20]}' is not an integer (value number {len(values) + 1}).",
                    "The file must hold only integers, one per face, separated by spaces or newlines.",
                ) from None
            if value < 0:
                raise LabelsError(
                    f"Labels file '{path.name}', line {lineno}: label {value} is negative (value number {len(values) + 1}).",
                    "Patch labels are non-negative integers 0, 1, 2, ...",
                )
            values.append(value)
    if not values:
        raise LabelsError(f"Labels file '{path}' is empty.", "Write one integer label per face of the mesh.")
    return np.asarray(values, dtype=np.int64)
