"""The patch graph: which patches share which boundaries (paper section 4.1).

OWNER: geometry helper — implementation pending. The types below are the
contract that later stages code against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Boundary:
    """One shared boundary B_i between two patches: a chain of K_i mesh edges.

    Two patches may share several separate boundaries; each is its own
    ``Boundary``. A boundary that is a closed loop repeats its first vertex
    at the end.

    Attributes
    ----------
    index : int
        Boundary index in ``PatchGraph.boundaries``.
    patches : (int, int)
        The two patch indices, smaller first.
    vertices : (K+1,) int64
        Global mesh vertex ids along the chain, in order.
    length : float
        3D length of the chain in mesh units.
    """

    index: int
    patches: tuple[int, int]
    vertices: np.ndarray
    length: float


@dataclass(frozen=True)
class PatchGraph:
    """Patches as nodes, shared boundaries as (multi-)edges.

    Attributes
    ----------
    n_patches : int
    boundaries : tuple of Boundary
    corners : (c,) int64
        Global vertex ids where three or more patches meet (3D corners).
    """

    n_patches: int
    boundaries: tuple[Boundary, ...]
    corners: np.ndarray
