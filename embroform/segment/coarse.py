"""Segmenting a large mesh on a simplified copy (cost that grows with the mesh, not its square).

The segmenter flattens every chart it considers, many times; on a mesh of
100 000 faces that costs minutes and gigabytes. A chart's developability is
a property of the surface, not of its triangulation, so a mesh with more than
``SegmentParams.coarse_above`` faces is segmented on a copy simplified to
about ``SegmentParams.coarse_faces`` faces (shortest-edge collapse to the
edge midpoint, libigl's ``decimate``: unlike quadric simplification it keeps
the triangles well shaped, which the charts' flattening needs; on spot
subdivided twice, 10 000 faces, it gives 16 patches at RMS 0.019 where
``qslim`` gives 25 at 0.032). The copy is segmented to
``SegmentParams.coarse_rms_fraction`` of the error target, since its patches
flatten a little worse on the full mesh and each split there flattens large
charts, and its outlines are mended as the clean-up judges corners
(``Segmenter(copy=True)``), not as the cut outlines are; the labels are
carried back:

1. the face of the full mesh that each face of the copy was made from takes
   its label, and every other face the label of the nearest of these along
   the surface;
2. a mode filter (:func:`mode_smooth`) smooths the staircase that the
   copy's edges leave in the boundaries;
3. pieces of a label cut off from its main part join the neighbour they share
   most edges with, and one-face teeth along the boundaries are removed;
4. a patch that touches itself at a vertex gives the faces of its smaller
   fans there to a neighbour;
5. every patch is flattened on the full mesh, and one whose flattening is
   invalid there (its boundary crosses itself at a narrow neck the copy was
   too coarse to show) is split by the segmenter, as are more while the
   pooled error is above the target, and then, with patches to spare, those
   whose largest edge error is above its limit (the copy blunts cone points)
   (:meth:`Segmenter.refine`).

The stage then checks, as for any segmentation, that every patch is one
topological disk.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra

from ..errors import SegmentationError
from ..params import SegmentParams
from ..progress import CancelToken, Progress
from .grow import DualGraph, smooth_boundaries
from .topology import Topology, build_topology, chart_shape

MODE_PASSES = 6
"""Passes of the mode filter over the carried labels: the staircase of the copy's edges, some faces deep, smoothed out."""

PINCH_ROUNDS = 8
"""Rounds of pinch repair (each pass can uncover a new pinch next to the last)."""


def simplify(topo: Topology, faces: int) -> tuple[Topology, np.ndarray]:
    """A closed copy of the mesh simplified to about ``faces`` faces.

    Parameters
    ----------
    topo : Topology
    faces : int
        Target face count.

    Returns
    -------
    coarse : Topology
        Of the simplified copy.
    birth : (k,) int64
        For each face of the copy, the face of the full mesh it was made from
        (edge collapses move a face's corners, they never create faces).

    Raises
    ------
    SegmentationError
        If the simplified copy is not a closed manifold.
    """
    import igl

    v = np.asfortranarray(topo.vertices, dtype=np.float64)
    f = np.asfortranarray(topo.faces, dtype=np.int32)
    u, g, birth, _i = igl.decimate(v, f, int(faces))
    used = np.unique(g)
    remap = np.full(len(u), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    try:
        coarse = build_topology(np.asarray(u)[used], remap[np.asarray(g, dtype=np.int64)])
    except ValueError as exc:
        raise SegmentationError(
            f"The simplified copy of the mesh ({len(g)} faces) is not closed and manifold.",
            "Segment the full mesh: --set segment.coarse_above=0 (slower on large meshes).",
        ) from exc
    return coarse, np.asarray(birth, dtype=np.int64)


def transfer_labels(birth: np.ndarray, coarse_labels: np.ndarray, topo: Topology) -> np.ndarray:
    """Carry labels of the simplified copy to the full mesh, each patch kept one disk where it can be.

    Each face of the copy labels the face of the full mesh it was made from;
    every other face takes the label of the nearest such seed along the
    surface (distances between neighbouring face centroids), so a label never
    jumps across a thin part of the shape.

    Parameters
    ----------
    birth : (k,) int64
        Face of the full mesh each face of the copy was made from.
    coarse_labels : (k,) int64
        Labels of the copy, ``0 .. n-1``.
    topo : Topology
        The full mesh.

    Returns
    -------
    (m,) int64
        Labels of the full mesh, ``0 .. n'-1`` (a patch of the copy too small
        to hold a face of the full mesh disappears).
    """
    m = topo.n_faces
    ef = topo.edge_faces
    length = np.linalg.norm(topo.centroids[ef[:, 0]] - topo.centroids[ef[:, 1]], axis=1)
    dual = coo_matrix((np.maximum(length, 1e-300), (ef[:, 0], ef[:, 1])), shape=(m, m)).tocsr()
    seed_label = np.full(m, -1, dtype=np.int64)
    seed_label[birth] = coarse_labels
    _d, _pred, source = dijkstra(dual, directed=False, indices=np.flatnonzero(seed_label >= 0), return_predecessors=True, min_only=True)
    labels = join_fragments(topo, seed_label[source])
    labels = mode_smooth(topo, labels, MODE_PASSES)
    labels = join_fragments(topo, labels)
    labels = smooth_boundaries(topo, labels, np.ones(topo.n_faces, dtype=bool))
    labels = join_fragments(topo, labels)
    labels = unpinch(topo, labels)
    _values, dense = np.unique(labels, return_inverse=True)
    return dense.astype(np.int64)


def mode_smooth(topo: Topology, labels: np.ndarray, passes: int) -> np.ndarray:
    """Each face takes the label that holds most area among the faces sharing a vertex with it.

    Ties keep the face's label. A pass moves a boundary by at most one face,
    so ``passes`` bounds how far a boundary moves.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64
        Values ``0 .. n-1``.
    passes : int

    Returns
    -------
    (m,) int64
    """
    m = topo.n_faces
    rows = np.repeat(np.arange(m), 3)
    inc = coo_matrix((np.ones(3 * m), (rows, topo.faces.reshape(-1))), shape=(m, len(topo.vertices))).tocsr()
    vertex_faces = (inc @ inc.T).tocsr()
    vertex_faces.data[:] = 1.0
    n = int(labels.max()) + 1
    labels = labels.copy()
    for _ in range(passes):
        votes = vertex_faces @ coo_matrix((topo.areas, (np.arange(m), labels)), shape=(m, n)).tocsr()
        votes = votes.toarray()
        own = votes[np.arange(m), labels]
        best = votes.argmax(axis=1)
        new = np.where(votes[np.arange(m), best] > own * (1 + 1e-9), best, labels)
        if np.array_equal(new, labels):
            break
        labels = new
    return labels


def join_fragments(topo: Topology, labels: np.ndarray) -> np.ndarray:
    """Every label reduced to its largest edge-connected piece; the other pieces join a neighbour.

    A piece joins the label, other than its own, that it shares most edges
    with among pieces that stay; pieces with no such neighbour wait for the
    next round.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64

    Returns
    -------
    (m,) int64
    """
    labels = labels.copy()
    ef = topo.edge_faces
    while True:
        same = labels[ef[:, 0]] == labels[ef[:, 1]]
        m = topo.n_faces
        _n, comp = connected_components(coo_matrix((np.ones(int(same.sum())), (ef[same, 0], ef[same, 1])), shape=(m, m)), directed=False)
        size = np.bincount(comp)
        # the largest piece of each label (ties: the lowest piece id) stays
        order = np.lexsort((np.arange(len(size)), -size))
        piece_label = np.empty(len(size), dtype=np.int64)
        piece_label[comp] = labels
        _u, first = np.unique(piece_label[order], return_index=True)
        keep = np.zeros(len(size), dtype=bool)
        keep[order[first]] = True
        if keep.all():
            return labels
        # edges from a dropped piece to a kept piece of another label: vote by count
        ca, cb = comp[ef[:, 0]], comp[ef[:, 1]]
        pairs = np.concatenate([np.stack([ca, cb], 1), np.stack([cb, ca], 1)])
        pairs = pairs[~keep[pairs[:, 0]] & keep[pairs[:, 1]] & (piece_label[pairs[:, 0]] != piece_label[pairs[:, 1]])]
        if len(pairs) == 0:
            raise SegmentationError(
                "Carrying the segmentation to the full mesh left a piece with no neighbour to join.",
                "Segment the full mesh: --set segment.coarse_above=0 (slower on large meshes).",
            )
        key, count = np.unique(pairs, axis=0, return_counts=True)
        best = np.lexsort((-count, key[:, 0]))
        key = key[best]
        src, at = np.unique(key[:, 0], return_index=True)
        target = np.arange(len(size))
        target[src] = key[at, 1]
        labels = piece_label[target[comp]]


def unpinch(topo: Topology, labels: np.ndarray) -> np.ndarray:
    """Patches that touch themselves at a vertex give their smaller fans there to a neighbour.

    At a pinched vertex the faces of the patch around it form several fans
    (separated by faces of other labels); every fan but the largest takes the
    label of the face that follows it around the vertex.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64

    Returns
    -------
    (m,) int64
    """
    labels = labels.copy()
    for _round in range(PINCH_ROUNDS):
        changed = False
        for r in np.unique(labels).tolist():
            mask = labels == r
            shape = chart_shape(topo, mask)
            for v in shape.pinched.tolist():
                changed |= _give_small_fans(topo, labels, int(v), r)
        if not changed:
            break
        labels = join_fragments(topo, labels)
    return labels


def _give_small_fans(topo: Topology, labels: np.ndarray, v: int, r: int) -> bool:
    """Relabel all but the largest fan of label ``r`` around vertex ``v``; whether anything changed."""
    ring = _face_ring(topo, v)
    lab = labels[ring]
    if np.all(lab == r):
        return False
    start = int(np.flatnonzero(lab != r)[0])
    ring, lab = np.roll(ring, -start), np.roll(lab, -start)
    fans: list[list[int]] = []
    for k in range(len(ring)):
        if lab[k] == r:
            if k == 0 or lab[k - 1] != r:
                fans.append([])
            fans[-1].append(k)
    if len(fans) < 2:
        return False
    fans.sort(key=len)
    for fan in fans[:-1]:
        after = lab[(fan[-1] + 1) % len(ring)]
        labels[ring[fan]] = after
    return True


def _face_ring(topo: Topology, v: int) -> np.ndarray:
    """The faces around vertex ``v`` in order (closed manifold mesh)."""
    around = np.flatnonzero((topo.faces == v).any(axis=1))
    ring = [int(around[0])]
    while True:
        f = ring[-1]
        k = int(np.flatnonzero(topo.faces[f] == v)[0])
        # the face across the edge (v, previous corner) continues the ring
        nxt = int(topo.neighbors[f, (k + 2) % 3])
        if nxt == ring[0] or len(ring) == len(around):
            return np.asarray(ring, dtype=np.int64)
        ring.append(nxt)


def segment_coarse(topo: Topology, params: SegmentParams, seed: int, progress: Progress, cancel: CancelToken) -> np.ndarray:
    """Segment on a simplified copy and carry the labels back to the full mesh.

    Parameters
    ----------
    topo : Topology
        Of the full mesh.
    params : SegmentParams
        ``coarse_faces`` is the size of the copy.
    seed, progress, cancel
        As for :func:`embroform.segment.segment`.

    Returns
    -------
    (m,) int64
        Labels of the full mesh.
    """
    from .charts import Segmenter

    progress("segment", 0.0, f"simplifying {topo.n_faces} faces to {params.coarse_faces}")
    coarse, birth = simplify(topo, params.coarse_faces)
    cancel.check()

    def on_copy(stage: str, fraction: float, message: str = "") -> None:
        progress(stage, 0.8 * fraction, f"copy: {message}")

    tighter = replace(params, max_rms_edge_error=params.coarse_rms_fraction * params.max_rms_edge_error)
    labels = Segmenter(coarse, DualGraph(coarse), tighter, seed, on_copy, cancel, copy=True).run()
    cancel.check()
    progress("segment", 0.8, "carrying the labels to the full mesh")
    labels = transfer_labels(birth, labels, topo)
    return Segmenter(topo, DualGraph(topo), params, seed, progress, cancel).refine(labels)
