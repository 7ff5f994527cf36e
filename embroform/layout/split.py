"""Splitting a patch that cannot be packed (the paper's remedy, section 4.1).

When two patches overlap wherever they touch (a thin volume on a short
concave boundary, such as a bunny's ear), the offending patch is cut in two
along the collision. The cut is a chord of the patch: a shortest interior
edge path between two of its boundary vertices, which cuts a disk into
exactly two edge-connected disks. Of all chords, the one chosen leaves (almost)
none of the overlap on the side of the touching edge, then is the shortest,
then gives the most even parts. A flat patch cut in two stays flat (both parts
keep their ``uv``), so nothing is flattened again and the pooled edge error
is unchanged; the patch graph is rebuilt from the new labels. The parts can
then attach to the rest of the layout through other boundaries.
"""

from __future__ import annotations

import heapq
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import shapely

from ..errors import LayoutError
from ..flatten import FlatPatch, FlatPatches, edge_figures, pooled_rms
from ..graph import PatchGraph, build_graph
from ..mesh import Mesh
from ..segment import Segmentation
from .geometry import Hinge, polygon_area

MIN_PART_FACES = 4
MIN_PART_FRACTION = 0.15
"""A cut is only made if each side keeps this many faces, and this fraction of the patch."""

MAX_CHORD_ENDS = 48
"""At most this many boundary vertices of a patch are tried as ends of a cut."""

LEFT_TOLERANCE = 0.01
"""Fraction of an overlap that may stay on the touching side of a cut that counts as separating it."""


@dataclass(frozen=True)
class Collision:
    """Where a pair of patches collides, in the frame of the patch to split.

    Attributes
    ----------
    patch : int
        The patch to split.
    other : int
        The patch it collides with.
    boundary : int
        The boundary along which they were to touch (-1 if unknown).
    touch : (2,) float64
        A point of the touching edge in ``patch``'s ``uv``.
    centre : (2,) float64
        Centre of the overlap in ``patch``'s ``uv``.
    region : shapely geometry or None
        The overlap itself in ``patch``'s ``uv`` (``None``: only its centre is known).
    """

    patch: int
    other: int
    boundary: int
    touch: np.ndarray
    centre: np.ndarray
    region: shapely.Geometry | None = None


def hinge_collision(flat: FlatPatches, hinge: Hinge, patch: int) -> Collision:
    """The collision of a pruned boundary at its least-overlapping edge, seen from ``patch``.

    ``patch`` (one of the boundary's two patches) is the one to split: its
    part that reaches into the other is to be cut off.
    """
    cols = hinge_collisions(flat, hinge, patch)
    return min(cols, key=lambda c: c.region.area if c.region is not None else 0.0)


def hinge_collisions(flat: FlatPatches, hinge: Hinge, patch: int) -> list[Collision]:
    """The collision of a pruned boundary at each of its edges, seen from ``patch``."""
    a, b = hinge.a, hinge.b
    pa, pb = flat.patches[a], flat.patches[b]
    poly_a = shapely.Polygon(pa.uv[pa.boundary])
    loc_b = {int(g): i for i, g in enumerate(pb.vertices)}
    out = []
    for k, m in enumerate(hinge.motions):
        inter = shapely.intersection(poly_a, shapely.Polygon(pb.uv[pb.boundary] @ m[:2, :2].T + m[:2, 2]))
        edge_b = pb.uv[[loc_b[int(hinge.chain[k])], loc_b[int(hinge.chain[k + 1])]]].mean(axis=0)
        centre_a = np.asarray(inter.centroid.coords[0]) if not inter.is_empty else m[:2, :2] @ edge_b + m[:2, 2]
        if patch == b:
            # the overlap in b's frame
            inv_r = m[:2, :2].T
            region_b = shapely.transform(inter, lambda xy, m=m, inv_r=inv_r: (xy - m[:2, 2]) @ inv_r.T)
            out.append(Collision(b, a, hinge.boundary, edge_b, inv_r @ (centre_a - m[:2, 2]), region_b))
        else:
            out.append(Collision(a, b, hinge.boundary, m[:2, :2] @ edge_b + m[:2, 2], centre_a, inter))
    return out


def pick_collision(flat: FlatPatches, cols: list[Collision]) -> Collision | None:
    """The collision whose best cut (:func:`best_cut`) costs least, or ``None`` if none can be cut."""
    best: tuple[float, int] | None = None
    for i, col in enumerate(cols):
        cut = best_cut(flat.patches[col.patch], col)
        if cut is not None and (best is None or cut[0] < best[0]):
            best = (cut[0], i)
    return None if best is None else cols[best[1]]


def split_patch(mesh: Mesh, flat: FlatPatches, col: Collision) -> tuple[FlatPatches, PatchGraph, Segmentation, str]:
    """Cut ``col.patch`` in two along a mesh path that separates its overlap from its touching edge.

    Every shortest interior edge path between two boundary vertices of the
    patch (a chord: it cuts a disk into exactly two disks) is a candidate.
    The chosen one leaves the least of the overlap (``col.region``, or the
    face at ``col.centre`` when the region is unknown) on the side of the
    touching edge, then is the shortest, then the most even; both parts keep
    at least ``MIN_PART_FACES`` faces and ``MIN_PART_FRACTION`` of the patch.

    Returns
    -------
    flat, graph, segmentation
        The new patches (the cut-off part gets the next index), the rebuilt
        patch graph and the labels.
    report : str
        What was split, for the layout's ``splits``.

    Raises
    ------
    LayoutError
        If no chord separates the overlap from the touching edge with both
        parts large enough.
    """
    p = flat.patches[col.patch]
    cut = best_cut(p, col)
    if cut is None:
        raise LayoutError(
            f"Patch {col.patch} could not be split across its collision with patch {col.other}.",
            "Segment the mesh again with more patches.",
        )
    parts = [np.flatnonzero(~cut[1]), np.flatnonzero(cut[1])]
    parts.sort(key=lambda c: -len(c))
    labels = np.empty(mesh.n_faces, dtype=np.int64)
    new_patches: list[FlatPatch] = []
    next_index = len(flat.patches)
    for fp in flat.patches:
        if fp.index != col.patch:
            labels[fp.faces] = fp.index
            new_patches.append(fp)
            continue
        for j, comp in enumerate(parts):
            index = fp.index if j == 0 else next_index + j - 1
            labels[fp.faces[comp]] = index
            new_patches.append(_sub_patch(fp, comp, index, mesh.vertices))
    new_patches.sort(key=lambda q: q.index)
    flat2 = FlatPatches(tuple(new_patches), pooled_rms(new_patches), flat.max_edge_error, flat.flipped, flat.self_crossing)
    seg = Segmentation(labels, len(new_patches), "split")
    graph = build_graph(mesh, seg)
    faces = ", ".join(str(len(c)) for c in parts)
    made = ", ".join(str(q) for q in [col.patch] + list(range(next_index, next_index + len(parts) - 1)))
    report = (
        f"patch {col.patch} split into patches {made} ({faces} faces) across its collision with patch "
        f"{col.other}" + (f" along boundary {col.boundary}" if col.boundary >= 0 else "")
    )
    return flat2, graph, seg, report


def best_cut(p: FlatPatch, col: Collision) -> tuple[float, np.ndarray] | None:
    """The best chord of ``p`` for collision ``col``, or ``None`` if no chord qualifies.

    Returns
    -------
    cost : float
        Below 10 if the cut leaves none of the overlap on the touching side;
        then the cut's length relative to the patch's size, less a bonus for
        even parts.
    far : (k,) bool
        Per local face: on the far side of the cut (away from the touching edge).
    """
    n_f = len(p.triangles)
    need = max(MIN_PART_FACES, MIN_PART_FRACTION * n_f)
    if n_f < 2 * need:
        return None
    weight = _overlap_weights(p, col)
    if weight.sum() <= 0:
        return None
    touch_face = _touch_face(p, col.touch)
    dual = _Dual(p.triangles)
    scale = float(np.sqrt(max(abs(polygon_area(p.uv[p.boundary])), 1e-300)))
    best: tuple[float, np.ndarray] | None = None
    for path, length in chords(p):
        near = dual.side(path, touch_face)
        far = ~near
        small = min(int(near.sum()), int(far.sum()))
        if small < need or weight[far].sum() <= 0:
            continue
        left = float(weight[near].sum() / weight.sum())
        cost = (left > LEFT_TOLERANCE) * 10.0 + left + length / scale - 0.5 * small / n_f
        if best is None or cost < best[0]:
            best = (cost, far)
    return best


def chords(p: FlatPatch) -> list[tuple[list[int], float]]:
    """Shortest interior edge paths between two boundary vertices of a disk patch.

    The ends are every boundary vertex, or ``MAX_CHORD_ENDS`` of them evenly
    spread along the boundary of a large patch.

    A path runs through interior vertices only and uses no boundary edge, so
    it cuts the disk into exactly two disks.

    Returns
    -------
    list of (path, length)
        Local vertex ids from one boundary vertex to another, and the path's
        length in ``uv`` (mesh units).
    """
    on_loop = np.zeros(len(p.vertices), dtype=bool)
    on_loop[p.boundary] = True
    loop_edges = {(min(int(a), int(b)), max(int(a), int(b))) for a, b in zip(p.boundary, np.roll(p.boundary, -1), strict=True)}
    nbr: dict[int, list[tuple[int, float]]] = defaultdict(list)
    for e in _edge_faces(p.triangles):
        if e in loop_edges:
            continue
        a, b = e
        w = float(np.linalg.norm(p.uv[a] - p.uv[b]))
        nbr[a].append((b, w))
        nbr[b].append((a, w))
    step = max(1, int(np.ceil(len(p.boundary) / MAX_CHORD_ENDS)))
    ends = {int(v) for v in p.boundary[::step]}
    out = []
    for src in sorted(ends):
        dist = {src: 0.0}
        prev: dict[int, int] = {}
        heap = [(0.0, src)]
        done: set[int] = set()
        while heap:
            d, u = heapq.heappop(heap)
            if u in done:
                continue
            done.add(u)
            if on_loop[u] and u != src:
                if u > src and u in ends:
                    path = [u]
                    while path[-1] != src:
                        path.append(prev[path[-1]])
                    out.append((path[::-1], d))
                continue  # a path ends at the boundary
            for w, length in nbr[u]:
                nd = d + length
                if nd < dist.get(w, np.inf):
                    dist[w] = nd
                    prev[w] = u
                    heapq.heappush(heap, (nd, w))
    return out


def _overlap_weights(p: FlatPatch, col: Collision) -> np.ndarray:
    """Area of the collision's overlap on each face (k,) float64 (1 on the centre face if unknown)."""
    if col.region is not None and not shapely.is_empty(col.region) and shapely.area(col.region) > 0:
        tris = shapely.polygons(p.uv[p.triangles])
        return np.asarray(shapely.area(shapely.intersection(tris, col.region)), dtype=np.float64)
    out = np.zeros(len(p.triangles))
    cent = p.uv[p.triangles].mean(axis=1)
    out[int(np.argmin(np.linalg.norm(cent - col.centre, axis=1)))] = 1.0
    return out


def _touch_face(p: FlatPatch, touch: np.ndarray) -> int:
    """The face on the boundary edge nearest ``touch`` (the edge the patch is attached by)."""
    loop = p.boundary
    mid = 0.5 * (p.uv[loop] + p.uv[np.roll(loop, -1)])
    k = int(np.argmin(np.linalg.norm(mid - touch, axis=1)))
    a, b = int(loop[k]), int(loop[(k + 1) % len(loop)])
    return _edge_faces(p.triangles)[(min(a, b), max(a, b))][0]


def _edge_faces(tri: np.ndarray) -> dict[tuple[int, int], list[int]]:
    """Faces on each edge (sorted local vertex pair) of a patch."""
    owner: dict[tuple[int, int], list[int]] = defaultdict(list)
    for f, t in enumerate(tri):
        for k in range(3):
            a, b = int(t[k]), int(t[(k + 1) % 3])
            owner[(min(a, b), max(a, b))].append(f)
    return owner


class _Dual:
    """The edge adjacency of a patch's faces, for splitting it along vertex paths."""

    def __init__(self, tri: np.ndarray) -> None:
        self.n = len(tri)
        pairs = [(e, fs) for e, fs in _edge_faces(tri).items() if len(fs) == 2]
        self.index = {e: i for i, (e, _fs) in enumerate(pairs)}
        self.fa = np.asarray([fs[0] for _e, fs in pairs], dtype=np.int64)
        self.fb = np.asarray([fs[1] for _e, fs in pairs], dtype=np.int64)

    def side(self, path: list[int], start: int) -> np.ndarray:
        """Faces (k,) bool reached from face ``start`` without crossing the edges of ``path``."""
        keep = np.ones(len(self.fa), dtype=bool)
        keep[[self.index[(min(a, b), max(a, b))] for a, b in zip(path[:-1], path[1:], strict=True)]] = False
        adj = scipy.sparse.coo_matrix(
            (np.ones(int(keep.sum())), (self.fa[keep], self.fb[keep])), shape=(self.n, self.n)
        ).tocsr()
        _n, comp = scipy.sparse.csgraph.connected_components(adj, directed=False)
        return comp == comp[start]


def _sub_patch(fp: FlatPatch, comp: np.ndarray, index: int, points: np.ndarray) -> FlatPatch:
    """The part ``comp`` (local face ids) of a flat patch as a patch of its own.

    ``points`` (n_vertices, 3) float64 are the mesh's vertices: the part's
    edge errors and areas are measured again (its ``uv`` is the patch's).
    """
    tri = fp.triangles[comp]
    used = np.unique(tri)
    remap = np.full(len(fp.vertices), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    tri_local = remap[tri]
    loop = boundary_loop(tri_local)
    if loop is None:
        raise LayoutError(
            f"Splitting patch {fp.index} would leave a part that is not a topological disk.",
            "Segment the mesh again with more patches.",
        )
    xyz, uv = points[fp.vertices[used]], fp.uv[used]
    e3 = xyz[tri_local]
    areas = 0.5 * np.linalg.norm(np.cross(e3[:, 1] - e3[:, 0], e3[:, 2] - e3[:, 0]), axis=1)
    rms, max_err, area_ratio = edge_figures(xyz, uv, tri_local, areas)
    return FlatPatch(
        index, fp.faces[comp], fp.vertices[used], tri_local, uv, loop,
        rms, max_err, area_ratio, 0, fp.boundary_simple, float(areas.sum()),
    )


def boundary_loop(tri: np.ndarray) -> np.ndarray | None:
    """The one boundary loop of a triangulated disk, following the triangles' orientation.

    Returns ``None`` if the triangles do not form a disk (several loops, or
    a vertex visited twice).
    """
    count: dict[tuple[int, int], int] = defaultdict(int)
    for t in tri:
        for k in range(3):
            a, b = int(t[k]), int(t[(k + 1) % 3])
            count[(min(a, b), max(a, b))] += 1
    nxt: dict[int, int] = {}
    for t in tri:
        for k in range(3):
            a, b = int(t[k]), int(t[(k + 1) % 3])
            if count[(min(a, b), max(a, b))] == 1:
                if a in nxt:
                    return None
                nxt[a] = b
    if not nxt:
        return None
    start = min(nxt)
    loop = [start]
    while nxt[loop[-1]] != start:
        loop.append(nxt[loop[-1]])
        if len(loop) > len(nxt):
            return None
    if len(loop) != len(nxt):
        return None
    n_v = len(np.unique(tri))
    n_e = len(count)
    if n_v - n_e + len(tri) != 1:
        return None
    return np.asarray(loop, dtype=np.int64)
