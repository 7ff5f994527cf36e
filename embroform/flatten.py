"""Flattening each patch to the plane (paper section 4.1): LSCM, then ARAP.

OWNER: geometry helper — implementation pending. The types below are the
contract that later stages code against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FlatPatch:
    """One patch flattened to 2D at true scale, face side up, never mirrored.

    Attributes
    ----------
    index : int
        Patch index (the label in the segmentation).
    faces : (k,) int64
        Global mesh face ids of the patch.
    vertices : (p,) int64
        Global mesh vertex id of each local vertex (local -> global).
    triangles : (k, 3) int64
        Local vertex indices of each face, counter-clockwise in ``uv``
        (the face side of the fabric up; same order as ``faces``).
    uv : (p, 2) float64
        2D coordinates in mesh units (true scale: lengths match the 3D mesh).
    boundary : (b,) int64
        Local vertex indices of the boundary loop, counter-clockwise, not
        repeating the first vertex.
    rms_edge_error : float
        Area-weighted RMS of relative edge-length error (fraction).
    max_edge_error : float
        Largest relative edge-length error (fraction).
    area_ratio : float
        Total 2D area / total 3D area.
    flipped : int
        Count of triangles with non-positive signed area in 2D (must be 0).
    """

    index: int
    faces: np.ndarray
    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    boundary: np.ndarray
    rms_edge_error: float
    max_edge_error: float
    area_ratio: float
    flipped: int


@dataclass(frozen=True)
class FlatPatches:
    """All flattened patches, in patch-index order.

    Attributes
    ----------
    patches : tuple of FlatPatch
    rms_edge_error : float
        Area-weighted RMS edge-length error over all patches (fraction).
    max_edge_error : float
    flipped : int
        Total flipped triangles (must be 0).
    """

    patches: tuple[FlatPatch, ...]
    rms_edge_error: float
    max_edge_error: float
    flipped: int
