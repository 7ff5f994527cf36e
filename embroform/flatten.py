"""Flattening each patch to the plane (paper section 4.1): LSCM, then ARAP.

Each patch (a topological disk) is laid flat near-isometrically: LSCM gives a
start that is exact for developable patches, then flip-free ARAP
(:mod:`embroform.segment.arap`) removes the remaining conformal scale
distortion, and a few local/global iterations on the edge lengths themselves
lower the edge-length error that ARAP's Jacobian energy only approximates. The result is at true scale (ARAP fits rotations, not
similarities, and a final least-squares scale matches the edge lengths), face
side up (the outside of the mesh seen from outside: counter-clockwise
triangles; a mirrored start is reflected before ARAP), with no flipped
triangle. Whether the boundary crosses itself is measured and reported per
patch; the built-in segmentation splits such patches before they get here.

Error figures: the relative edge-length error of an edge is
``|2D length / 3D length - 1|``. A patch's area-weighted RMS is
``sqrt(sum_t A_t mean_k e_tk^2 / sum_t A_t)`` over its triangles ``t`` and
their three edges ``k``, with ``A_t`` the 3D area; the total RMS pools all
patches the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import FlattenError
from .params import FlattenParams
from .progress import NEVER, CancelToken, Progress, no_progress
from .segment.arap import edge_errors, flatten_disk, signed_areas
from .segment.topology import ChartShape, Topology, build_topology, chart_shape, local_mesh


@dataclass(frozen=True)
class FlatPatch:
    """One patch flattened to 2D at true scale, face side up, never mirrored.

    Attributes
    ----------
    index : int
        Patch index (the label in the segmentation).
    faces : (k,) int64
        Global mesh face ids of the patch.
    vertices : (p,) int64
        Global mesh vertex id of each local vertex (local -> global).
    triangles : (k, 3) int64
        Local vertex indices of each face, counter-clockwise in ``uv``
        (the face side of the fabric up; same order as ``faces``).
    uv : (p, 2) float64
        2D coordinates in mesh units (true scale: lengths match the 3D mesh).
    boundary : (b,) int64
        Local vertex indices of the boundary loop, counter-clockwise, not
        repeating the first vertex.
    rms_edge_error : float
        Area-weighted RMS of relative edge-length error (fraction).
    max_edge_error : float
        Largest relative edge-length error (fraction).
    area_ratio : float
        Total 2D area / total 3D area.
    flipped : int
        Count of triangles with non-positive signed area in 2D (must be 0).
    """

    index: int
    faces: np.ndarray
    vertices: np.ndarray
    triangles: np.ndarray
    uv: np.ndarray
    boundary: np.ndarray
    rms_edge_error: float
    max_edge_error: float
    area_ratio: float
    flipped: int
    boundary_simple: bool = True
    area: float = 0.0


@dataclass(frozen=True)
class FlatPatches:
    """All flattened patches, in patch-index order.

    Attributes
    ----------
    patches : tuple of FlatPatch
    rms_edge_error : float
        Area-weighted RMS edge-length error over all patches (fraction).
    max_edge_error : float
    flipped : int
        Total flipped triangles (must be 0).
    self_crossing : int
        Patches whose 2D boundary crosses itself (0 for built-in segmentations).
    """

    patches: tuple[FlatPatch, ...]
    rms_edge_error: float
    max_edge_error: float
    flipped: int
    self_crossing: int = 0


def boundary_is_simple(uv: np.ndarray, loop: np.ndarray) -> bool:
    """Whether a closed 2D polygon neither crosses nor touches itself.

    Parameters
    ----------
    uv : (p, 2) float64
    loop : (b,) int64
        Vertex indices of the closed loop (first not repeated).

    Returns
    -------
    bool
    """
    from shapely.geometry import LinearRing

    if len(loop) < 3:
        return False
    return bool(LinearRing(uv[loop]).is_simple)


def best_scale(points: np.ndarray, uv: np.ndarray, tris: np.ndarray, areas: np.ndarray) -> float:
    """Uniform scale of ``uv`` minimising the area-weighted squared edge error.

    Parameters
    ----------
    points : (p, 3) float64
    uv : (p, 2) float64
    tris : (k, 3) int64
    areas : (k,) float64

    Returns
    -------
    float
    """
    nxt = tris[:, [1, 2, 0]]
    ratio = np.linalg.norm(uv[nxt] - uv[tris], axis=2) / np.maximum(np.linalg.norm(points[nxt] - points[tris], axis=2), 1e-300)
    w = np.repeat(areas[:, None], 3, axis=1)
    den = float(np.sum(w * ratio**2))
    return float(np.sum(w * ratio)) / den if den > 0 else 1.0


def flatten_faces(
    topo: Topology, fids: np.ndarray, index: int, iterations: int, polish: int = 0, fallbacks: bool = True, shape: ChartShape | None = None
) -> FlatPatch:
    """Flatten the patch made of faces ``fids`` (a topological disk).

    Parameters
    ----------
    topo : Topology
    fids : (k,) int64
        Global face ids, in the order kept by ``FlatPatch.faces``.
    index : int
        Patch index to record.
    iterations : int
        ARAP iterations.
    polish : int
        Edge-length polishing iterations after ARAP.
    fallbacks : bool
        If the boundary crosses itself, retry with fewer iterations (down to
        LSCM alone) and keep the first map whose boundary is simple.
    shape : ChartShape, optional
        :func:`~embroform.segment.topology.chart_shape` of the patch, where
        the caller has it already.

    Returns
    -------
    FlatPatch

    Raises
    ------
    FlattenError
        If the faces are not one topological disk.
    """
    if shape is None:
        mask = np.zeros(topo.n_faces, dtype=bool)
        mask[fids] = True
        shape = chart_shape(topo, mask)
    if not shape.is_disk:
        raise FlattenError(
            f"Patch {index} {shape.defect()}, so it cannot be flattened.",
            "Use the built-in segmentation or fix the labels so that every patch is one disk.",
        )
    verts, tris = local_mesh(topo, fids)
    points = topo.vertices[verts]
    loop = np.searchsorted(verts, shape.loops[0])
    areas = topo.areas[fids]
    # Fewer iterations can keep a concave notch from being pulled across
    # itself; the segmentation checks its charts with SegmentParams' counts,
    # which are among these fall-backs. Of the maps with a simple boundary
    # the one with the least error is kept.
    tries = [(iterations, polish), (iterations, 0), (10, 5), (10, 0), (0, 0)] if fallbacks else [(iterations, polish)]
    best = None  # (RMS, map, its edge_figures, whether its boundary is simple)
    for it, po in dict.fromkeys(tries):
        cand = flatten_disk(points, tris, loop, it, po)
        cand = cand * best_scale(points, cand, tris, areas)
        simple = boundary_is_simple(cand, loop)
        if best is None:
            best = (np.inf, cand, None, simple)  # kept only if no map has a simple boundary
        if simple:
            figures = edge_figures(points, cand, tris, areas)
            if figures[0] < best[0]:
                best = (figures[0], cand, figures, simple)
            if it == iterations and po == polish:
                break  # the requested map is fine
    _, uv, figures, simple = best
    sa = signed_areas(uv, tris)
    if _polygon_area(uv[loop]) < 0:
        loop = loop[::-1]
        simple = boundary_is_simple(uv, loop)
    rms, max_err, area_ratio = edge_figures(points, uv, tris, areas) if figures is None else figures
    return FlatPatch(
        index=index,
        faces=np.asarray(fids, dtype=np.int64),
        vertices=verts,
        triangles=tris,
        uv=uv,
        boundary=np.asarray(loop, dtype=np.int64),
        rms_edge_error=rms,
        max_edge_error=max_err,
        area_ratio=area_ratio,
        flipped=int(np.count_nonzero(sa <= 0)),
        boundary_simple=simple,
        area=float(areas.sum()),
    )


def edge_figures(points: np.ndarray, uv: np.ndarray, tris: np.ndarray, areas: np.ndarray) -> tuple[float, float, float]:
    """A flattened patch's figures: area-weighted RMS and largest relative edge error, and flat / 3D area.

    Parameters
    ----------
    points : (n, 3) float64
    uv : (n, 2) float64
    tris : (k, 3) int64
    areas : (k,) float64
        3D triangle areas.
    """
    err = edge_errors(points, uv, tris)
    total = float(areas.sum())
    if total <= 0:
        return 0.0, float(err.max()) if err.size else 0.0, 1.0
    rms = float(np.sqrt(np.sum(areas * np.mean(err**2, axis=1)) / total))
    return rms, float(err.max()) if err.size else 0.0, float(signed_areas(uv, tris).sum() / total)


def _polygon_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def pooled_rms(patches: tuple[FlatPatch, ...] | list[FlatPatch]) -> float:
    """Area-weighted RMS edge error pooled over patches (fraction)."""
    total = sum(p.area for p in patches)
    if total <= 0:
        return 0.0
    return float(np.sqrt(sum(p.area * p.rms_edge_error**2 for p in patches) / total))


def flatten(mesh, seg, params: FlattenParams, progress: Progress = no_progress, cancel: CancelToken = NEVER) -> FlatPatches:
    """Flatten every patch of a segmentation.

    Parameters
    ----------
    mesh : Mesh
        The welded closed mesh.
    seg : Segmentation
        Face labels; every patch must be a topological disk.
    params : FlattenParams
    progress : Progress
        Called as ``progress("flatten", fraction, message)``.
    cancel : CancelToken
        Polled between patches.

    Returns
    -------
    FlatPatches

    Raises
    ------
    FlattenError
        If a patch is not a topological disk.
    """
    topo = build_topology(mesh.vertices, mesh.faces)
    labels = np.asarray(seg.labels, dtype=np.int64)
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(seg.n_patches + 1))
    patches = []
    for i in range(seg.n_patches):
        cancel.check()
        progress("flatten", i / max(seg.n_patches, 1), f"patch {i + 1} of {seg.n_patches}")
        fids = order[starts[i] : starts[i + 1]]
        if len(fids) == 0:
            raise FlattenError(f"Patch {i} has no faces.", "Number the patches 0 .. n-1 without gaps.")
        patches.append(flatten_faces(topo, fids, i, params.arap_iterations, params.polish_iterations))
    progress("flatten", 1.0, "done")
    return FlatPatches(
        patches=tuple(patches),
        rms_edge_error=pooled_rms(patches),
        max_edge_error=max((p.max_edge_error for p in patches), default=0.0),
        flipped=sum(p.flipped for p in patches),
        self_crossing=sum(not p.boundary_simple for p in patches),
    )


@dataclass(frozen=True)
class OutlineFigures:
    """How smooth one flattened patch outline is, at a given scale.

    Attributes
    ----------
    patch : int
        Patch index.
    turning_mean : float
        Mean absolute turning of the outline per unit length (radians per
        millimetre when measured in millimetres) within a window centred on
        each point of the outline, averaged over the outline's length. A
        convex outline of length ``L`` gives at least ``2 pi / L``; jags,
        slits and arms add to it.
    spikes : int
        Sharp points of the outline (within the window the outline turns by
        more than ``180° - spike angle``, either way: a spike or arm tip
        outwards, a slit or notch inwards) that are not 3D corners.
    corners : int
        Sharp points of the outline at a 3D corner of the mesh
        (:func:`embroform.segment.topology.corner_vertices`).
    """

    patch: int
    turning_mean: float
    spikes: int
    corners: int


def windowed_turning(xy: np.ndarray, window: float, at: np.ndarray | None = None) -> np.ndarray:
    """Signed turning of a closed polygon within a window of arc length.

    Parameters
    ----------
    xy : (n, 2) float64
        Polygon vertices (first not repeated); counter-clockwise turns count positive.
    window : float
        Window length (same units as ``xy``); at most the polygon's length is used.
    at : (k,) float64, optional
        Arc-length positions of the window centres, from vertex 0; default
        the vertices.

    Returns
    -------
    (k,) float64
        Sum of the turning angles (radians) at the vertices inside each window
        ``(s - w / 2, s + w / 2]``.
    """
    d = np.roll(xy, -1, axis=0) - xy
    seg = np.linalg.norm(d, axis=1)
    ang = np.arctan2(d[:, 1], d[:, 0])
    turn = (ang - np.roll(ang, 1) + np.pi) % (2 * np.pi) - np.pi  # at vertex j, from edge j-1 to edge j
    turn[seg == 0] = 0.0  # a repeated point turns nowhere (its next edge carries the turn)
    return window_sums(turn, seg, window, at)


def window_sums(values: np.ndarray, seg: np.ndarray, window: float, at: np.ndarray | None = None) -> np.ndarray:
    """Sums of values at the vertices of a closed polyline within a window of arc length.

    Parameters
    ----------
    values : (n,) float64
        One value per vertex.
    seg : (n,) float64
        Length of the edge from vertex j to vertex j + 1 (the last closes the loop).
    window : float
        Window length; at most the loop's length is used.
    at : (k,) float64, optional
        Arc-length positions of the window centres, from vertex 0; default
        the vertices.

    Returns
    -------
    (k,) float64
        Sum of the values at the vertices in each window ``(s - w / 2, s + w / 2]``.
    """
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    length = float(seg.sum())
    if at is None:
        at = s
    half = max(0.5 * min(window, length), 1e-9 * length)  # a zero window holds its own vertex
    s3 = np.concatenate([s - length, s, s + length])
    c3 = np.concatenate([[0.0], np.cumsum(np.tile(values, 3))])

    def cumulative(x: np.ndarray) -> np.ndarray:
        return c3[np.searchsorted(s3, x, side="right")]

    return cumulative(at + half) - cumulative(at - half)


def outline_figures(patch: FlatPatch, corners: np.ndarray, mm_per_unit: float, window_mm: float, spike_angle_deg: float) -> OutlineFigures:
    """Turning and sharp points of one patch's flattened outline.

    Parameters
    ----------
    patch : FlatPatch
    corners : (n,) bool
        Mesh vertices that are 3D corners.
    mm_per_unit : float
        Scale of the layout (the outline is measured in millimetres).
    window_mm : float
        Window of the turning, millimetres.
    spike_angle_deg : float
        A point is sharp where the outline's angle, over the window, is below this.

    Returns
    -------
    OutlineFigures
    """
    xy = patch.uv[patch.boundary] * mm_per_unit
    length = float(np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1).sum())
    w = min(window_mm, length)
    samples = max(len(xy), int(np.ceil(8.0 * length / max(w, 1e-12))))
    mean = float(np.mean(np.abs(windowed_turning(xy, w, (np.arange(samples) + 0.5) * length / samples)))) / max(w, 1e-12)
    at_vertex = windowed_turning(xy, w)
    sharp = np.where(np.abs(at_vertex) > np.radians(180.0 - spike_angle_deg), np.sign(at_vertex), 0.0)
    spikes = n_corners = 0
    for tip in run_tips(sharp, np.abs(at_vertex)):
        if corners[patch.vertices[patch.boundary[tip]]]:
            n_corners += 1
        else:
            spikes += 1
    return OutlineFigures(patch.index, mean, spikes, n_corners)


def run_tips(sign: np.ndarray, strength: np.ndarray) -> list[int]:
    """Strongest index of every maximal cyclic run of equal non-zero ``sign``.

    Parameters
    ----------
    sign : (n,) float64
        -1, 0 or 1 per vertex of a closed loop.
    strength : (n,) float64

    Returns
    -------
    list of int
    """
    if not sign.any():
        return []
    if np.all(sign == sign[0]):
        return [int(np.argmax(strength))]
    start = int(np.flatnonzero(sign != sign[0])[0])  # begin where a run starts, so none wraps around
    idx = np.roll(np.arange(len(sign)), -start)
    rolled = sign[idx]
    tips: list[int] = []
    for part in np.split(np.arange(len(sign)), np.flatnonzero(np.diff(rolled)) + 1):
        if rolled[part[0]] != 0:
            tips.append(int(idx[part[np.argmax(strength[idx[part]])]]))
    return tips


def outlines(mesh, flat: FlatPatches, mm_per_unit: float, params: FlattenParams, sharp_angle_deg: float) -> tuple[OutlineFigures, ...]:
    """:func:`outline_figures` of every patch, with the mesh's 3D corners.

    Parameters
    ----------
    mesh : Mesh
    flat : FlatPatches
    mm_per_unit : float
        The layout's scale.
    params : FlattenParams
        ``outline_window_mm`` and ``spike_angle_deg``.
    sharp_angle_deg : float
        Crease angle of the segmentation (creases meeting make a 3D corner).

    Returns
    -------
    tuple of OutlineFigures
        In patch order.
    """
    from .segment.topology import corner_vertices

    corners = corner_vertices(build_topology(mesh.vertices, mesh.faces), sharp_angle_deg)
    return tuple(outline_figures(p, corners, mm_per_unit, params.outline_window_mm, params.spike_angle_deg) for p in flat.patches)


def outline_totals(figures: tuple[OutlineFigures, ...] | list[OutlineFigures], flat: FlatPatches) -> tuple[float, int, int]:
    """Length-weighted mean turning, and total spikes and corners, over all outlines.

    Returns
    -------
    turning_mean : float
        Mean of the patches' ``turning_mean`` weighted by outline length (the
        mean over all outlines' length together).
    spikes : int
    corners : int
    """
    lengths = [float(np.linalg.norm(np.roll(q, -1, axis=0) - q, axis=1).sum()) for q in (p.uv[p.boundary] for p in flat.patches)]
    total = sum(lengths)
    mean = sum(f.turning_mean * w for f, w in zip(figures, lengths, strict=True)) / total if total > 0 else 0.0
    return float(mean), sum(f.spikes for f in figures), sum(f.corners for f in figures)
