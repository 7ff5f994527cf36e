"""Region growing on the dual graph of a mesh (faces as nodes).

Regions grow from seed faces through shared edges, in order of accumulated
cost (Dijkstra), so each region is connected and compact. The cost of
stepping from face ``a`` into face ``b`` for region ``r`` is the centroid
distance, multiplied by a crease factor that grows with the dihedral angle of
the shared edge (so seams prefer sharp edges) and by region ``r``'s cone-fit
factor at ``b`` (so a region prefers faces whose normals lie on its fitted
normal cone, as in D-Charts).
"""

from __future__ import annotations

import heapq

import numpy as np

from ._geometry_mesh import Topology


class DualGraph:
    """Dual-graph edge costs of a mesh, precomputed once.

    Parameters
    ----------
    topo : Topology
    crease_weight : float
        Multiplier strength for crossing creases: the factor is
        ``1 + crease_weight * (1 - cos dihedral)``.
    """

    def __init__(self, topo: Topology, crease_weight: float = 8.0) -> None:
        self.topo = topo
        nb = topo.neighbors
        dist = np.linalg.norm(topo.centroids[nb] - topo.centroids[:, None, :], axis=2)
        cosd = np.einsum("ijk,ik->ij", topo.normals[nb], topo.normals)
        self.base = dist * (1.0 + crease_weight * (1.0 - np.clip(cosd, -1.0, 1.0)))
        self.cos_dihedral = cosd
        self.nb_list: list[list[int]] = nb.tolist()
        self.base_list: list[list[float]] = self.base.tolist()
        self.scale = float(np.median(dist))


def fit_cone(normals: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares normal cone: unit axis ``N`` and ``c = cos(angle)``.

    Minimises ``sum_t w_t (N . n_t - c)^2``: for a fixed axis the best ``c``
    is the weighted mean of ``N . n_t``, and the residual is then the
    quadratic form of the normals' weighted covariance, so ``N`` is its
    eigenvector of smallest eigenvalue.

    Parameters
    ----------
    normals : (k, 3) float64
    weights : (k,) float64

    Returns
    -------
    axis : (3,) float64
    c : float
    """
    w = weights / max(float(weights.sum()), 1e-300)
    mean = w @ normals
    centred = normals - mean
    cov = (centred * w[:, None]).T @ centred
    _, vecs = np.linalg.eigh(cov)
    axis = vecs[:, 0]
    return axis, float(axis @ mean)


def cone_factors(topo: Topology, labels: np.ndarray, regions: list[int], faces: np.ndarray, tolerance: float) -> dict[int, list[float]]:
    """Per-region cone-fit cost factor ``1 + (N.n - c)^2 / tolerance^2`` on ``faces``.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64
        Current labels (the cone of region ``r`` is fitted to ``labels == r``).
    regions : list of int
    faces : (k,) int64
        Faces the factors are needed on.
    tolerance : float
        Normal deviation (cosine units, about radians) regarded as a good fit.

    Returns
    -------
    dict
        Region -> list of length m (entries outside ``faces`` are 1).
    """
    out: dict[int, list[float]] = {}
    m = topo.n_faces
    for r in regions:
        sel = labels == r
        fac = np.ones(m)
        if np.any(sel):
            axis, c = fit_cone(topo.normals[sel], topo.areas[sel])
            dev = topo.normals[faces] @ axis - c
            fac[faces] = 1.0 + (dev / tolerance) ** 2
        out[r] = fac.tolist()
    return out


def grow(graph: DualGraph, allowed: np.ndarray, seeds: list[tuple[int, int]], factors: dict[int, list[float]] | None = None) -> dict[int, int]:
    """Grow regions from seed faces over the allowed faces (Dijkstra).

    Parameters
    ----------
    graph : DualGraph
    allowed : (m,) bool
        Faces that may be claimed.
    seeds : list of (face, label)
        Seed faces (must be allowed) and the region each starts; a region
        may have several.
    factors : dict, optional
        Region label -> per-face cost factor (see :func:`cone_factors`).

    Returns
    -------
    dict
        Face -> region label for every allowed face reachable from a seed.
    """
    nb, base = graph.nb_list, graph.base_list
    ok = allowed.tolist()
    owner: dict[int, int] = {}
    heap: list[tuple[float, int, int]] = [(0.0, f, r) for f, r in sorted(seeds)]
    heapq.heapify(heap)
    while heap:
        d, f, r = heapq.heappop(heap)
        if f in owner:
            continue
        owner[f] = r
        fac = factors[r] if factors is not None else None
        row_n, row_b = nb[f], base[f]
        for k in range(3):
            g = row_n[k]
            if ok[g] and g not in owner:
                step = row_b[k] * (fac[g] if fac is not None else 1.0)
                heapq.heappush(heap, (d + step, g, r))
    return owner


def distances_from(graph: DualGraph, allowed: np.ndarray, sources: list[int]) -> dict[int, float]:
    """Dual-graph distance (plain centroid steps) from a set of source faces.

    Parameters
    ----------
    graph : DualGraph
    allowed : (m,) bool
    sources : list of int

    Returns
    -------
    dict
        Face -> distance, for faces reachable inside ``allowed``.
    """
    nb, base = graph.nb_list, graph.base_list
    ok = allowed.tolist()
    dist: dict[int, float] = {}
    heap = [(0.0, s) for s in sorted(set(sources))]
    heapq.heapify(heap)
    while heap:
        d, f = heapq.heappop(heap)
        if f in dist:
            continue
        dist[f] = d
        row_n, row_b = nb[f], base[f]
        for k in range(3):
            g = row_n[k]
            if ok[g] and g not in dist:
                heapq.heappush(heap, (d + row_b[k], g))
    return dist


def smooth_boundaries(topo: Topology, labels: np.ndarray, movable: np.ndarray, passes: int = 4) -> np.ndarray:
    """Remove teeth: a face with two neighbours of one other label joins it.

    Only faces in ``movable`` change, and only to labels of movable
    neighbours. Such a face is a leaf of its region's dual graph, so moving
    it never disconnects its region.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64
    movable : (m,) bool
    passes : int

    Returns
    -------
    (m,) int64
        New labels.
    """
    labels = labels.copy()
    nb = topo.neighbors
    for _ in range(passes):
        cand = np.flatnonzero(movable)
        nl = labels[nb[cand]]
        own = labels[cand]
        other = (nl != own[:, None]) & movable[nb[cand]]
        # label shared by at least two neighbours that differs from own
        a, b, c = nl[:, 0], nl[:, 1], nl[:, 2]
        pick = np.where((a == b) & other[:, 0] & other[:, 1], a, np.where((b == c) & other[:, 1] & other[:, 2], b, np.where((a == c) & other[:, 0] & other[:, 2], a, -1)))
        change = pick >= 0
        if not np.any(change):
            break
        # move one face per region pair at a time would be safer; a pass moves
        # independent faces only (no two moved faces adjacent)
        idx = cand[change]
        taken = np.zeros(topo.n_faces, dtype=bool)
        for f, new in zip(idx.tolist(), pick[change].tolist(), strict=True):
            if taken[nb[f]].any():
                continue
            taken[f] = True
            labels[f] = new
    return labels
