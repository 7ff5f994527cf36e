"""Splitting a patch that cannot be packed (the paper's remedy, section 4.1).

When two patches overlap wherever they touch (a thin volume on a short
concave boundary, such as a bunny's ear), the offending patch is cut in two
along the collision: the faces beyond a straight line, drawn across the
patch halfway between the touching edge and the centre of the overlap, become
a new patch. A flat patch cut in two stays flat (both parts keep their
``uv``), so nothing is flattened again; the patch graph is rebuilt from the
new labels. The parts can then attach to the rest of the layout through
other boundaries.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import shapely

from .errors import LayoutError
from .flatten import FlatPatch, FlatPatches
from .graph import PatchGraph, build_graph
from .layout_geometry import Hinge
from .mesh import Mesh
from .segment import Segmentation

MIN_PART_FACES = 4
MIN_PART_FRACTION = 0.15
"""A cut is only made if each side keeps this many faces, and this fraction of the patch."""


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
    """

    patch: int
    other: int
    boundary: int
    touch: np.ndarray
    centre: np.ndarray


def hinge_collision(flat: FlatPatches, hinge: Hinge, patch: int) -> Collision:
    """The collision of a pruned boundary at its least-overlapping edge, seen from ``patch``.

    ``patch`` (one of the boundary's two patches) is the one to split: its
    part that reaches into the other is to be cut off.
    """
    a, b = hinge.a, hinge.b
    pa, pb = flat.patches[a], flat.patches[b]
    poly_a = shapely.Polygon(pa.uv[pa.boundary])
    best = None
    for k, m in enumerate(hinge.motions):
        q = pb.uv[pb.boundary] @ m[:2, :2].T + m[:2, 2]
        inter = shapely.intersection(poly_a, shapely.Polygon(q))
        if best is None or inter.area < best[0]:
            best = (inter.area, k, inter, m)
    assert best is not None
    _area, k, inter, m = best
    loc_b = {int(g): i for i, g in enumerate(pb.vertices)}
    edge_b = pb.uv[[loc_b[int(hinge.chain[k])], loc_b[int(hinge.chain[k + 1])]]].mean(axis=0)
    centre_a = np.asarray(inter.centroid.coords[0])
    if patch == b:
        # express the overlap centre in b's frame
        inv_r = m[:2, :2].T
        centre_b = inv_r @ (centre_a - m[:2, 2])
        return Collision(b, a, hinge.boundary, edge_b, centre_b)
    edge_a = m[:2, :2] @ edge_b + m[:2, 2]
    return Collision(a, b, hinge.boundary, edge_a, centre_a)


def split_patch(mesh: Mesh, flat: FlatPatches, col: Collision) -> tuple[FlatPatches, PatchGraph, Segmentation, str]:
    """Cut ``col.patch`` across the line halfway from the touch point to the overlap.

    Returns
    -------
    flat, graph, segmentation
        The new patches (the cut-off part or parts get the next indices), the
        rebuilt patch graph and the labels.
    report : str
        What was split, for the layout's ``splits``.

    Raises
    ------
    LayoutError
        If the cut leaves a part that is not a topological disk or no part at all.
    """
    p = flat.patches[col.patch]
    d = col.centre - col.touch
    if np.linalg.norm(d) == 0:
        d = np.array([1.0, 0.0])
    cent = p.uv[p.triangles].mean(axis=1)
    parts: list[np.ndarray] = []
    # halfway first; then nearer either end; last through the patch's own centre
    for mid in [col.touch + f * d for f in (0.5, 0.35, 0.65, 0.2, 0.8)] + [cent.mean(axis=0)]:
        far = (cent - mid) @ d > 0
        if min(far.sum(), (~far).sum()) < max(MIN_PART_FACES, MIN_PART_FRACTION * len(far)):
            continue
        parts = [comp for side in (~far, far) for comp in _components(p.triangles, np.flatnonzero(side))]
        break
    if len(parts) < 2:
        raise LayoutError(
            f"Patch {col.patch} could not be split across its collision with patch {col.other}.",
            "Segment the mesh again with more patches.",
        )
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
            new_patches.append(_sub_patch(fp, comp, index))
    new_patches.sort(key=lambda q: q.index)
    flat2 = FlatPatches(tuple(new_patches), flat.rms_edge_error, flat.max_edge_error, flat.flipped)
    seg = Segmentation(labels, len(new_patches), "split")
    graph = build_graph(mesh, seg)
    faces = ", ".join(str(len(c)) for c in parts)
    made = ", ".join(str(q) for q in [col.patch] + list(range(next_index, next_index + len(parts) - 1)))
    report = (
        f"patch {col.patch} split into patches {made} ({faces} faces) across its collision with patch "
        f"{col.other}" + (f" along boundary {col.boundary}" if col.boundary >= 0 else "")
    )
    return flat2, graph, seg, report


def _components(tri: np.ndarray, faces: np.ndarray) -> list[np.ndarray]:
    """Edge-connected components of a subset of a patch's triangles (local face ids)."""
    if len(faces) == 0:
        return []
    owner: dict[tuple[int, int], list[int]] = defaultdict(list)
    for f in faces:
        for k in range(3):
            a, b = int(tri[f, k]), int(tri[f, (k + 1) % 3])
            owner[(min(a, b), max(a, b))].append(int(f))
    nbr: dict[int, list[int]] = defaultdict(list)
    for fs in owner.values():
        if len(fs) == 2:
            nbr[fs[0]].append(fs[1])
            nbr[fs[1]].append(fs[0])
    seen: set[int] = set()
    out = []
    for f in faces:
        if int(f) in seen:
            continue
        stack, comp = [int(f)], []
        seen.add(int(f))
        while stack:
            x = stack.pop()
            comp.append(x)
            for y in nbr[x]:
                if y not in seen:
                    seen.add(y)
                    stack.append(y)
        out.append(np.asarray(sorted(comp), dtype=np.int64))
    return out


def _sub_patch(fp: FlatPatch, comp: np.ndarray, index: int) -> FlatPatch:
    """The part ``comp`` (local face ids) of a flat patch as a patch of its own."""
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
    return FlatPatch(
        index, fp.faces[comp], fp.vertices[used], tri_local, fp.uv[used], loop,
        fp.rms_edge_error, fp.max_edge_error, fp.area_ratio, 0,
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
