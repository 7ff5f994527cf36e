"""Geometry of the layout stage: rigid hinge motions, distance fields, exact checks.

Transforms are 3x3 homogeneous matrices ``[[R, t], [0, 0, 1]]`` with ``R`` a
rotation (determinant +1). All functions here work in mesh units unless a
name says ``_mm``. See :mod:`embroform.layout` for the stage itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely

from ..errors import LayoutError
from ..flatten import FlatPatches
from ..graph import PatchGraph

SDF_CELLS = 56
"""Distance-field nodes across the longest side of a patch (annealing accuracy)."""


def rotation(angle: float) -> np.ndarray:
    """The (2, 2) float64 rotation matrix of ``angle`` radians (counter-clockwise)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s], [s, c]])


def rigid(angle: float, tx: float = 0.0, ty: float = 0.0) -> np.ndarray:
    """The (3, 3) float64 homogeneous rigid motion: rotate by ``angle``, then translate."""
    m = np.eye(3)
    m[:2, :2] = rotation(angle)
    m[:2, 2] = (tx, ty)
    return m


def invert_rigid(m: np.ndarray) -> np.ndarray:
    """Inverse of (..., 3, 3) rigid motions (``R^T``, ``-R^T t``)."""
    out = np.zeros_like(m)
    rt = np.swapaxes(m[..., :2, :2], -1, -2)
    out[..., :2, :2] = rt
    out[..., :2, 2] = -np.einsum("...ij,...j->...i", rt, m[..., :2, 2])
    out[..., 2, 2] = 1.0
    return out


def apply(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply a (3, 3) motion to (p, 2) points; returns (p, 2) float64."""
    return pts @ m[:2, :2].T + m[:2, 2]


def segment_motions(src_a: np.ndarray, src_b: np.ndarray, dst_a: np.ndarray, dst_b: np.ndarray) -> np.ndarray:
    """Rigid motions laying segments ``src_a -> src_b`` onto ``dst_a -> dst_b``.

    The rotation aligns the directions and the translation the midpoints, so a
    small length mismatch (flattening distortion) is split evenly between the
    two ends. Never a reflection.

    Parameters
    ----------
    src_a, src_b, dst_a, dst_b : (k, 2) float64

    Returns
    -------
    (k, 3, 3) float64
    """
    ds = src_b - src_a
    dd = dst_b - dst_a
    ang = np.arctan2(dd[:, 1], dd[:, 0]) - np.arctan2(ds[:, 1], ds[:, 0])
    c, s = np.cos(ang), np.sin(ang)
    m = np.zeros((len(ang), 3, 3))
    m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1] = c, -s, s, c
    mid_s = 0.5 * (src_a + src_b)
    mid_d = 0.5 * (dst_a + dst_b)
    m[:, :2, 2] = mid_d - np.einsum("kij,kj->ki", m[:, :2, :2], mid_s)
    m[:, 2, 2] = 1.0
    return m


def polygon_area(poly: np.ndarray) -> float:
    """Signed area of a (p, 2) polygon (positive when counter-clockwise)."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


# ------------------------------------------------------------------ hinges


@dataclass(frozen=True)
class Hinge:
    """Every way one boundary's two patches can touch (one per chain edge).

    Attributes
    ----------
    boundary : int
        Boundary index in the patch graph.
    a, b : int
        The two patches (``a < b``, as in ``Boundary.patches``).
    motions : (K, 3, 3) float64
        ``motions[k]`` takes patch ``b``'s ``uv`` into patch ``a``'s frame so
        that the two copies of chain edge ``k`` coincide.
    span : (K, 2) int64
        First and last chain edge (inclusive) whose copies coincide for
        touching edge ``k`` (the glued run; ``[k, k]`` on curved boundaries).
    ends : (K, 2) int64
        Global vertex ids at the two ends of the glued run.
    overlap : (K,) bool
        Whether the two patches alone overlap when touching at edge ``k``.
    closed : bool
        The boundary is a closed loop (its chain repeats its first vertex).
    chain : (K + 1,) int64
        Global vertex ids of the boundary's chain.
    local_a, local_b : (K + 1,) int64
        Local vertex indices of the chain in patches ``a`` and ``b``.
    """

    boundary: int
    a: int
    b: int
    motions: np.ndarray
    span: np.ndarray
    ends: np.ndarray
    overlap: np.ndarray
    closed: bool
    chain: np.ndarray
    local_a: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    local_b: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def allowed(self) -> np.ndarray:
        """Chain edge indices at which the two patches do not overlap, (j,) int64."""
        return np.flatnonzero(~self.overlap)


def local_index(flat: FlatPatches, n_vertices: int) -> np.ndarray:
    """Global -> local vertex id per patch, (n_patches, n_vertices) int64, -1 if absent."""
    out = np.full((len(flat.patches), n_vertices), -1, dtype=np.int64)
    for i, p in enumerate(flat.patches):
        out[i, p.vertices] = np.arange(len(p.vertices))
    return out


def loop_position(flat: FlatPatches) -> list[np.ndarray]:
    """Per patch, the position of each local vertex in its boundary loop (-1 inside)."""
    out = []
    for p in flat.patches:
        pos = np.full(len(p.vertices), -1, dtype=np.int64)
        pos[p.boundary] = np.arange(len(p.boundary))
        out.append(pos)
    return out


def build_hinges(
    flat: FlatPatches, graph: PatchGraph, n_vertices: int, glue_tol: float, area_tol: float, band: float = 0.0
) -> list[Hinge]:
    """All hinge motions, glued runs and pairwise overlaps of every boundary.

    Parameters
    ----------
    glue_tol : float
        Two copies of a chain vertex closer than this (mesh units) coincide.
    area_tol : float
        Pairwise overlap areas (mesh units squared) up to this count as none.
    band : float
        Seam band (mesh units): chain vertices whose two copies are within
        ``max(glue_tol, band)`` extend the glued run, and overlap within
        ``band`` of the glued run's two copies is not overlap (the cut closes
        it; see :func:`seam_overlap_area`).

    Raises
    ------
    LayoutError
        If a boundary's chain is not on the boundary loops of its two patches
        (the flatten and graph results do not belong together).
    """
    loc = local_index(flat, n_vertices)
    pos = loop_position(flat)
    polys = [shapely.Polygon(p.uv[p.boundary]) for p in flat.patches]
    hinges = []
    for bd in graph.boundaries:
        a, b = bd.patches
        chain = np.asarray(bd.vertices, dtype=np.int64)
        la, lb = loc[a, chain], loc[b, chain]
        if (la < 0).any() or (lb < 0).any() or (pos[a][la] < 0).any() or (pos[b][lb] < 0).any():
            raise LayoutError(
                f"Boundary {bd.index} between patches {a} and {b} is not on both patches' boundary loops.",
                "The flattened patches and the patch graph must come from the same segmentation; run flatten and graph again.",
            )
        ua, ub = flat.patches[a].uv[la], flat.patches[b].uv[lb]
        m = segment_motions(ub[:-1], ub[1:], ua[:-1], ua[1:])
        moved = np.einsum("kij,pj->kpi", m[:, :2, :2], ub) + m[:, None, :2, 2]
        close = np.linalg.norm(moved - ua[None], axis=2) <= max(glue_tol, band)  # (K, K+1)
        closed = bool(chain[0] == chain[-1])
        span = glued_spans(close, closed)
        ends = np.stack([chain[span[:, 0]], chain[span[:, 1] + 1]], axis=1)
        pb = flat.patches[b]
        coords = np.einsum("kij,pj->kpi", m[:, :2, :2], pb.uv[pb.boundary]) + m[:, None, :2, 2]
        inter = shapely.intersection(polys[a], shapely.polygons(coords))
        areas = shapely.area(inter)
        if band > 0:
            for k in np.flatnonzero(areas > area_tol):
                lo, hi = span[k]
                areas[k] = seam_overlap_area(inter[k], ua[lo : hi + 2], moved[k, lo : hi + 2], band)
        overlap = areas > area_tol
        hinges.append(Hinge(bd.index, a, b, m, span, ends, overlap, closed, chain, la, lb))
    return hinges


def glued_spans(close: np.ndarray, closed: bool) -> np.ndarray:
    """Glued run around each chain edge from which chain vertices coincide.

    Parameters
    ----------
    close : (K, K + 1) bool
        ``close[k, j]``: with the hinge at edge ``k``, the two copies of chain
        vertex ``j`` coincide (lie within the glue tolerance or seam band).
    closed : bool
        The chain is a closed loop; its run then leaves at least one edge
        unglued, so the merged contour keeps an entry and an exit.

    Returns
    -------
    (K, 2) int64
        First and last chain edge (inclusive) of each run.
    """
    k_edges = close.shape[0]
    longest = k_edges - 1 if closed else k_edges
    span = np.empty((k_edges, 2), dtype=np.int64)
    for k in range(k_edges):
        lo = hi = k
        while lo > 0 and close[k, lo - 1] and hi - lo + 1 < longest:
            lo -= 1
        while hi < k_edges - 1 and close[k, hi + 2] and hi - lo + 1 < longest:
            hi += 1
        span[k] = (lo, hi)
    return span


def seam_overlap_area(inter: shapely.Geometry, copy_a: np.ndarray, copy_b: np.ndarray, band: float) -> float:
    """Area of an overlap of two glued patches outside the seam band.

    Where the two flattened copies of a glued seam cross each other within
    ``band``, the laser cuts along the union and the seam is simply closed
    there: that part of the overlap is not a collision.

    Parameters
    ----------
    inter : shapely geometry
        The intersection of the two placed patches.
    copy_a, copy_b : (p, 2) float64
        The two placed copies of the glued run's chain vertices.
    band : float
        Band half-width around each copy (same units).
    """
    seam = shapely.union(
        shapely.buffer(shapely.linestrings(copy_a), band), shapely.buffer(shapely.linestrings(copy_b), band)
    )
    return float(shapely.area(shapely.difference(inter, seam)))


# -------------------------------------------------------------- distance fields


@dataclass(frozen=True)
class DistanceFields:
    """Signed distance fields of all patches on regular grids, in local frames.

    ``values[offset[i] + iy * nx[i] + ix]`` is the signed distance (negative
    inside) from grid node ``origin[i] + cell[i] * (ix, iy)`` to patch ``i``'s
    boundary polygon.

    Attributes
    ----------
    values : (N,) float64
    offset, nx, ny : (n,) int64
    origin : (n, 2) float64
    inv_cell : (n,) float64
        1 / node spacing.
    cell : (n,) float64
    """

    values: np.ndarray
    offset: np.ndarray
    nx: np.ndarray
    ny: np.ndarray
    origin: np.ndarray
    inv_cell: np.ndarray
    cell: np.ndarray

    def at(self, patch: np.ndarray, xy: np.ndarray, outside: float) -> np.ndarray:
        """Bilinear field values of patches ``patch`` (m,) int at local points ``xy`` (m, 2).

        Points outside a field's grid (farther than its padding) get ``outside``.
        """
        fx = (xy[:, 0] - self.origin[patch, 0]) * self.inv_cell[patch]
        fy = (xy[:, 1] - self.origin[patch, 1]) * self.inv_cell[patch]
        gx, gy = np.floor(fx), np.floor(fy)
        wx, wy = fx - gx, fy - gy
        nx = self.nx[patch]
        ok = (gx >= 0) & (gx < nx - 1) & (gy >= 0) & (gy < self.ny[patch] - 1)
        c = np.where(ok, self.offset[patch] + gy * nx + gx, 0).astype(np.int64)
        row = np.where(ok, nx, 0)
        v = self.values
        d = (1 - wy) * ((1 - wx) * v[c] + wx * v[c + 1]) + wy * ((1 - wx) * v[c + row] + wx * v[c + row + 1])
        return np.where(ok, d, outside)


def distance_fields(flat: FlatPatches, pad: float, cells: int = SDF_CELLS) -> DistanceFields:
    """Sample each patch's signed distance on a grid covering it plus ``pad``."""
    vals, offs, nxs, nys, origins, cellsz = [], [], [], [], [], []
    total = 0
    for p in flat.patches:
        poly_xy = p.uv[p.boundary]
        lo, hi = poly_xy.min(axis=0), poly_xy.max(axis=0)
        cell = float(max(hi - lo)) / cells
        origin = lo - pad
        n = np.ceil((hi + pad - origin) / cell).astype(int) + 1
        gx = origin[0] + cell * np.arange(n[0])
        gy = origin[1] + cell * np.arange(n[1])
        xx, yy = np.meshgrid(gx, gy)
        poly = shapely.Polygon(poly_xy)
        d = shapely.distance(poly.exterior, shapely.points(xx.ravel(), yy.ravel()))
        inside = shapely.contains_xy(poly, xx.ravel(), yy.ravel())
        vals.append(np.where(inside, -d, d))
        offs.append(total)
        total += int(n[0] * n[1])
        nxs.append(int(n[0]))
        nys.append(int(n[1]))
        origins.append(origin)
        cellsz.append(cell)
    cell_a = np.asarray(cellsz)
    return DistanceFields(
        np.concatenate(vals), np.asarray(offs, np.int64), np.asarray(nxs, np.int64), np.asarray(nys, np.int64),
        np.asarray(origins), 1.0 / cell_a, cell_a,
    )


def boundary_samples(poly: np.ndarray, spacing: float) -> np.ndarray:
    """Points along a closed (p, 2) polygon: its vertices plus points so that no gap exceeds ``spacing``."""
    nxt = np.roll(poly, -1, axis=0)
    seg = np.linalg.norm(nxt - poly, axis=1)
    n_sub = np.maximum(1, np.ceil(seg / spacing).astype(int))
    rep = np.repeat(np.arange(len(poly)), n_sub)
    frac = np.concatenate([np.arange(k) / k for k in n_sub])
    return poly[rep] + frac[:, None] * (nxt[rep] - poly[rep])


def convex_hull(pts: np.ndarray) -> np.ndarray:
    """Convex hull vertices of (p, 2) points, (h, 2) float64."""
    hull = shapely.convex_hull(shapely.multipoints(pts))
    if isinstance(hull, shapely.Polygon):
        return np.asarray(hull.exterior.coords)[:-1]
    return np.asarray(shapely.get_coordinates(hull))


# ------------------------------------------------------------------ exact checks


def pair_overlaps(polys: list[np.ndarray]) -> dict[tuple[int, int], float]:
    """Exact pairwise overlap areas of polygons (only pairs whose interiors meet).

    Parameters
    ----------
    polys : list of (p, 2) float64

    Returns
    -------
    dict
        ``(i, j) -> area`` for ``i < j`` with a positive intersection area.
    """
    geoms = _geoms(polys)
    tree = shapely.STRtree(geoms)
    left, right = tree.query(geoms, predicate="intersects")
    keep = left < right
    left, right = left[keep], right[keep]
    areas = shapely.area(shapely.intersection(geoms[left], geoms[right]))
    return {(int(i), int(j)): float(a) for i, j, a in zip(left, right, areas, strict=True) if a > 0}


def pair_distances(polys: list[np.ndarray], pairs: list[tuple[int, int]]) -> np.ndarray:
    """Exact distances between the given polygon pairs, (len(pairs),) float64."""
    if not pairs:
        return np.zeros(0)
    geoms = _geoms(polys)
    idx = np.asarray(pairs)
    return shapely.distance(geoms[idx[:, 0]], geoms[idx[:, 1]])


def _geoms(polys: list[np.ndarray]) -> np.ndarray:
    out = np.empty(len(polys), dtype=object)
    out[:] = [shapely.Polygon(np.asarray(p)) for p in polys]
    return out
