"""Boundary clean-up of a segmentation: sharp corners.

Pure functions over face labels. They reassign faces from one chart to a
neighbouring one and check neither the flattening error nor the disk shape,
which the caller (:class:`embroform.segment.charts.Segmenter`) does.

:func:`sharp_corners` moves the faces at a boundary vertex where a
chart's corner angle (the sum of its face angles there, which the
near-isometric flattening about keeps) is below a limit (a spike) or leaves
its neighbours less than it (a slit).
"""

from __future__ import annotations

import numpy as np

from .topology import Topology


def corner_angles(topo: Topology) -> np.ndarray:
    """(m, 3) float64: the angle of each face at each of its corners, radians."""
    v = topo.vertices[topo.faces]
    out = np.empty((topo.n_faces, 3))
    for k in range(3):
        a = v[:, (k + 1) % 3] - v[:, k]
        b = v[:, (k + 2) % 3] - v[:, k]
        cosang = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        out[:, k] = np.arccos(np.clip(cosang, -1.0, 1.0))
    return out


def sharp_corners(topo: Topology, labels: np.ndarray, angles: np.ndarray, limit: float, exempt: np.ndarray) -> np.ndarray:
    """Relabelling that removes the chart corners sharper than ``limit``.

    At a vertex shared by several charts, a chart whose angle sum there is
    below ``limit`` has a spike: its faces at the vertex go to the other
    chart across their edges (:func:`give_away`). A chart whose angle sum
    leaves the other charts less than ``limit`` of the vertex's total
    angle has a slit: the other charts' faces at the vertex go to it.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64
    angles : (m, 3) float64
        :func:`corner_angles`.
    limit : float
        Radians.
    exempt : (n,) bool
        Vertices whose sharp corners stay (3D corners).

    Returns
    -------
    (m,) int64
        New labels (slits are closed before spikes are given away, and a
        face at both keeps the slit's choice).
    """
    n = len(topo.vertices)
    f = topo.faces.reshape(-1)
    width = int(labels.max()) + 1
    lab = np.repeat(labels, 3)
    uniq, inv = np.unique(f * width + lab, return_inverse=True)
    own = np.bincount(inv, weights=angles.reshape(-1))[inv]
    around = np.bincount(f, weights=angles.reshape(-1), minlength=n)[f]
    shared = (np.bincount(uniq // width, minlength=n) > 1)[f] & ~exempt[f]
    spike = (shared & (own < limit)).reshape(-1, 3).any(axis=1)
    slit = shared & (around - own < limit)
    out = labels.copy()
    closing = np.zeros(len(labels), dtype=bool)
    for v, r in zip(f[slit].tolist(), lab[slit].tolist(), strict=True):
        at_v = np.flatnonzero((topo.faces == v).any(axis=1) & (labels != r))
        out[at_v] = r
        closing[at_v] = True
    spiky = give_away(topo, labels, spike & ~closing)
    out[~closing] = spiky[~closing]
    return out


def give_away(topo: Topology, labels: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Move each of ``faces`` to the other chart it shares most edge length with.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64
    faces : (m,) bool

    Returns
    -------
    (m,) int64
        New labels; a face with no edge on another chart keeps its label.
    """
    out = labels.copy()
    fids = np.flatnonzero(faces)
    if len(fids) == 0:
        return out
    nl = labels[topo.neighbors[fids]]
    length = topo.edge_lengths[topo.face_edges[fids]]
    other = nl != labels[fids][:, None]
    best = np.where(other, length, -1.0)
    # the same chart across two edges counts both
    for k in range(3):
        for j in range(3):
            if j != k:
                best[:, k] += np.where(other[:, k] & (nl[:, j] == nl[:, k]), length[:, j], 0.0)
    pick = np.argmax(best, axis=1)
    ok = best[np.arange(len(fids)), pick] > 0
    out[fids[ok]] = nl[np.arange(len(fids)), pick][ok]
    return out
