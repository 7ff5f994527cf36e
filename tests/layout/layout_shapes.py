"""Exactly flattenable test inputs for the layout stage.

``box(...)`` is a box mesh whose six sides are the patches, flattened exactly
by projection; ``polygon_patches(...)`` builds FlatPatches / PatchGraph from
2D polygons directly (crafted cases such as an unpackable pair);
``random_rigid(...)`` draws a rigid motion for random moves.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

from embroform.flatten import FlatPatch, FlatPatches
from embroform.graph import Boundary, PatchGraph
from embroform.layout.split import boundary_loop
from embroform.mesh import Mesh


def flat_from_uv(mesh: Mesh, labels: np.ndarray, uv_of) -> FlatPatches:
    """FlatPatches from labels and a function ``uv_of(patch, xyz (p, 3)) -> (p, 2)``."""
    patches = []
    for i in range(int(labels.max()) + 1):
        faces = np.flatnonzero(labels == i)
        verts = np.unique(mesh.faces[faces])
        loc = {int(g): k for k, g in enumerate(verts)}
        tri = np.asarray([[loc[int(g)] for g in f] for f in mesh.faces[faces]], np.int64)
        uv = uv_of(i, mesh.vertices[verts])
        patches.append(FlatPatch(i, faces, verts, tri, uv, boundary_loop(tri), 0.0, 0.0, 1.0, 0))
    return FlatPatches(tuple(patches), 0.0, 0.0, 0)


def graph_from_labels(mesh: Mesh, labels: np.ndarray) -> PatchGraph:
    """The patch graph: chains of mesh edges between label pairs, split at corners."""
    edge_faces: dict[tuple[int, int], list[int]] = defaultdict(list)
    for f, tri in enumerate(mesh.faces):
        for k in range(3):
            a, b = int(tri[k]), int(tri[(k + 1) % 3])
            edge_faces[(min(a, b), max(a, b))].append(f)
    vert_labels: dict[int, set[int]] = defaultdict(set)
    for f, tri in enumerate(mesh.faces):
        for g in tri:
            vert_labels[int(g)].add(int(labels[f]))
    corners = {v for v, ls in vert_labels.items() if len(ls) >= 3}
    by_pair: dict[tuple[int, int], list[tuple[int, int]]] = defaultdict(list)
    for (a, b), fs in edge_faces.items():
        la, lb = sorted({int(labels[f]) for f in fs})[:2] if len({int(labels[f]) for f in fs}) == 2 else (0, 0)
        if la != lb:
            by_pair[(la, lb)].append((a, b))
    boundaries = []
    for pair in sorted(by_pair):
        edges = by_pair[pair]
        adj: dict[int, list[int]] = defaultdict(list)
        for a, b in edges:
            adj[a].append(b)
            adj[b].append(a)
        used: set[tuple[int, int]] = set()
        starts = [v for v in adj if v in corners or len(adj[v]) != 2] or [min(adj)]
        for s in starts + sorted(adj):
            for w in adj[s]:
                if (min(s, w), max(s, w)) in used:
                    continue
                chain = [s, w]
                used.add((min(s, w), max(s, w)))
                while chain[-1] not in corners and chain[-1] != s:
                    nxt = [x for x in adj[chain[-1]] if (min(x, chain[-1]), max(x, chain[-1])) not in used]
                    if not nxt:
                        break
                    used.add((min(nxt[0], chain[-1]), max(nxt[0], chain[-1])))
                    chain.append(nxt[0])
                c = np.asarray(chain, np.int64)
                length = float(np.linalg.norm(np.diff(mesh.vertices[c], axis=0), axis=1).sum())
                boundaries.append(Boundary(len(boundaries), pair, c, length))
    return PatchGraph(int(labels.max()) + 1, tuple(boundaries), np.asarray(sorted(corners), np.int64))


def box(size=(1.0, 1.0, 1.0), cells: int = 3) -> tuple[Mesh, np.ndarray, FlatPatches, PatchGraph]:
    """A box with ``cells`` x ``cells`` quads per side; each side one patch.

    Side ``2 * axis + (sign > 0)`` lies on the plane ``x[axis] = 0`` or
    ``size[axis]``; its ``uv`` are two box coordinates ordered so that the
    outward side faces up (counter-clockwise triangles).
    """
    size = np.asarray(size, float)
    index: dict[tuple, int] = {}
    faces, labels = [], []

    def vid(p: tuple) -> int:
        return index.setdefault(p, len(index))

    for axis in range(3):
        u, w = (axis + 1) % 3, (axis + 2) % 3
        for sign in (-1, 1):
            side = 2 * axis + (sign > 0)
            for i in range(cells):
                for j in range(cells):
                    quad = []
                    for a, b in ((i, j), (i + 1, j), (i + 1, j + 1), (i, j + 1)):
                        p = [0, 0, 0]
                        p[axis] = cells if sign > 0 else 0
                        p[u], p[w] = a, b
                        quad.append(vid(tuple(p)))
                    q0, q1, q2, q3 = quad
                    tris = [[q0, q1, q2], [q0, q2, q3]]
                    if sign < 0:
                        tris = [t[::-1] for t in tris]
                    faces += tris
                    labels += [side, side]
    verts = np.zeros((len(index), 3))
    for p, k in index.items():
        verts[k] = np.asarray(p, float) / cells * size
    mesh = Mesh(verts, np.asarray(faces, np.int64), "box", "", ())
    labels_a = np.asarray(labels, np.int64)

    def uv_of(i: int, xyz: np.ndarray) -> np.ndarray:
        axis, positive = divmod(i, 2)
        u, w = (axis + 1) % 3, (axis + 2) % 3
        return xyz[:, [u, w]] if positive else xyz[:, [w, u]]

    return mesh, labels_a, flat_from_uv(mesh, labels_a, uv_of), graph_from_labels(mesh, labels_a)


def polygon_patches(polys: list[np.ndarray], ids: list[list[int]]) -> tuple[Mesh, FlatPatches, PatchGraph]:
    """Crafted 2D patches: CCW polygons with the global vertex id of each corner.

    Boundaries are the maximal runs of consecutive global ids shared by two
    polygons (chains are taken from the first polygon's order). Triangles are
    fans (the layout never reads them).
    """
    n_vert = max(max(i) for i in ids) + 1
    xyz = np.zeros((n_vert, 3))
    for poly, gid in zip(polys, ids, strict=True):
        xyz[gid, :2] = poly
    patches = []
    for k, (poly, gid) in enumerate(zip(polys, ids, strict=True)):
        m = len(poly)
        tri = np.asarray([[0, j, j + 1] for j in range(1, m - 1)], np.int64)
        patches.append(FlatPatch(k, np.arange(len(tri)), np.asarray(gid, np.int64), tri, np.asarray(poly, float),
                                 np.arange(m, dtype=np.int64), 0.0, 0.0, 1.0, 0))
    boundaries = []
    for a in range(len(polys)):
        for b in range(a + 1, len(polys)):
            ea = {(ids[a][j], ids[a][(j + 1) % len(ids[a])]) for j in range(len(ids[a]))}
            eb = {(ids[b][(j + 1) % len(ids[b])], ids[b][j]) for j in range(len(ids[b]))}
            shared = [e for e in ((ids[a][j], ids[a][(j + 1) % len(ids[a])]) for j in range(len(ids[a]))) if e in eb]
            del ea
            if not shared:
                continue
            chain = [shared[0][0], shared[0][1]]
            for e in shared[1:]:
                if e[0] == chain[-1]:
                    chain.append(e[1])
                else:
                    c = np.asarray(chain, np.int64)
                    boundaries.append(Boundary(len(boundaries), (a, b), c, _length(xyz, c)))
                    chain = [e[0], e[1]]
            c = np.asarray(chain, np.int64)
            boundaries.append(Boundary(len(boundaries), (a, b), c, _length(xyz, c)))
    mesh = Mesh(xyz, np.zeros((0, 3), np.int64), "crafted", "", ())
    return mesh, FlatPatches(tuple(patches), 0.0, 0.0, 0), PatchGraph(len(polys), tuple(boundaries), np.zeros(0, np.int64))


def _length(xyz: np.ndarray, chain: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(xyz[chain], axis=0), axis=1).sum())


def random_rigid(rng: np.random.Generator, reach: float) -> np.ndarray:
    """A random (3, 3) rigid motion: any rotation, a translation of up to ``reach`` per axis."""
    a = rng.uniform(0, 2 * np.pi)
    m = np.eye(3)
    m[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    m[:2, 2] = rng.uniform(-reach, reach, 2)
    return m
