"""Generated test inputs for the points/areas/route stages: real ``Layout`` objects.

The layout stage proper anneals which edges touch; here a tiny deterministic
packer stands in for it: it takes a mesh, face labels, the kept boundaries
and the touching edge of each, flattens the patches with the real
``flatten``, places every child patch by the rigid motion that lays its copy
of the touching edge onto the parent's, glues the run of edges whose copies
coincide, and walks the merged outer contour. The result is a real
:class:`embroform.layout.Layout`, so the tests exercise exactly the contract
the pipeline uses.

Meshes: a cube whose six faces are the patches (unfolded into a cross, every
kept side glued along its whole length), and a capped cylinder (two caps and
two half-side patches) whose caps touch the sides at one short edge, so the
contour opens in real V-shaped gaps there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from embroform.flatten import FlatPatches, flatten
from embroform.graph import PatchGraph, build_graph
from embroform.layout import Layout
from embroform.mesh import Mesh, mesh_from_arrays
from embroform.params import HOOPS, FlattenParams
from embroform.segment import Segmentation


@dataclass(frozen=True)
class Case:
    mesh: Mesh
    graph: PatchGraph
    flat: FlatPatches
    layout: Layout


# ------------------------------------------------------------------ meshes


def cube_mesh(n: int = 6, size: float = 1.0) -> tuple[Mesh, np.ndarray]:
    """A cube with an n x n grid per face; labels = face of the cube (0..5)."""
    import trimesh

    verts, faces, labels = [], [], []
    axes = [(0, 1, 2, 1.0), (0, 1, 2, -1.0), (1, 2, 0, 1.0), (1, 2, 0, -1.0), (2, 0, 1, 1.0), (2, 0, 1, -1.0)]
    g = np.linspace(-0.5, 0.5, n + 1) * size
    for label, (a, b, c, sign) in enumerate(axes):
        base = len(verts)
        for i in range(n + 1):
            for j in range(n + 1):
                p = np.zeros(3)
                p[a], p[b], p[c] = g[i], g[j], 0.5 * size * sign
                verts.append(p)
        for i in range(n):
            for j in range(n):
                q = [base + i * (n + 1) + j, base + (i + 1) * (n + 1) + j, base + (i + 1) * (n + 1) + j + 1, base + i * (n + 1) + j + 1]
                tri = [(q[0], q[1], q[2]), (q[0], q[2], q[3])]
                for t in tri:
                    faces.append(t if sign > 0 else t[::-1])
                    labels.append(label)
    tm = trimesh.Trimesh(np.array(verts), np.array(faces), process=True)
    # trimesh merges vertices but keeps face order; labels follow the faces.
    tm.fix_normals()
    return mesh_from_arrays(tm.vertices, tm.faces, name="cube"), np.array(labels)


def capped_cylinder_mesh(n: int = 24, rings: int = 4, radius: float = 1.0, height: float = 1.5) -> tuple[Mesh, np.ndarray]:
    """A closed cylinder: labels 0 = top cap, 1 = bottom cap, 2/3 = the two half sides."""
    verts = []
    th = 2 * np.pi * np.arange(n) / n
    zs = np.linspace(0, height, rings + 1)
    for z in zs:
        for t in th:
            verts.append((radius * np.cos(t), radius * np.sin(t), z))
    top, bottom = len(verts), len(verts) + 1
    verts += [(0.0, 0.0, height), (0.0, 0.0, 0.0)]
    faces, labels = [], []
    for r in range(rings):
        for k in range(n):
            a, b = r * n + k, r * n + (k + 1) % n
            c, d = a + n, b + n
            lab = 2 if k < n // 2 else 3
            faces += [(a, b, d), (a, d, c)]
            labels += [lab, lab]
    for k in range(n):
        a, b = rings * n + k, rings * n + (k + 1) % n
        faces.append((a, b, top))
        labels.append(0)
        faces.append((k, bottom, (k + 1) % n))
        labels.append(1)
    mesh = mesh_from_arrays(np.array(verts, float), np.array(faces), name="cylinder")
    return mesh, np.array(labels)


# ------------------------------------------------------------------ packer


def _rigid_onto(src_a, src_b, dst_a, dst_b) -> np.ndarray:
    """2x3 rigid motion (no reflection) taking segment src onto dst."""
    ds, dd = src_b - src_a, dst_b - dst_a
    ang = np.arctan2(dd[1], dd[0]) - np.arctan2(ds[1], ds[0])
    c, s = np.cos(ang), np.sin(ang)
    r = np.array([[c, -s], [s, c]])
    mid_s, mid_d = (src_a + src_b) / 2, (dst_a + dst_b) / 2
    return np.hstack([r, (mid_d - r @ mid_s)[:, None]])


def pack(mesh: Mesh, labels: np.ndarray, kept: dict[int, int] | None = None, scale_mm: float = 60.0) -> Case:
    """Lay out a segmentation with the given kept boundaries and touching edges.

    Parameters
    ----------
    kept : dict boundary index -> touching chain edge index, or None
        ``None`` keeps a breadth-first tree from patch 0 (longest boundary
        first) touching at the middle edge of each.
    scale_mm : float
        Millimetres per mesh unit.
    """
    seg = Segmentation(labels=np.asarray(labels, np.int64), n_patches=int(labels.max()) + 1, method="labels-file")
    graph = build_graph(mesh, seg)
    flat = flatten(mesh, seg, FlattenParams(arap_iterations=10))
    n = seg.n_patches
    if kept is None:
        kept = {}
        seen = {0}
        frontier = [0]
        while frontier:
            p = frontier.pop(0)
            for b in sorted(graph.boundaries, key=lambda b: -b.length):
                if p in b.patches:
                    q = b.patches[0] if b.patches[1] == p else b.patches[1]
                    if q not in seen:
                        seen.add(q)
                        frontier.append(q)
                        kept[b.index] = (len(b.vertices) - 1) // 2
    uvg = []  # per patch: dict global vertex -> uv
    for fp in flat.patches:
        uvg.append({int(g): fp.uv[i] for i, g in enumerate(fp.vertices)})
    mats: dict[int, np.ndarray] = {0: np.hstack([np.eye(2), np.zeros((2, 1))])}
    parent = np.full(n, -1, np.int64)
    pending = dict(kept)
    while pending:
        for bi, j in list(pending.items()):
            b = graph.boundaries[bi]
            p, q = b.patches
            if q in mats and p not in mats:
                p, q = q, p
            if p not in mats:
                continue
            a, c = int(b.vertices[j]), int(b.vertices[j + 1])
            mp = mats[p]
            pa, pc = mp[:, :2] @ uvg[p][a] + mp[:, 2], mp[:, :2] @ uvg[p][c] + mp[:, 2]
            mats[q] = _rigid_onto(uvg[q][a], uvg[q][c], pa, pc)
            parent[q] = p
            del pending[bi]

    def pos(p: int, v: int) -> np.ndarray:
        return mats[p][:, :2] @ uvg[p][v] + mats[p][:, 2]

    # directed boundary edges of every placed patch (CCW), minus glued ones
    tol = 1e-6
    glued: set[tuple[int, int, int]] = set()
    spans = []
    for bi, j in kept.items():
        b = graph.boundaries[bi]
        p, q = b.patches
        ch = b.vertices
        lo = hi = j
        while lo > 0 and np.allclose(pos(p, int(ch[lo - 1])), pos(q, int(ch[lo - 1])), atol=tol):
            lo -= 1
        while hi + 1 < len(ch) - 1 and np.allclose(pos(p, int(ch[hi + 2])), pos(q, int(ch[hi + 2])), atol=tol):
            hi += 1
        spans.append((lo, hi))
        for e in range(lo, hi + 1):
            u, w = int(ch[e]), int(ch[e + 1])
            for pp in (p, q):
                glued.add((pp, u, w))
                glued.add((pp, w, u))
    out_edges: dict[int, list[tuple[int, int, int]]] = {}
    for fp in flat.patches:
        loop = fp.vertices[fp.boundary]
        for k in range(len(loop)):
            u, w = int(loop[k]), int(loop[(k + 1) % len(loop)])
            if (fp.index, u, w) not in glued:
                out_edges.setdefault(u, []).append((fp.index, u, w))
    total = sum(len(v) for v in out_edges.values())
    # ARAP copies of a touching edge differ slightly in length: snap within a fraction of an edge
    snap = 0.3 * float(np.median([np.linalg.norm(np.diff(fp.uv[fp.boundary], axis=0), axis=1).mean() for fp in flat.patches]))

    def take(v: int, at: np.ndarray) -> tuple[int, int, int]:
        cands = out_edges[v]
        dist = [float(np.linalg.norm(pos(p, v) - at)) for p, _, _ in cands]
        k = int(np.argmin(dist))
        if dist[k] > snap:
            raise AssertionError("the test packer lost the contour")
        return cands.pop(k)

    first = next(iter(out_edges))
    p0 = out_edges[first][0][0]
    start = (first, tuple(pos(p0, first)))
    pts, pat, ver = [], [], []
    cur = take(first, pos(p0, first))
    for _ in range(total):
        p, u, w = cur
        pts.append(pos(p, u))
        pat.append(p)
        ver.append(u)
        there = pos(p, w)
        if w == start[0] and np.allclose(there, start[1], atol=1e-9):
            break
        cur = take(w, there)
    contour = np.array(pts) * scale_mm
    local = [int(np.flatnonzero(flat.patches[p].vertices == v)[0]) for p, v in zip(pat, ver, strict=True)]
    shift = -(contour.max(axis=0) + contour.min(axis=0)) / 2
    contour = contour + shift
    angles = np.array([np.arctan2(mats[i][1, 0], mats[i][0, 0]) for i in range(n)])
    offsets = np.array([mats[i][:, 2] * scale_mm + shift for i in range(n)])
    kept_idx = np.array(list(kept), np.int64)
    layout = Layout(
        hoop=HOOPS["bernina-jumbo"],
        scale_mm_per_unit=float(scale_mm),
        angles=angles,
        offsets_mm=offsets,
        parent=parent,
        kept=kept_idx,
        kept_patches=np.array([graph.boundaries[b].patches for b in kept_idx], np.int64).reshape(-1, 2),
        touch_edge=np.array([kept[b] for b in kept_idx], np.int64),
        touch_vertices=np.array([graph.boundaries[b].vertices[[kept[b], kept[b] + 1]] for b in kept_idx], np.int64).reshape(-1, 2),
        touch_span=np.array(spans, np.int64).reshape(-1, 2),
        contour_mm=contour,
        contour_patch=np.array(pat, np.int64),
        contour_vertex=np.array(ver, np.int64),
        contour_local=np.array(local, np.int64),
        hoop_rotation=0.0,
        bbox_mm=np.r_[contour.min(axis=0), contour.max(axis=0)],
        margin_mm=10.0,
        allowance_mm=4.3,
        clearance_mm=7.0,
        overlap_area_mm2=0.0,
        min_clearance_mm=float("inf"),
        object_max_dim_mm=float(mesh.max_dimension * scale_mm),
        max_object_dim_mm=float(mesh.max_dimension * scale_mm),
        hoop_fill=0.0,
        spanning_trees=1,
        anneal_states_per_s=0.0,
        anneal_states=0,
    )
    return Case(mesh, graph, flat, layout)


def cube_case(n: int = 6, scale_mm: float = 60.0) -> Case:
    mesh, labels = cube_mesh(n)
    return pack(mesh, labels, scale_mm=scale_mm)


def cylinder_case(n: int = 24, rings: int = 4, touch: tuple[int, int] = (6, 6), scale_mm: float = 40.0, height: float = 1.5) -> Case:
    """Capped cylinder: sides glued on one vertical seam, caps touching at one arc edge.

    ``touch`` gives the touching edge index on the top-cap and bottom-cap
    boundaries (each a half circle of n/2 edges).
    """
    mesh, labels = capped_cylinder_mesh(n, rings, height=height)
    seg = Segmentation(labels=labels, n_patches=4, method="labels-file")
    graph = build_graph(mesh, seg)
    kept: dict[int, int] = {}
    sides = [b for b in graph.boundaries if b.patches == (2, 3)]
    kept[sides[0].index] = (len(sides[0].vertices) - 1) // 2
    top = next(b for b in graph.boundaries if b.patches == (0, 2))
    bot = next(b for b in graph.boundaries if b.patches == (1, 3))
    kept[top.index] = min(touch[0], len(top.vertices) - 2)
    kept[bot.index] = min(touch[1], len(bot.vertices) - 2)
    return pack(mesh, labels, kept=kept, scale_mm=scale_mm)
