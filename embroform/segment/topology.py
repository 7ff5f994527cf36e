"""Mesh topology helpers shared by segmentation, flattening and the patch graph.

Everything here is a pure function over arrays. ``Topology`` caches the edge
structure of a closed, manifold, consistently oriented triangle mesh; the
``chart_*`` functions describe a subset of its faces (a chart, or patch).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..jit import compiled


@dataclass(frozen=True)
class Topology:
    """Edge structure of a closed manifold triangle mesh.

    Attributes
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64
        Counter-clockwise seen from outside.
    edges : (e, 2) int64
        Unique undirected edges, smaller vertex first.
    face_edges : (m, 3) int64
        Edge id of face corner ``k``'s outgoing edge ``(f[k], f[k+1])``.
    edge_faces : (e, 2) int64
        The two faces of each edge (closed manifold mesh).
    neighbors : (m, 3) int64
        Face across edge ``face_edges[:, k]``.
    normals : (m, 3) float64
        Unit face normals.
    areas : (m,) float64
        Face areas.
    centroids : (m, 3) float64
        Face centroids.
    edge_lengths : (e,) float64
        3D edge lengths.
    """

    vertices: np.ndarray
    faces: np.ndarray
    edges: np.ndarray
    face_edges: np.ndarray
    edge_faces: np.ndarray
    neighbors: np.ndarray
    normals: np.ndarray
    areas: np.ndarray
    centroids: np.ndarray
    edge_lengths: np.ndarray

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))


def build_topology(vertices: np.ndarray, faces: np.ndarray) -> Topology:
    """Edge structure of a closed manifold mesh.

    Parameters
    ----------
    vertices : (n, 3) float64
    faces : (m, 3) int64

    Returns
    -------
    Topology
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    m = len(f)
    half = np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)
    key = np.sort(half, axis=1)
    edges, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    face_edges = inverse.reshape(m, 3)
    order = np.argsort(inverse, kind="stable")
    counts = np.bincount(inverse, minlength=len(edges))
    if np.any(counts != 2):
        raise ValueError("mesh is not closed and edge-manifold")
    edge_faces = (order // 3).reshape(-1, 2)
    other = np.where(edge_faces[face_edges, 0] == np.arange(m)[:, None], edge_faces[face_edges, 1], edge_faces[face_edges, 0])
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    norm = np.linalg.norm(cross, axis=1)
    normals = cross / np.maximum(norm, 1e-300)[:, None]
    lengths = np.linalg.norm(v[edges[:, 0]] - v[edges[:, 1]], axis=1)
    return Topology(v, f, edges, face_edges, edge_faces, other, normals, 0.5 * norm, v[f].mean(axis=1), lengths)


@dataclass(frozen=True)
class ChartShape:
    """Topological description of one chart (a set of faces).

    Attributes
    ----------
    components : int
        Connected components (through shared edges).
    euler : int
        Euler characteristic V - E + F.
    loops : list of (b,) int64
        Boundary loops as global vertex ids, in the faces' orientation.
    pinched : (p,) int64
        Global vertices where the chart's boundary passes more than once.
    """

    components: int
    euler: int
    loops: list[np.ndarray]
    pinched: np.ndarray

    @property
    def is_disk(self) -> bool:
        return self.components == 1 and self.euler == 1 and len(self.loops) == 1 and len(self.pinched) == 0

    def defect(self) -> str:
        """One phrase naming why the chart is not a disk (empty if it is)."""
        if self.components != 1:
            return f"is not connected ({self.components} separate pieces)"
        if len(self.pinched):
            return f"touches itself at {len(self.pinched)} vertex/vertices (e.g. vertex {int(self.pinched[0])})"
        if len(self.loops) == 0:
            return "is a closed surface with no boundary (a disk has one boundary loop)"
        if len(self.loops) != 1:
            return f"has {len(self.loops)} boundary loops (a disk has one; it has holes or is a ring)"
        if self.euler != 1:
            return f"has Euler characteristic {self.euler} (a disk has 1)"
        return ""


def face_components(topo: Topology, mask: np.ndarray) -> np.ndarray:
    """Connected components of the faces in ``mask`` (through shared edges).

    Parameters
    ----------
    topo : Topology
    mask : (m,) bool

    Returns
    -------
    (m,) int64
        Component id per face in ``mask`` (0, 1, ...), -1 elsewhere.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    fids = np.flatnonzero(mask)
    out = np.full(topo.n_faces, -1, dtype=np.int64)
    if len(fids) == 0:
        return out
    local = np.full(topo.n_faces, -1, dtype=np.int64)
    local[fids] = np.arange(len(fids))
    nb = local[topo.neighbors[fids]]
    rows = np.repeat(np.arange(len(fids)), 3).reshape(-1, 3)
    keep = nb >= 0
    k = len(fids)
    graph = coo_matrix((np.ones(int(keep.sum())), (rows[keep], nb[keep])), shape=(k, k))
    _, comp = connected_components(graph, directed=False)
    out[fids] = comp
    return out


def chart_boundary_halfedges(topo: Topology, mask: np.ndarray) -> np.ndarray:
    """Directed boundary edges of a chart, in the faces' counter-clockwise order.

    Parameters
    ----------
    topo : Topology
    mask : (m,) bool

    Returns
    -------
    (h, 2) int64
        ``(from, to)`` global vertex ids.
    """
    fids = np.flatnonzero(mask)
    nb = topo.neighbors[fids]
    out_mask = ~mask[nb]
    f = topo.faces[fids]
    start = f[out_mask]
    end = f[:, [1, 2, 0]][out_mask]
    return np.stack([start, end], axis=1)


def chart_shape(topo: Topology, mask: np.ndarray) -> ChartShape:
    """Describe the topology of the chart given by ``mask``.

    Parameters
    ----------
    topo : Topology
    mask : (m,) bool

    Returns
    -------
    ChartShape
    """
    fids = np.flatnonzero(mask)
    half = chart_boundary_halfedges(topo, mask)
    n_e = (3 * len(fids) + len(half)) // 2  # interior edges twice, boundary edges once
    used = np.zeros(len(topo.vertices), dtype=bool)
    used[topo.faces[fids]] = True
    n_v = int(np.count_nonzero(used))
    loops: list[np.ndarray] = []
    pinched = np.zeros(0, dtype=np.int64)
    if len(half):
        pinched = np.flatnonzero(np.bincount(half[:, 0]) > 1).astype(np.int64)
        if len(pinched) == 0:
            order, cuts = _trace_loops(np.ascontiguousarray(half[:, 0]), np.ascontiguousarray(half[:, 1]), len(topo.vertices))
            loops = [order[a:b].copy() for a, b in zip(cuts[:-1].tolist(), cuts[1:].tolist(), strict=True)]
    euler = n_v - n_e + len(fids)
    if len(loops) == 1 and len(pinched) == 0 and euler == 1:
        # every piece of a proper subset of a connected closed mesh has a
        # boundary loop, so a single loop means a single piece
        n_comp = 1
    else:
        comp = face_components(topo, mask)
        n_comp = int(comp.max() + 1) if len(fids) else 0
    return ChartShape(n_comp, euler, loops, pinched)


@compiled
def _trace_loops(starts: np.ndarray, ends: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Closed loops of directed edges ``starts[i] -> ends[i]``, each vertex the start of one edge.

    Loops are traced in the order their first vertex comes in ``starts``.
    Returns the vertices of all loops one after another, (h,) int64, and
    where each loop starts and the last one ends, (loops + 1,) int64.
    """
    nxt = np.full(n, -1, dtype=np.int64)
    for i in range(len(starts)):
        nxt[starts[i]] = ends[i]
    seen = np.zeros(n, dtype=np.bool_)
    order = np.empty(len(starts), dtype=np.int64)
    cuts = np.zeros(len(starts) + 1, dtype=np.int64)
    k = 0
    count = 0
    for s in starts:
        if seen[s]:
            continue
        cur = s
        while True:
            order[k] = cur
            k += 1
            seen[cur] = True
            cur = nxt[cur]
            if cur == s:
                break
            if cur < 0 or seen[cur]:
                raise ValueError("boundary edges do not close into loops")
        count += 1
        cuts[count] = k
    return order, cuts[: count + 1]


def vertex_angle_sums(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,) float64: the sum of the face angles at each vertex, radians (2 pi where flat).

    Below 2 pi a vertex is a cone point (positive curvature), above it a
    saddle; a developable patch has sums of exactly 2 pi inside.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    total = np.zeros(len(v))
    for k in range(3):
        a = v[f[:, (k + 1) % 3]] - v[f[:, k]]
        b = v[f[:, (k + 2) % 3]] - v[f[:, k]]
        cosang = np.einsum("ij,ij->i", a, b) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)
        np.add.at(total, f[:, k], np.arccos(np.clip(cosang, -1.0, 1.0)))
    return total


def angle_defects(topo: Topology) -> np.ndarray:
    """Angle defect (discrete Gaussian curvature) of every vertex.

    Returns
    -------
    (n,) float64
        ``2 pi - sum of incident corner angles``.
    """
    return 2.0 * np.pi - vertex_angle_sums(topo.vertices, topo.faces)


def local_mesh(topo: Topology, fids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-index a chart as its own mesh.

    Parameters
    ----------
    topo : Topology
    fids : (k,) int64
        Global face ids.

    Returns
    -------
    verts : (p,) int64
        Global vertex id of each local vertex (sorted).
    tris : (k, 3) int64
        Local vertex indices per face, same corner order as the mesh.
    """
    f = topo.faces[fids]
    verts, inv = np.unique(f.reshape(-1), return_inverse=True)
    return verts.astype(np.int64), inv.reshape(-1, 3).astype(np.int64)


def boundary_chains(topo: Topology, labels: np.ndarray) -> list[tuple[tuple[int, int], np.ndarray]]:
    """Every maximal chain of edges shared by two labels.

    Parameters
    ----------
    topo : Topology
    labels : (m,) int64

    Returns
    -------
    list of ((lo, hi), (K+1,) int64)
        Label pair (smaller first) and the chain's vertices, running
        counter-clockwise around ``lo``; closed chains repeat their first
        vertex. Sorted by pair, then by first vertex.
    """
    f = topo.faces
    own = np.repeat(labels[:, None], 3, axis=1)
    other = labels[topo.neighbors]
    sel = own < other
    starts = f[sel]
    ends = np.roll(f, -1, axis=1)[sel]
    lo, hi = own[sel], other[sel]
    order = np.lexsort((starts, hi, lo))
    starts, ends, lo, hi = starts[order], ends[order], lo[order], hi[order]
    pair_key = lo * (int(labels.max()) + 2) + hi
    cuts = np.flatnonzero(np.diff(pair_key)) + 1
    out: list[tuple[tuple[int, int], np.ndarray]] = []
    for idx in np.split(np.arange(len(starts)), cuts):
        if len(idx) == 0:
            continue
        pair = (int(lo[idx[0]]), int(hi[idx[0]]))
        for chain in _chains(starts[idx].tolist(), ends[idx].tolist()):
            out.append((pair, np.asarray(chain, dtype=np.int64)))
    return out


def _chains(starts: list[int], ends: list[int]) -> list[list[int]]:
    """Split directed edges (each vertex at most one out and one in) into maximal chains.

    Open chains start where no edge comes in; the rest are closed loops, which
    repeat their first vertex at the end and start at their smallest vertex.
    """
    nxt = dict(zip(starts, ends, strict=True))
    incoming = set(ends)
    used: set[int] = set()
    chains: list[list[int]] = []
    for s in sorted(v for v in starts if v not in incoming):
        chain = [s]
        cur = s
        while cur in nxt:
            used.add(cur)
            cur = nxt[cur]
            chain.append(cur)
        chains.append(chain)
    for s in sorted(starts):
        if s in used:
            continue
        chain = [s]
        cur = s
        used.add(s)
        while True:
            cur = nxt[cur]
            chain.append(cur)
            if cur == s:
                break
            used.add(cur)
        chains.append(chain)
    return chains


def sharp_edges(topo: Topology, angle_deg: float) -> np.ndarray:
    """(e,) bool: edges whose dihedral angle exceeds ``angle_deg`` (creases)."""
    ef = topo.edge_faces
    cos_dihedral = np.einsum("ij,ij->i", topo.normals[ef[:, 0]], topo.normals[ef[:, 1]])
    return cos_dihedral <= np.cos(np.radians(angle_deg))


def corner_vertices(topo: Topology, sharp_angle_deg: float) -> np.ndarray:
    """Vertices where the surface itself has a corner.

    A corner is a cone tip whose face angles sum to at most pi (sharper
    than a half plane folded shut) or a vertex where two or more creases
    (:func:`sharp_edges`) meet. Any patch boundary through such a vertex may
    turn sharply there, whatever the segmentation does.

    Parameters
    ----------
    topo : Topology
    sharp_angle_deg : float

    Returns
    -------
    (n,) bool
    """
    n = len(topo.vertices)
    creases = np.bincount(topo.edges[sharp_edges(topo, sharp_angle_deg)].reshape(-1), minlength=n)
    return (vertex_angle_sums(topo.vertices, topo.faces) <= np.pi) | (creases >= 2)
