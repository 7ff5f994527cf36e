"""Piecewise-developable segmentation (paper section 4.1).

OWNER: geometry helper — implementation pending. The types below are the
contract that later stages (flatten, graph, layout) code against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Segmentation:
    """Face labels of a piecewise-developable segmentation.

    Attributes
    ----------
    labels : (m,) int64
        Patch index of each mesh face, in ``[0, n_patches)``; every patch is a
        connected topological disk.
    n_patches : int
        Number of patches.
    method : str
        ``"dcharts"`` (built in) or ``"labels-file"`` (imported).
    """

    labels: np.ndarray
    n_patches: int
    method: str
