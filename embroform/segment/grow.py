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

from .topology import Topology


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
        from scipy.sparse import csr_matrix

        m = topo.n_faces
        inc = csr_matrix((np.repeat(topo.areas, 3), (np.repeat(np.arange(m), 3), topo.faces.reshape(-1))), shape=(m, len(topo.vertices)))
        unit = inc.copy()
        unit.data[:] = 1.0
        self.vertex_faces = (unit @ inc.T).tocsr()
        """(m, m) sparse: area of face j times the vertices it shares with face i."""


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


def cone_factors(topo: Topology, labels: np.ndarray, regions: list[int], faces: np.ndarray, tolerance: float) -> dict[int, np.ndarray]:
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
        Region -> (m,) float64 factors (1 outside ``faces``).
    """
    out: dict[int, np.ndarray] = {}
    m = topo.n_faces
    for r in regions:
        sel = labels == r
        fac = np.ones(m)
        if np.any(sel):
            axis, c = fit_cone(topo.normals[sel], topo.areas[sel])
            dev = topo.normals[faces] @ axis - c
            fac[faces] = 1.0 + (dev / tolerance) ** 2
        out[r] = fac
    return out


def _subgraph(graph: DualGraph, allowed: np.ndarray, factor: np.ndarray | None):
    """CSR dual graph restricted to ``allowed`` (local indices) and its face ids."""
    from scipy.sparse import csr_matrix

    fids = np.flatnonzero(allowed)
    local = np.full(len(allowed), -1, dtype=np.int64)
    local[fids] = np.arange(len(fids))
    cols = local[graph.topo.neighbors[fids]]
    w = graph.base[fids]
    if factor is not None:
        w = w * factor[graph.topo.neighbors[fids]]
    keep = cols >= 0
    indptr = np.concatenate([[0], np.cumsum(keep.sum(axis=1))])
    k = len(fids)
    mat = csr_matrix((np.maximum(w[keep], 1e-300), cols[keep], indptr), shape=(k, k))
    return mat, fids, local


def grow(graph: DualGraph, allowed: np.ndarray, seeds: list[tuple[int, int]], factors: dict[int, np.ndarray] | None = None) -> np.ndarray:
    """Grow regions from seed faces over the allowed faces (Dijkstra).

    Without ``factors`` every face joins the region of its nearest seed (the
    regions are connected: a face's shortest path stays in its region). With
    per-region ``factors`` each region measures with its own metric; pieces
    of a region cut off from its seeds then join a neighbouring region.

    Parameters
    ----------
    graph : DualGraph
    allowed : (m,) bool
        Faces that may be claimed.
    seeds : list of (face, label)
        Seed faces (must be allowed) and the region each starts; a region
        may have several.
    factors : dict, optional
        Region label -> (m,) per-face cost factor (see :func:`cone_factors`).

    Returns
    -------
    (m,) int64
        Region label per face, -1 for faces not allowed or unreachable.
    """
    from scipy.sparse.csgraph import dijkstra

    out = np.full(len(allowed), -1, dtype=np.int64)
    seed_f = np.asarray([f for f, _ in seeds], dtype=np.int64)
    seed_r = np.asarray([r for _, r in seeds], dtype=np.int64)
    if factors is None:
        mat, fids, local = _subgraph(graph, allowed, None)
        _, _, src = dijkstra(mat, indices=local[seed_f], min_only=True, return_predecessors=True)
        ok = src >= 0
        lab_of_local = np.full(len(fids), -1, dtype=np.int64)
        lab_of_local[local[seed_f]] = seed_r
        out[fids[ok]] = lab_of_local[src[ok]]
        return out
    regions = sorted(set(seed_r.tolist()))
    best = None
    fids = np.flatnonzero(allowed)
    for r in regions:
        mat, fids, local = _subgraph(graph, allowed, factors[r])
        d = dijkstra(mat, indices=local[seed_f[seed_r == r]], min_only=True)
        if best is None:
            best, lab = d, np.full(len(fids), r, dtype=np.int64)
        else:
            closer = d < best
            best = np.where(closer, d, best)
            lab[closer] = r
    lab[~np.isfinite(best)] = -1
    out[fids] = lab
    return reconnect(graph.topo, out, seed_f)


def reconnect(topo: Topology, labels: np.ndarray, seeds: np.ndarray) -> np.ndarray:
    """Give pieces of the seeds' regions that hold no seed to the neighbouring region they touch most."""
    from .topology import face_components

    labels = labels.copy()
    seed_set = set(seeds.tolist())
    regions = sorted(set(labels[seeds].tolist()) - {-1})
    nb = topo.neighbors
    for _ in range(4):
        changed = False
        for r in regions:
            comp = face_components(topo, labels == r)
            n = int(comp.max()) + 1
            if n <= 1:
                continue
            for c in range(n):
                piece = np.flatnonzero(comp == c)
                if seed_set.intersection(piece.tolist()):
                    continue
                nl = labels[nb[piece]].reshape(-1)
                nl = nl[(nl >= 0) & (nl != r)]
                if len(nl):
                    labels[piece] = int(np.bincount(nl).argmax())
                    changed = True
        if not changed:
            break
    return labels


def distances_from(graph: DualGraph, allowed: np.ndarray, sources: list[int]) -> np.ndarray:
    """Dual-graph distance (crease-weighted centroid steps) from source faces.

    Parameters
    ----------
    graph : DualGraph
    allowed : (m,) bool
    sources : list of int

    Returns
    -------
    (m,) float64
        Distance per face; ``inf`` outside ``allowed`` or where unreachable.
    """
    from scipy.sparse.csgraph import dijkstra

    mat, fids, local = _subgraph(graph, allowed, None)
    d = dijkstra(mat, indices=local[np.asarray(sorted(set(sources)), dtype=np.int64)], min_only=True)
    out = np.full(len(allowed), np.inf)
    out[fids] = d
    return out


def farthest(dist: np.ndarray) -> int:
    """Face with the largest finite distance (lowest id among ties)."""
    d = np.where(np.isfinite(dist), dist, -1.0)
    return int(np.argmax(d))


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


def shortest_path(graph: DualGraph, allowed: np.ndarray, sources: list[int], targets: set[int]) -> list[int]:
    """Cheapest dual-graph path inside ``allowed`` from any source to any target.

    Parameters
    ----------
    graph : DualGraph
    allowed : (m,) bool
    sources : list of int
    targets : set of int

    Returns
    -------
    list of int
        Faces from a source to a target (empty if none is reachable).
    """
    nb, base = graph.nb_list, graph.base_list
    ok = allowed.tolist()
    parent: dict[int, int] = {}
    heap = [(0.0, s, -1) for s in sorted(set(sources))]
    heapq.heapify(heap)
    while heap:
        d, f, p = heapq.heappop(heap)
        if f in parent:
            continue
        parent[f] = p
        if f in targets:
            path = [f]
            while parent[path[-1]] >= 0:
                path.append(parent[path[-1]])
            return path[::-1]
        row_n, row_b = nb[f], base[f]
        for k in range(3):
            g = row_n[k]
            if ok[g] and g not in parent:
                heapq.heappush(heap, (d + row_b[k], g, f))
    return []


def mode_filter(graph: DualGraph, labels: np.ndarray, mask: np.ndarray, a: int, b: int, passes: int = 2) -> np.ndarray:
    """Smooth the boundary between labels ``a`` and ``b`` inside ``mask``.

    Each face of ``mask`` takes the label, of ``a`` and ``b``, that holds
    most area among the faces sharing a vertex with it (ties keep the
    label): a small-scale mode filter that removes staircases and notches
    one or two faces deep, like a curvature flow of the boundary.

    Parameters
    ----------
    graph : DualGraph
    labels : (m,) int64
    mask : (m,) bool
        Faces that may change; each is labelled ``a`` or ``b``.
    a, b : int
    passes : int

    Returns
    -------
    (m,) int64
    """
    labels = labels.copy()
    fids = np.flatnonzero(mask)
    sub = graph.vertex_faces[fids][:, fids]
    for _ in range(passes):
        is_b = (labels[fids] == b).astype(np.float64)
        vote_b = sub @ is_b
        vote_a = sub @ (1.0 - is_b)
        new_b = np.where(vote_b > vote_a * (1 + 1e-9), True, np.where(vote_a > vote_b * (1 + 1e-9), False, is_b > 0.5))
        if np.array_equal(new_b, is_b > 0.5):
            break
        labels[fids] = np.where(new_b, b, a)
    return labels
