"""The patch graph: which patches share which boundaries (paper section 4.1).

Nodes are patches; every maximal chain of mesh edges that two patches share
is one :class:`Boundary`. With disk patches each label occupies one
contiguous fan around every vertex, so such a chain ends exactly at corners
(vertices where three or more patches meet), or closes on itself when two
patches alone share a closed curve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .segment.topology import boundary_chains, build_topology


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
        Global mesh vertex ids along the chain, in order: the direction in
        which the boundary runs counter-clockwise around ``patches[0]``
        (seen from outside).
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


def build_graph(mesh, seg) -> PatchGraph:
    """Build the patch graph of a segmentation.

    Parameters
    ----------
    mesh : Mesh
    seg : Segmentation

    Returns
    -------
    PatchGraph
        Boundaries sorted by their patch pair, then by first vertex.
    """
    topo = build_topology(mesh.vertices, mesh.faces)
    labels = np.asarray(seg.labels, dtype=np.int64)
    f = topo.faces
    boundaries: list[Boundary] = []
    for pair, arr in boundary_chains(topo, labels):
        length = float(np.linalg.norm(np.diff(topo.vertices[arr], axis=0), axis=1).sum())
        boundaries.append(Boundary(index=len(boundaries), patches=pair, vertices=arr, length=length))
    vf = np.repeat(labels, 3)
    pairs = np.unique(np.stack([f.reshape(-1), vf], axis=1), axis=0)
    count = np.bincount(pairs[:, 0], minlength=len(topo.vertices))
    corners = np.flatnonzero(count >= 3).astype(np.int64)
    return PatchGraph(n_patches=int(seg.n_patches), boundaries=tuple(boundaries), corners=corners)
