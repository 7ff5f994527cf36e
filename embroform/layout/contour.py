"""Exact checks, greedy repair, contour, hoop fit and picture (helpers of :mod:`embroform.layout`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import networkx as nx
import numpy as np
import shapely

from ..draw import TUNNEL, Canvas, colour
from ..errors import LayoutError
from ..flatten import FlatPatches
from .anneal import Tree, edge_motions
from .geometry import apply, convex_hull, pair_distances, pair_overlaps, seam_overlap_area

if TYPE_CHECKING:
    from .stage import Layout, Prepared

FIT_ANGLES = 1440
"""Rotations of the whole layout tried (over 180 degrees) when fitting the hoop."""


@dataclass(frozen=True)
class Placed:
    """One candidate layout in mesh units, with its exact checks (internal)."""

    tree: Tree
    choice: np.ndarray
    transforms: np.ndarray
    spans: np.ndarray
    edges: np.ndarray
    touching: np.ndarray
    overlaps: dict
    min_distance: float


def place_tree(prep: Prepared, flat: FlatPatches, tree: Tree, choice: np.ndarray) -> Placed:
    """Transforms (mesh units), glued runs and exact overlap/distance checks of a state."""
    n = prep.problem.n
    t = np.zeros((n, 3, 3))
    t[tree.root] = np.eye(3)
    spans, edges = [], []
    for e, (b, u, v) in enumerate(tree.edges):
        allowed, mot, _ends = edge_motions(prep.problem, b, u)
        k = int(allowed[choice[e]])
        t[v] = t[u] @ mot[choice[e]]
        edges.append(k)
        spans.append(prep.hinges[b].span[k])
    polys = [p.uv[p.boundary] @ t[i, :2, :2].T + t[i, :2, 2] for i, p in enumerate(flat.patches)]
    touching = _touching_pairs(prep, tree, np.asarray(spans, np.int64).reshape(-1, 2))
    overlaps = pair_overlaps(polys) if n > 1 else {}
    if prep.band > 0:
        overlaps = _outside_seam_bands(prep, flat, tree, spans, t, polys, overlaps)
    overlaps = {k: a for k, a in overlaps.items() if a > prep.area_tol}
    far = [(i, j) for i in range(n) for j in range(i + 1, n) if not touching[i, j]]
    dist = pair_distances(polys, far)
    return Placed(
        tree, np.asarray(choice), t, np.asarray(spans, np.int64).reshape(-1, 2), np.asarray(edges, np.int64),
        touching, overlaps, float(dist.min()) if len(dist) else float("inf"),
    )


def _outside_seam_bands(
    prep: Prepared, flat: FlatPatches, tree: Tree, spans: list, t: np.ndarray, polys: list[np.ndarray], overlaps: dict
) -> dict:
    """Overlaps with each kept boundary's pair counted outside its seam band only.

    Parallel kept boundaries cannot occur (a tree joins two patches once), so
    each glued pair has one seam; overlap anywhere else still counts.
    """
    out = dict(overlaps)
    for (b, u, v), (lo, hi) in zip(tree.edges, spans, strict=True):
        key = (min(u, v), max(u, v))
        if out.get(key, 0.0) <= prep.area_tol:
            continue
        h = prep.hinges[b]
        loc_u, loc_v = (h.local_a, h.local_b) if h.a == u else (h.local_b, h.local_a)
        copy_u = apply(t[u], flat.patches[u].uv[loc_u[lo : hi + 2]])
        copy_v = apply(t[v], flat.patches[v].uv[loc_v[lo : hi + 2]])
        inter = shapely.intersection(shapely.Polygon(polys[u]), shapely.Polygon(polys[v]))
        out[key] = seam_overlap_area(inter, copy_u, copy_v, prep.band)
    return out


def _touching_pairs(prep: Prepared, tree: Tree, spans: np.ndarray) -> np.ndarray:
    """(n, n) bool: joined by a kept boundary, or meeting at a glued corner point."""
    n = prep.problem.n
    out = np.eye(n, dtype=bool)
    at: dict[int, list[tuple[int, int]]] = {}
    for (b, u, v), (lo, hi) in zip(tree.edges, spans, strict=True):
        out[u, v] = out[v, u] = True
        chain = prep.hinges[b]
        for g in (chain.ends[lo][0], chain.ends[hi][1]):
            at.setdefault(int(g), []).append((u, v))
    for hinges in at.values():
        g = nx.Graph()
        g.add_edges_from(hinges)
        for comp in nx.connected_components(g):
            c = sorted(comp)
            out[np.ix_(c, c)] = True
    return out


def fit_scale(points: np.ndarray, usable: tuple[float, float]) -> tuple[float, float, np.ndarray]:
    """Largest scale (mm per unit) and best rotation fitting points into the usable field.

    Parameters
    ----------
    points : (p, 2) float64
        The layout in mesh units.
    usable : (float, float)
        Width and height of the usable field in mm.

    Returns
    -------
    scale : float
    angle : float
        Rotation of the layout (radians) that allows that scale.
    extent : (2,) float64
        Width and height of the rotated layout in mesh units.
    """
    hull = convex_hull(points)

    def scale_at(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c, s = np.cos(a), np.sin(a)
        x = np.outer(c, hull[:, 0]) - np.outer(s, hull[:, 1])
        y = np.outer(s, hull[:, 0]) + np.outer(c, hull[:, 1])
        w, h = np.ptp(x, axis=1), np.ptp(y, axis=1)
        return np.minimum(usable[0] / np.maximum(w, 1e-300), usable[1] / np.maximum(h, 1e-300)), w, h

    angles = np.pi * np.arange(FIT_ANGLES) / FIT_ANGLES
    sc, _, _ = scale_at(angles)
    best = float(angles[int(np.argmax(sc))])
    step = np.pi / FIT_ANGLES
    fine = best + np.linspace(-step, step, 201)
    sc, w, h = scale_at(fine)
    i = int(np.argmax(sc))
    return float(sc[i]), float(fine[i]), np.array([w[i], h[i]])


def touch_vertices(prep: Prepared, pl: Placed) -> np.ndarray:
    out = [prep.hinges[b].chain[[k, k + 1]] for (b, _u, _v), k in zip(pl.tree.edges, pl.edges, strict=True)]
    return np.asarray(out, np.int64).reshape(-1, 2)


def merged_contour(prep: Prepared, flat: FlatPatches, pl: Placed) -> tuple[list[int], list[int]]:
    """Walk the merged outer contour: each glued run is replaced by the child's loop.

    Starting on the root's boundary loop, every glued run of a kept boundary
    is skipped in the parent's loop and replaced by the child's loop from the
    run's entry vertex around to its exit vertex, recursively.

    Returns
    -------
    patch, local : list of int
        For each contour point, the patch owning the contour edge that starts
        there and the point's local vertex index in that patch.
    """
    loops = [p.boundary for p in flat.patches]
    pos = []
    for p in flat.patches:
        q = np.full(len(p.vertices), -1, dtype=np.int64)
        q[p.boundary] = np.arange(len(p.boundary))
        pos.append(q)
    local = [{int(g): i for i, g in enumerate(p.vertices)} for p in flat.patches]
    runs: dict[tuple[int, int], tuple[int, int, int, int]] = {}
    for (b, u, v), (lo, hi) in zip(pl.tree.edges, pl.spans, strict=True):
        chain = prep.hinges[b].chain
        a0, a1 = pos[u][local[u][int(chain[lo])]], pos[u][local[u][int(chain[lo + 1])]]
        forward = a1 == (a0 + 1) % len(loops[u])
        entry, exit_ = (chain[lo], chain[hi + 1]) if forward else (chain[hi + 1], chain[lo])
        start = int(pos[u][local[u][int(entry)]])
        runs[(u, start)] = (v, hi - lo + 1, int(pos[v][local[v][int(entry)]]), int(pos[v][local[v][int(exit_)]]))
    inside = {
        (u, (s + d) % len(loops[u])) for (u, s), (_v, rl, _e, _x) in runs.items() for d in range(1, rl)
    }
    root = pl.tree.root
    start = next((i for i in range(len(loops[root])) if (root, i) not in inside), None)
    if start is None:
        raise LayoutError("The root patch's whole boundary is glued; no contour remains.", "Report this mesh as a bug.")
    out_patch: list[int] = []
    out_local: list[int] = []

    def walk(patch: int, begin: int, stop: int) -> None:
        n_loop = len(loops[patch])
        i, first = begin, True
        while first or i != stop:
            first = False
            run = runs.get((patch, i))
            if run is not None:
                child, rl, c_entry, c_exit = run
                walk(child, c_entry, c_exit)
                i = (i + rl) % n_loop
            else:
                out_patch.append(patch)
                out_local.append(int(loops[patch][i]))
                i = (i + 1) % n_loop

    walk(root, start, start)
    return out_patch, out_local


# ------------------------------------------------------------------ picture


def draw_layout(lay: Layout, flat: FlatPatches) -> Canvas:
    """The layout in mm in the hoop frame: hoop, margin, patches coloured, touching edges marked.

    Patches are filled with their colour and numbered; each kept boundary's
    touching edge is a thick red mark; the contour (cut line) is black; the
    hoop field is dashed and the margin line dotted grey.
    """
    c = Canvas(
        title=f"layout: {lay.n_patches} patches, {lay.object_max_dim_mm:.0f} mm object in {lay.hoop.name} "
        f"({lay.hoop.width_mm:g} x {lay.hoop.height_mm:g} mm)"
    )
    hw, hh = lay.hoop.width_mm / 2, lay.hoop.height_mm / 2
    c.polyline([(-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh), (-hw, -hh)], stroke="#555555", width=1.0, dash=True)
    mw, mh = hw - lay.margin_mm, hh - lay.margin_mm
    c.polyline([(-mw, -mh), (mw, -mh), (mw, mh), (-mw, mh), (-mw, -mh)], stroke="#aaaaaa", width=0.8, dash=True)
    for i, p in enumerate(flat.patches):
        poly = lay.place(i, p.uv[p.boundary])
        c.polygon(poly, fill=colour(p.index), stroke="#666666", width=0.6)
        c.label(poly.mean(axis=0), str(p.index), size_px=10)
    if len(lay.contour_mm):
        c.polygon(lay.contour_mm, fill=None, stroke="#000000", width=1.4)
    for (g0, g1), child in zip(lay.touch_vertices, lay.kept_patches[:, 1], strict=True):
        child = int(child)
        p = flat.patches[child]
        k0 = int(np.flatnonzero(p.vertices == g0)[0])
        k1 = int(np.flatnonzero(p.vertices == g1)[0])
        c.polyline(lay.place(child, p.uv[[k0, k1]]), stroke=TUNNEL, width=4.0)
    return c


def _badness(prep: Prepared, pl: Placed) -> tuple[float, float, float]:
    """(overlap, clearance shortfall in mm, 1 / scale) of a placed candidate, to compare repairs."""
    pts = np.vstack([h @ pl.transforms[i, :2, :2].T + pl.transforms[i, :2, 2] for i, h in enumerate(prep.hull_list)])
    scale = prep.fixed_scale or fit_scale(pts, prep.usable_mm)[0]
    short = max(0.0, prep.clearance_mm - pl.min_distance * scale)
    return float(sum(pl.overlaps.values())), short, 1.0 / scale


def repair(prep: Prepared, flat: FlatPatches, pl: Placed, budget: int = 300) -> Placed:
    """Greedy exact repair of a candidate's overlaps (small ones the annealing's fields missed).

    For each colliding pair, every allowed touching edge of every kept
    boundary that separates the pair is tried, checked exactly; the change
    that most reduces (overlap, clearance shortfall, box size) is kept, until
    no overlap is left, nothing helps, or ``budget`` candidates were checked.
    """
    best, best_key = pl, _badness(prep, pl)
    tried = 0
    while best.overlaps and tried < budget:
        improved = None
        (i, j) = max(best.overlaps, key=best.overlaps.get)
        sub = _subtrees(best.tree)
        for e, (b, _u, _v) in enumerate(best.tree.edges):
            if (i in sub[e]) == (j in sub[e]):
                continue
            for k in range(len(prep.problem.allowed[b])):
                if k == best.choice[e] or tried >= budget:
                    continue
                tried += 1
                choice = best.choice.copy()
                choice[e] = k
                cand = place_tree(prep, flat, best.tree, choice)
                key = _badness(prep, cand)
                if key < best_key and (improved is None or key < improved[1]):
                    improved = (cand, key)
        if improved is None:
            break
        best, best_key = improved
    return best


def _subtrees(tree: Tree) -> list[set[int]]:
    """Patches below each tree edge."""
    children: dict[int, list[int]] = {}
    for _b, u, v in tree.edges:
        children.setdefault(u, []).append(v)
    out = []
    for _b, _u, v in tree.edges:
        stack, seen = [v], set()
        while stack:
            x = stack.pop()
            seen.add(x)
            stack.extend(children.get(x, []))
        out.append(seen)
    return out
