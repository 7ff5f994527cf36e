"""Merge point sets on the layout's contour (paper sections 3.3 and 4.2).

A *merge set* is a group of contour points that are one point of the 3D
surface and must be pulled together: two copies of a point of an open seam,
or three (or more) copies of a 3D corner where several patches meet.

Matching is explicit and exact. Every contour edge of the layout is one mesh
edge of one boundary chain (``Layout.contour_vertex`` gives its two global
vertex ids, ``PatchGraph.boundaries`` the chain), so a point on it has a
*seam parameter* ``s`` on that chain (``j + t`` on chain edge ``j``). The
other patch's copy of the same edge is elsewhere on the contour, and the
point with the same ``s`` on it is the matching point. A 3D corner's copies
are the contour points whose global vertex is the corner.

Selection, in order (all thresholds in :class:`embroform.params.PointsParams`):

1. **Curvature.** Each contour edge ``k`` gets the turning angle of the
   window of ``window_mesh_units`` edges centred on it (the sum of the signed
   turns between consecutive edges of the window, absolute value). The edges
   with the largest ``top_fraction`` of angles are candidates; the candidate
   point is the edge's midpoint, its set the midpoint plus its matching point.
2. **Corners.** Every 3D corner with at least two distinct contour copies is
   a set. Copies closer than ``min_spacing_mm`` (at most the tunnel-derived
   7 mm) count once: they coincide
   (glued by the layout) or nearly meet beside a touching edge, and two
   tunnels there would crowd each other's skirt boxes.
3. **Too close.** A set whose points lie closer than ``min_gap_mm`` to each
   other, or whose tunnels would overlap each other, is dropped (its
   boundaries already nearly meet), unless it has three or more distinct
   points.
4. **Crowding.** Greedily by decreasing turning angle (corners first), a set
   is kept only if each of its points is at least ``min_spacing_mm`` from
   every point already kept; corner sets with three or more points are
   always kept.
5. **Spacing.** Along each copy of each boundary, between neighbouring
   anchors (kept points, boundary ends, the ends of a glued span), gaps
   longer than ``max_spacing_mm`` receive evenly spaced new sets (even in 3D
   arc length), as few as close every gap, unless that would put points
   closer than ``min_spacing_mm``; gaps that stay too long are counted.
6. **Seats.** Every point's tunnel is seated (``embroform.lacing.seating``).
   A seam set with a tunnel that no seat gives room for its tie-in (a spike,
   a thin arm), or whose pass ends no seat puts in the opening (the closed
   end of a slit, the tip of a spike), is dropped where its neighbours keep
   the seam laced within ``max_spacing_mm``, or else moved along its seam to
   the nearest parameter where its tunnels hold and their pass ends lie off
   the sheet; a corner set loses such a copy if two stay, or goes as a whole
   where every copy is laced on both sides within ``max_spacing_mm``; then
   all are seated again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..draw import TUNNEL, Canvas, colour
from ..errors import StageError
from ..geometry2d import outward
from ..params import Params
from ..progress import NEVER, CancelToken, Progress, no_progress
from ..results import freeze
from .seating import Cut, ends_on_sheet, holds_tie_in, pass_end_room, seat_tunnels

KIND_CURVATURE = 0
KIND_CORNER = 1
KIND_SPACING = 2
KIND_NAMES = ("curvature", "corner", "spacing")

MOVE_STEP = 0.25
"""Step (chain edges) of the search along a seam for a parameter where a set's tunnels hold."""
NEIGHBOUR_REACH_MM = 20.0
"""Merge points this close along the contour are seated with a moved set's copies to see whether they hold."""
MOVE_ROUNDS = 3
"""Rounds of seating, then dropping or moving the sets that do not hold, before the seats stand."""


class PointsError(StageError):
    """The contour cannot be matched to the patch graph."""

    stage = "points"


@dataclass(frozen=True)
class MergeSets:
    """The merge point sets on the contour.

    Points are numbered in contour order (counter-clockwise from contour point
    0); sets are numbered by their first point.

    Attributes
    ----------
    point_xy : (p, 2) float64
        Point positions, mm, hoop frame (on the contour).
    point_set : (p,) int64
        Merge set of each point.
    point_edge : (p,) int64
        Contour edge the point lies on (from contour point ``e`` to ``e + 1``).
    point_t : (p,) float64
        Position on that edge, in [0, 1).
    point_arc : (p,) float64
        Arc length along the contour from contour point 0, mm.
    point_patch : (p,) int64
        Patch whose copy the point is.
    point_boundary : (p,) int64
        Boundary the point lies on (-1 for a corner copy, which ends two).
    point_param : (p,) float64
        Seam parameter on that boundary's chain (``j + t``; nan for corners).
    point_tangent : (p, 2) float64
        Unit vector along the contour (counter-clockwise direction).
    point_normal : (p, 2) float64
        Unit vector across the contour, pointing out of the patch.
    point_chain_dir : (p,) int64
        +1 if the contour runs along the boundary chain (increasing ``s``)
        at the point, -1 if against it, 0 for corners.
    set_kind : (s,) int64
        0 curvature, 1 corner, 2 spacing (``KIND_NAMES``).
    set_boundary : (s,) int64
        Boundary of a seam set, -1 for a corner set.
    set_param : (s,) float64
        Seam parameter of a seam set (nan for corners).
    set_vertex : (s,) int64
        Global vertex of a corner set, -1 otherwise.
    set_score : (s,) float64
        Turning angle (radians) that selected the set; inf for corners, 0
        for spacing sets.
    near_boundary, near_param : (q,) int64, (q,) float64
        Candidates dropped because their copies already nearly meet; they
        close their seam there (used by ``seams_laced_fraction``).
    candidates : int
        Curvature candidates before filtering.
    dropped_close, dropped_crowded, added_spacing : int
    long_gaps : int
        Gaps along a boundary copy still longer than ``max_spacing_mm``.
    max_gap_mm : float
        Longest gap between neighbouring anchors on any boundary copy.
    min_spacing_mm, min_gap_mm : float
        The thresholds used.
    seat_xy, seat_tangent : (p, 2) float64 or None
        Where each point's tunnel is stitched and its direction along the
        boundary: on the contour, at most ``params.tunnel.seat_shift_mm``
        along it from the point and ``seat_turn_deg`` off its direction, moved
        only where a sharp corner leaves too little fabric under the tie-ins
        (see ``embroform.lacing.seating``). None means at the point itself; use
        :attr:`tunnel_xy`, :attr:`tunnel_tangent`, :attr:`tunnel_normal`.
    seat_room_mm : (p,) float64 or None
        The seat's room: the smallest depth of an inner tunnel stitch inside
        the cut or of an outer one outside it, capped at the full reach.
    dropped_shallow : int
        Seam sets dropped because a tunnel of theirs had no seat deep enough
        for its tie-in while their neighbours keep the seam laced.
    moved_shallow : int
        Seam sets moved along their seam for the same reason (counted once per move).
    dropped_ends_on_sheet, moved_ends_on_sheet : int
        Seam sets dropped or moved (as for a shallow tie-in) because a tunnel
        of theirs, its tie-in held, had no seat whose pass ends lie off the
        sheet (:func:`embroform.lacing.seating.ends_on_sheet`).
    corner_copies_dropped : int
        Copies left out of corner sets for either reason (each at the tip of
        an arm too thin for a tunnel, laced on both sides within the max spacing).
    corner_sets_dropped : int
        Corner sets dropped as a whole for either reason, where fewer than two
        copies would stay and every copy is laced on both sides within the max
        spacing (a two-copy corner at the closed end of a slit).
    """

    point_xy: np.ndarray
    point_set: np.ndarray
    point_edge: np.ndarray
    point_t: np.ndarray
    point_arc: np.ndarray
    point_patch: np.ndarray
    point_boundary: np.ndarray
    point_param: np.ndarray
    point_tangent: np.ndarray
    point_normal: np.ndarray
    point_chain_dir: np.ndarray
    set_kind: np.ndarray
    set_boundary: np.ndarray
    set_param: np.ndarray
    set_vertex: np.ndarray
    set_score: np.ndarray
    near_boundary: np.ndarray
    near_param: np.ndarray
    candidates: int
    dropped_close: int
    dropped_crowded: int
    added_spacing: int
    long_gaps: int
    max_gap_mm: float
    min_spacing_mm: float
    min_gap_mm: float
    point_xyz: np.ndarray
    chain_offset: np.ndarray
    chain_arclen_mm: np.ndarray
    chain_loop: np.ndarray
    glued_lo: np.ndarray
    glued_hi: np.ndarray
    end_set: np.ndarray
    seat_xy: np.ndarray | None = None
    seat_tangent: np.ndarray | None = None
    seat_room_mm: np.ndarray | None = None
    dropped_shallow: int = 0
    moved_shallow: int = 0
    dropped_ends_on_sheet: int = 0
    moved_ends_on_sheet: int = 0
    corner_copies_dropped: int = 0
    corner_sets_dropped: int = 0

    @property
    def tunnel_xy(self) -> np.ndarray:
        """(p, 2) float64: where each point's tunnel is centred, mm."""
        return self.point_xy if self.seat_xy is None else self.seat_xy

    @property
    def tunnel_tangent(self) -> np.ndarray:
        """(p, 2) float64: unit vector along each tunnel (counter-clockwise)."""
        return self.point_tangent if self.seat_tangent is None else self.seat_tangent

    @property
    def tunnel_normal(self) -> np.ndarray:
        """(p, 2) float64: unit vector across each tunnel, out of the patch."""
        t = self.tunnel_tangent
        return outward(t).reshape(-1, 2)

    @property
    def n_sets(self) -> int:
        return int(len(self.set_kind))

    @property
    def n_points(self) -> int:
        return int(len(self.point_set))

    def members(self, s: int) -> np.ndarray:
        """(m,) int64: the points of set ``s`` in contour order."""
        return np.flatnonzero(self.point_set == s)


# ------------------------------------------------------------------ contour


@dataclass(frozen=True)
class ContourMap:
    """The contour's edges matched to boundary chains (internal helper).

    Attributes
    ----------
    xy : (c, 2) float64
    patch, vertex : (c,) int64
    edge_boundary : (c,) int64
        Boundary of contour edge ``e`` (from point e to e + 1).
    edge_chain : (c,) int64
        Chain edge index j of contour edge e on that boundary.
    edge_dir : (c,) int64
        +1 if the contour edge runs from chain vertex j to j + 1.
    arc : (c + 1,) float64
        Arc length at each contour point (and the total at the end).
    lookup : dict (boundary, chain edge, patch) -> contour edge
    """

    xy: np.ndarray
    patch: np.ndarray
    vertex: np.ndarray
    edge_boundary: np.ndarray
    edge_chain: np.ndarray
    edge_dir: np.ndarray
    arc: np.ndarray
    lookup: dict

    @property
    def n(self) -> int:
        return int(len(self.xy))

    def at(self, e: int, t: float) -> np.ndarray:
        a, b = self.xy[e], self.xy[(e + 1) % self.n]
        return a + t * (b - a)

    def param(self, e: int, t: float) -> float:
        j = float(self.edge_chain[e])
        return j + t if self.edge_dir[e] > 0 else j + 1.0 - t

    def locate(self, b: int, s: float, patch: int) -> tuple[int, float] | None:
        """Contour edge and t of the copy on ``patch`` of seam point (b, s)."""
        j = int(math.floor(s))
        frac = s - j
        for jj, ff in ((j, frac), (j - 1, 1.0)) if frac < 1e-12 else ((j, frac),):
            e = self.lookup.get((b, jj, patch))
            if e is None:
                continue
            t = ff if self.edge_dir[e] > 0 else 1.0 - ff
            if t >= 1.0 - 1e-12:
                return ((e + 1) % self.n, 0.0)
            return (e, t)
        return None


def contour_map(layout, graph) -> ContourMap:
    """Match every contour edge of ``layout`` to its boundary chain edge.

    Raises
    ------
    PointsError
        If a contour edge is not an edge of any boundary of its patch.
    """
    xy = np.asarray(layout.contour_mm, dtype=np.float64)
    patch = np.asarray(layout.contour_patch, dtype=np.int64)
    vertex = np.asarray(layout.contour_vertex, dtype=np.int64)
    n = len(xy)
    if n < 3:
        raise PointsError("The layout's contour has fewer than three points.", "Run the layout stage again.")
    edge_of: dict[tuple[int, int], tuple[int, int]] = {}
    for b in graph.boundaries:
        ch = np.asarray(b.vertices, dtype=np.int64)
        for j in range(len(ch) - 1):
            u, w = int(ch[j]), int(ch[j + 1])
            edge_of[(min(u, w), max(u, w))] = (b.index, j)
    eb = np.empty(n, np.int64)
    ej = np.empty(n, np.int64)
    ed = np.empty(n, np.int64)
    lookup: dict[tuple[int, int, int], int] = {}
    for e in range(n):
        u, w = int(vertex[e]), int(vertex[(e + 1) % n])
        hit = edge_of.get((min(u, w), max(u, w)))
        if hit is None or patch[e] not in graph.boundaries[hit[0]].patches:
            raise PointsError(
                f"Contour edge {e} (mesh vertices {u}-{w}, patch {patch[e]}) is not on any boundary of that patch.",
                "The layout and the patch graph do not belong together; run both stages again.",
            )
        eb[e], ej[e] = hit
        ed[e] = 1 if int(graph.boundaries[hit[0]].vertices[hit[1]]) == u else -1
        lookup[(hit[0], hit[1], int(patch[e]))] = e
    seg = np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    return ContourMap(xy, patch, vertex, eb, ej, ed, arc, lookup)


def turning_angles(xy: np.ndarray, window: int) -> np.ndarray:
    """Windowed turning angle of every edge of a closed polygon.

    Parameters
    ----------
    xy : (c, 2) float64
        Polygon points; edge ``k`` runs from point k to k + 1.
    window : int
        Number of edges in the window centred on each edge (odd; 3 in the paper).

    Returns
    -------
    (c,) float64
        Absolute total turn (radians) across each edge's window.
    """
    d = np.roll(xy, -1, axis=0) - xy
    ang = np.arctan2(d[:, 1], d[:, 0])
    turn = (np.roll(ang, -1) - ang + np.pi) % (2 * np.pi) - np.pi  # turn from edge k to k+1
    h = max(window, 1) // 2
    total = np.zeros(len(xy))
    for off in range(-h, h):
        total += np.roll(turn, -off)
    return np.abs(total)


# ------------------------------------------------------------------ selection


@dataclass
class _Set:
    kind: int
    boundary: int
    param: float
    vertex: int
    score: float
    copies: list  # [(edge, t, patch)]


def _tangent(cm: ContourMap, e: int, t: float) -> np.ndarray:
    n = cm.n
    d_out = cm.xy[(e + 1) % n] - cm.xy[e]
    if t > 1e-9:
        v = d_out
    else:
        d_in = cm.xy[e] - cm.xy[(e - 1) % n]
        v = d_in / max(np.linalg.norm(d_in), 1e-12) + d_out / max(np.linalg.norm(d_out), 1e-12)
        if np.linalg.norm(v) < 1e-9:
            v = d_out
    return v / max(float(np.linalg.norm(v)), 1e-12)


def _seam_set(cm: ContourMap, graph, b: int, s: float, kind: int, score: float) -> _Set | None:
    copies = []
    for p in graph.boundaries[b].patches:
        hit = cm.locate(b, s, p)
        if hit is not None:
            copies.append((hit[0], hit[1], p))
    if len(copies) < 2:
        return None
    return _Set(kind, b, s, -1, score, copies)


def _positions(cm: ContourMap, st: _Set) -> np.ndarray:
    return np.array([cm.at(e, t) for e, t, _ in st.copies])


def _arcs(cm: ContourMap, st: _Set) -> np.ndarray:
    """(c,) float64: arc length of each copy of ``st`` from contour point 0, mm."""
    return np.array([cm.arc[e] + t * (cm.arc[e + 1] - cm.arc[e]) for e, t, _ in st.copies])


def _crowding_rank(st: _Set) -> tuple:
    """Order in which sets claim room on the contour (crowding is greedy).

    The protected corners (three or more copies, never dropped) come first, so
    that a two-copy corner or a curvature set next to one gives way instead of
    putting its tunnels onto the corner's; then by score (corners score
    infinity), with a fixed tie-break.
    """
    protected = st.kind == KIND_CORNER and len(st.copies) >= 3
    return (not protected, -st.score, st.kind, st.boundary, st.param if st.boundary >= 0 else st.vertex)


def _footprints_touch(cm: ContourMap, st: _Set, tp) -> bool:
    """Whether the tunnel footprints of a set's copies would overlap (the copies nearly meet)."""
    centres = np.array([cm.at(e, t) for e, t, _ in st.copies])
    tangents = np.array([_tangent(cm, e, t) for e, t, _ in st.copies])
    polys = tp.geometry.footprints(centres, tangents)
    return any(polys[i].intersects(polys[j]) for i in range(len(polys)) for j in range(i + 1, len(polys)))


def _distinct_corner_copies(cm: ContourMap, v: int, tol: float) -> list:
    idx = np.flatnonzero(cm.vertex == v)
    out: list = []
    for i in idx:
        if all(np.linalg.norm(cm.xy[i] - cm.xy[j]) > tol for j, _, _ in out):
            out.append((int(i), 0.0, int(cm.patch[i])))
    return out


def merge_points(
    layout,
    graph,
    mesh,
    params: Params,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
) -> MergeSets:
    """Find the merge point sets on the layout's contour.

    Parameters
    ----------
    layout : Layout
        The packed layout (contour in mm with its patch and vertex mapping).
    graph : PatchGraph
        Boundaries as ordered chains of global vertex ids.
    mesh : Mesh
        The mesh (3D lengths along the chains, for even spacing).
    params : Params
        ``params.points`` (criteria) and ``params.tunnel`` (derived thresholds).
    progress, cancel
        Progress callback (stage ``"points"``) and cancel token.

    Returns
    -------
    MergeSets

    Raises
    ------
    PointsError
        If the contour does not match the patch graph.
    """
    pp, tp = params.points, params.tunnel
    tunnel_spacing = tp.geometry.spacing_mm
    min_spacing = pp.min_spacing_mm if pp.min_spacing_mm is not None else tunnel_spacing
    min_gap = pp.min_gap_mm if pp.min_gap_mm is not None else tp.geometry.facing_gap_mm
    glue_tol = 1e-6 * max(1.0, float(np.ptp(np.asarray(layout.contour_mm), axis=0).max()))
    cm = contour_map(layout, graph)
    progress("points", 0.1, "turning angles")
    lengths = np.diff(cm.arc)
    ang = turning_angles(cm.xy, pp.window_mesh_units)
    valid = lengths > glue_tol
    k_top = max(1, int(math.ceil(pp.top_fraction * int(valid.sum()))))
    order = np.argsort(-np.where(valid, ang, -1.0), kind="stable")[:k_top]

    sets: dict[tuple, _Set] = {}
    for e in order:
        cancel.check()
        b = int(cm.edge_boundary[e])
        s = cm.param(int(e), 0.5)
        key = ("seam", b, round(s, 9))
        st = _seam_set(cm, graph, b, s, KIND_CURVATURE, float(ang[e]))
        if st is None:
            continue
        if key in sets:
            sets[key].score = max(sets[key].score, st.score)
        else:
            sets[key] = st
    candidates = len(sets)
    corner_sets = []
    for v in np.asarray(graph.corners, dtype=np.int64):
        copies = _distinct_corner_copies(cm, int(v), min(min_spacing, tunnel_spacing))
        if len(copies) >= 2:
            corner_sets.append(_Set(KIND_CORNER, -1, float("nan"), int(v), float("inf"), copies))

    # too close: drop seam sets whose copies nearly meet (corners with >= 3 copies never)
    near: list[tuple[int, float]] = []
    kept: list[_Set] = []
    dropped_close = 0
    for st in [*corner_sets, *sets.values()]:
        pos = _positions(cm, st)
        spread = max(float(np.linalg.norm(pos[i] - pos[j])) for i in range(len(pos)) for j in range(i + 1, len(pos)))
        if len(pos) < 3 and (spread < min_gap or _footprints_touch(cm, st, tp)):
            dropped_close += 1
            if st.boundary >= 0:
                near.append((st.boundary, st.param))
            continue
        kept.append(st)
    progress("points", 0.4, "crowding")
    kept.sort(key=_crowding_rank)
    accepted: list[_Set] = []
    acc_pos = np.zeros((0, 2))
    dropped_crowded = 0
    for st in kept:
        cancel.check()
        pos = _positions(cm, st)
        protected = st.kind == KIND_CORNER and len(pos) >= 3
        if not protected and len(acc_pos):
            dmin = np.min(np.linalg.norm(pos[:, None, :] - acc_pos[None, :, :], axis=2))
            if dmin < min_spacing:
                dropped_crowded += 1
                continue
        accepted.append(st)
        acc_pos = np.vstack([acc_pos, pos])

    progress("points", 0.6, "spacing")
    added, long_gaps, max_gap = _add_spacing(cm, graph, mesh, layout, accepted, pp.max_spacing_mm, min_spacing, min_gap, near, cancel, tp)
    accepted += added
    progress("points", 0.9, "seating tunnels")
    counts = dict.fromkeys(("dropped_shallow", "moved_shallow", "dropped_ends_on_sheet", "moved_ends_on_sheet",
                            "corner_copies_dropped", "corner_sets_dropped"), 0)
    rounds = 0
    cut = Cut(cm.xy)
    while True:
        ms = _assemble(cm, accepted, near, candidates, dropped_close, dropped_crowded, len(added), long_gaps, max_gap, min_spacing, min_gap)
        centre, tangent, room = seat_tunnels(
            cm.xy, ms.point_arc, ms.point_xy, ms.point_tangent, tp, keep_apart_mm=min(min_spacing, tunnel_spacing), cut=cut
        )
        ms = replace(ms, seat_xy=freeze(centre), seat_tangent=freeze(tangent), seat_room_mm=freeze(room), **counts)
        ends = pass_end_room(cm.xy, centre, tangent, tp, cut=cut)
        change, for_ends, stand_ins = _unseatable_sets(cm, graph, layout, ms, ends, accepted, near, pp, tp, cut)
        if not change or rounds == MOVE_ROUNDS:
            return _with_seams(ms, graph, mesh, layout)
        for st in accepted:
            new = change.get(id(st), st)
            if new is st:
                continue
            if st.kind == KIND_CORNER and new is None:
                counts["corner_sets_dropped"] += 1
            elif st.kind == KIND_CORNER:
                counts["corner_copies_dropped"] += len(st.copies) - len(new.copies)
            else:
                why = "ends_on_sheet" if id(st) in for_ends else "shallow"
                counts[f"{'dropped' if new is None else 'moved'}_{why}"] += 1
        accepted = [new for st in accepted if (new := change.get(id(st), st)) is not None] + stand_ins
        added += stand_ins
        rounds += 1


def _point_3d(mesh, graph, b: int, s: float, vertex: int) -> np.ndarray:
    v = np.asarray(mesh.vertices, dtype=np.float64)
    if b < 0:
        return v[vertex]
    ch = np.asarray(graph.boundaries[b].vertices)
    j = min(int(math.floor(s)), len(ch) - 2)
    t = s - j
    return (1 - t) * v[ch[j]] + t * v[ch[j + 1]]


def _with_seams(ms: MergeSets, graph, mesh, layout) -> MergeSets:
    """Add the 3D data that the seam-closure figure needs."""
    import dataclasses

    scale = float(layout.scale_mm_per_unit)
    xyz = [_point_3d(mesh, graph, int(ms.set_boundary[s]), float(ms.set_param[s]), int(ms.set_vertex[s])) for s in ms.point_set]
    offs, arcs, loops = [0], [], []
    for b in graph.boundaries:
        ch = np.asarray(b.vertices, dtype=np.int64)
        arcs.append(_chain_arclength(mesh, ch) * scale)
        offs.append(offs[-1] + len(ch))
        loops.append(bool(ch[0] == ch[-1] and len(ch) > 2))
    nb = len(graph.boundaries)
    lo = np.full(nb, np.nan)
    hi = np.full(nb, np.nan)
    for bi, span in zip(np.asarray(layout.kept), np.asarray(layout.touch_span).reshape(-1, 2), strict=False):
        lo[int(bi)], hi[int(bi)] = float(span[0]), float(span[1]) + 1.0
    corner_of = {int(ms.set_vertex[s]): s for s in range(ms.n_sets) if ms.set_kind[s] == KIND_CORNER}
    ends = np.full((nb, 2), -1, dtype=np.int64)
    for b in graph.boundaries:
        if not loops[b.index]:
            ends[b.index] = [corner_of.get(int(b.vertices[0]), -1), corner_of.get(int(b.vertices[-1]), -1)]
    return dataclasses.replace(
        ms,
        point_xyz=freeze(np.asarray(xyz, np.float64).reshape(-1, 3)),
        chain_offset=freeze(np.asarray(offs, np.int64)),
        chain_arclen_mm=freeze(np.concatenate(arcs) if arcs else np.zeros(0)),
        chain_loop=freeze(np.asarray(loops, bool)),
        glued_lo=freeze(lo),
        glued_hi=freeze(hi),
        end_set=freeze(ends),
    )


def seam_closure(ms: MergeSets, laced_sets: np.ndarray) -> tuple[float, float, float]:
    """Seam length closed by the lacing, total seam length and the longest closed gap.

    Each boundary is cut into pieces by all its merge sets, the points whose
    copies already nearly meet, the ends of its glued span and its end
    corners. A piece counts as laced when both its ends are closed: a laced
    merge set, a nearly-met point, a glued-span end (the span itself is
    glued), or an end corner whose set is laced, whose copies coincide in
    the layout, or whose set :func:`merge_points` dropped for want of a good
    seat (``corner_sets_dropped``: every copy has merge points within
    ``max_spacing_mm`` on both sides, which close the seams beside it; no
    tunnel holds the corner itself). An unlaced set therefore opens both
    pieces beside it.
    Lengths are 3D arc lengths along the chains times the scale.

    Parameters
    ----------
    ms : MergeSets
    laced_sets : (s,) bool
        Which merge sets the route laces.

    Returns
    -------
    laced_mm, total_mm, max_gap_mm : float
    """
    laced_mm = total_mm = max_gap = 0.0
    laced_sets = np.asarray(laced_sets, dtype=bool)
    for b in range(len(ms.chain_loop)):
        arc = ms.chain_arclen_mm[ms.chain_offset[b] : ms.chain_offset[b + 1]]
        k = len(arc) - 1
        total_mm += float(arc[-1])
        if k < 1:
            continue
        # (parameter, closed?) for every merge or closure point of this boundary
        marks = [(float(ms.set_param[s]), bool(laced_sets[s])) for s in range(ms.n_sets) if ms.set_boundary[s] == b]
        marks += [(float(x), True) for bb, x in zip(ms.near_boundary, ms.near_param, strict=True) if bb == b]
        glued = None
        if not np.isnan(ms.glued_lo[b]):
            glued = (float(ms.glued_lo[b]), float(ms.glued_hi[b]))
            marks += [(glued[0], True), (glued[1], True)]
        if not ms.chain_loop[b]:
            for end, s in zip((0.0, float(k)), ms.end_set[b], strict=True):
                marks.append((end, bool(s < 0 or laced_sets[s])))
        marks.sort()
        if len(marks) < 2:
            continue
        at = np.interp([m[0] for m in marks], np.arange(k + 1), arc)
        pairs = list(zip(range(len(marks) - 1), range(1, len(marks)), strict=True))
        if ms.chain_loop[b]:
            pairs.append((len(marks) - 1, 0))
        for i, j in pairs:
            gap = float(at[j] - at[i]) if j > i else float(arc[-1] - at[i] + at[j])
            if not (marks[i][1] and marks[j][1]):
                continue
            laced_mm += gap
            if glued is None or (marks[i][0], marks[j][0]) != glued:
                max_gap = max(max_gap, gap)
    return laced_mm, total_mm, max_gap


def _chain_arclength(mesh, chain: np.ndarray) -> np.ndarray:
    p = np.asarray(mesh.vertices)[chain]
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def _side_arc(cm: ContourMap, b: int, s: float, patch: int) -> float | None:
    hit = cm.locate(b, s, patch)
    if hit is None:
        return None
    e, t = hit
    return float(cm.arc[e] + t * (cm.arc[e + 1] - cm.arc[e]))


def _copies_gap(cm: ContourMap, b, a0: float, a1: float) -> float:
    """Longest contour arc, over the copies of boundary ``b``, between its seam parameters ``a0`` and ``a1``, mm."""
    k = len(b.vertices) - 1
    loop = bool(b.vertices[0] == b.vertices[-1])
    total = cm.arc[-1]
    gap = 0.0
    for p in b.patches:
        x0 = _side_arc(cm, b.index, a0 % k if loop else a0, p)
        x1 = _side_arc(cm, b.index, a1 % k if loop else a1, p)
        if x0 is None or x1 is None:
            continue
        g = abs(x1 - x0)
        if loop or g > total / 2:
            g = min(g, total - g)
        gap = max(gap, g)
    return gap


def _unseatable_sets(
    cm: ContourMap, graph, layout, ms: MergeSets, ends: np.ndarray, accepted: list, near: list, pp, tp, cut: Cut
) -> tuple[dict, set, list]:
    """Sets with a tunnel that has no good seat, and what becomes of each.

    A tunnel has no good seat when its seat does not hold its tie-in
    (:func:`holds_tie_in`: a spike, a thin arm, a notch) or its pass ends,
    ``ends`` (:func:`embroform.lacing.seating.pass_end_room`), lie on the
    sheet (:func:`embroform.lacing.seating.ends_on_sheet`: the closed end of
    a slit, the tip of a spike, where the opening beside the tunnel is
    narrower than its pass). A seam set (curvature or spacing) with such a
    tunnel is dropped when its neighbouring anchors on
    the boundary (other sets, nearly-met points, the ends of the glued span and
    of the chain) stay at most ``max_spacing_mm`` apart on every copy, so the
    seam stays laced without it. Otherwise it moves along its seam to the
    nearest parameter where every copy's tunnel, seated among its neighbours,
    holds its tie-in with its pass ends off the sheet, no point comes closer to another set's than ``min_spacing_mm``
    along the contour or ``min_gap_mm`` across it, and both gaps to its neighbouring anchors stay within ``max_spacing_mm``.
    One that can do neither stays. Sets are tried worst room first; a dropped
    or moved set is no anchor for the next. A corner set keeps its place but
    loses the copies without a good seat (the tip of an arm too thin for any
    tunnel) when at least two copies stay and each lost copy has a merge point
    within ``max_spacing_mm`` along the contour on both sides, which lace the
    seams beside it; where fewer would stay, the set goes as a whole when
    every copy has such merge points (:func:`_corner_without_unseatable`).
    Where a lost copy has none on a side, the seam of that side may be
    laced by its anchor next to the corner, as a dropped seam set's
    neighbours lace, or else by a spacing set at the nearest parameter from
    the corner where its tunnels hold (as a moved seam set's); the copy
    stays if neither is there (:func:`_stand_ins`).

    Returns
    -------
    change : dict
        ``id`` of each set to change -> its replacement :class:`_Set`, or None to drop it.
    for_ends : set
        ``id`` of the changed sets whose tunnels all hold their tie-ins (changed
        for their pass ends alone).
    stand_ins : list of _Set
        Spacing sets to add, which lace the seams beside dropped corner copies.
    """
    room = np.asarray(ms.seat_room_mm)
    holds = holds_tie_in(room, tp)
    bad = ~holds | ends_on_sheet(ends)
    worst = np.full(ms.n_sets, np.inf)
    np.minimum.at(worst, ms.point_set, np.where(bad, room, np.inf))
    only_ends = np.ones(ms.n_sets, bool)
    np.logical_and.at(only_ends, ms.point_set, holds)
    key = {(st.kind, st.boundary, st.param): st for st in accepted if st.kind != KIND_CORNER}
    corners = {st.vertex: st for st in accepted if st.kind == KIND_CORNER}
    glued = {
        int(bi): (float(sp[0]), float(sp[1]) + 1.0)
        for bi, sp in zip(np.asarray(layout.kept), np.asarray(layout.touch_span).reshape(-1, 2), strict=False)
    }
    min_spacing = ms.min_spacing_mm
    max_spacing = pp.max_spacing_mm
    change: dict = {}

    def current() -> list:
        return [r for o in accepted if (r := change.get(id(o), o)) is not None]

    def marks(b: int, others: list) -> list:
        """Seam parameters of the anchors on boundary ``b``: ``others``' sets, nearly-met points, glued-span and chain ends (a loop's shifted by its length)."""
        k = len(graph.boundaries[b].vertices) - 1
        out = [o.param for o in others if o.boundary == b]
        out += [x for bb, x in near if bb == b]
        out += list(glued.get(b, ()))
        loop = bool(graph.boundaries[b].vertices[0] == graph.boundaries[b].vertices[-1])
        return out + ([0.0, float(k)] if not loop else [m + sh for m in out for sh in (-k, k)])

    spacing = (min_spacing, ms.min_gap_mm, max_spacing)
    for_ends: set = set()
    stand_ins: list = []
    for s in np.argsort(worst, kind="stable"):
        if worst[s] == np.inf:
            break
        if ms.set_kind[s] == KIND_CORNER:
            st = corners.get(int(ms.set_vertex[s]))
            fewer = _corner_without_unseatable(cm, ms, s, st, bad, max_spacing) if st is not None else st
            if fewer is st and st is not None:
                fewer, extra = _stand_ins(cm, graph, ms, s, st, bad, [*current(), *stand_ins], marks, spacing, tp, cut)
                stand_ins += extra
            if fewer is not st:
                change[id(st)] = fewer
                if only_ends[s]:
                    for_ends.add(id(st))
            continue
        st = key.get((int(ms.set_kind[s]), int(ms.set_boundary[s]), float(ms.set_param[s])))
        if st is None:
            continue
        b = graph.boundaries[st.boundary]
        others = [o for o in current() if o is not st]
        anchors = marks(st.boundary, others)
        before = max((m for m in anchors if m < st.param), default=None)
        after = min((m for m in anchors if m > st.param), default=None)
        if before is None or after is None:
            continue
        if only_ends[s]:
            for_ends.add(id(st))
        if max_spacing is None or _copies_gap(cm, b, before, after) <= max_spacing:
            change[id(st)] = None
            continue
        moved = _nearest_holding(cm, graph, st, before, after, others, spacing, tp, cut)
        if moved is not None:
            change[id(st)] = moved
        else:
            for_ends.discard(id(st))
    return change, for_ends, stand_ins


def _corner_without_unseatable(cm: ContourMap, ms: MergeSets, s: int, st: _Set, bad: np.ndarray, max_spacing) -> _Set | None:
    """Corner set ``st`` (set ``s`` of ``ms``) without its copies that have no good seat (``bad``), see :func:`_unseatable_sets`.

    Returns the set with fewer copies, None where it goes as a whole, or
    ``st`` itself where it stays as it is.
    """
    idx = ms.members(s)
    lost = idx[bad[idx]]
    whole = len(idx) - len(lost) < 2
    if max_spacing is not None and any(_point_gaps(cm, ms, p).max() > max_spacing for p in (idx if whole else lost)):
        return st
    return None if whole else _without_points(ms, st, lost)


def _point_gaps(cm: ContourMap, ms: MergeSets, p: int) -> np.ndarray:
    """(2,) float64: contour arc from merge point ``p`` back to the merge point before it and on to the one after, mm."""
    arc = np.asarray(ms.point_arc)
    order = np.argsort(arc, kind="stable")
    rank = int(np.flatnonzero(order == p)[0])
    prev, nxt = order[(rank - 1) % len(arc)], order[(rank + 1) % len(arc)]
    length = float(cm.arc[-1])
    return np.array([(arc[p] - arc[prev]) % length, (arc[nxt] - arc[p]) % length])


def _without_points(ms: MergeSets, st: _Set, points: np.ndarray) -> _Set:
    """Set ``st`` without the copies at merge points ``points`` of ``ms``."""
    gone = {(int(ms.point_edge[p]), float(ms.point_t[p])) for p in points}
    return replace(st, copies=[c for c in st.copies if (c[0], float(c[1])) not in gone])


def _stand_ins(cm: ContourMap, graph, ms: MergeSets, s: int, st: _Set, bad: np.ndarray, current: list, marks, spacing: tuple, tp, cut: Cut):
    """Corner set ``st`` (set ``s`` of ``ms``) without its copies that have no good seat, and spacing sets that lace beside them.

    Where a lost copy has no merge point within ``max_spacing_mm`` along the
    contour on a side, the seam of that side (the boundary of the contour
    edge there) must have its anchor next to the corner (``marks(boundary,
    others)``: a set, a nearly-met point, the end of the glued span or of the
    chain) within ``max_spacing_mm`` on every copy, as a dropped seam set's
    neighbours must, or else it gets a set at the nearest parameter from the
    corner, short of that anchor, where its tunnels hold
    (:func:`_nearest_holding`). Only where at least two copies stay; ``st``
    and no sets where a side finds neither.

    Returns
    -------
    corner : _Set
        The set with fewer copies, or ``st``.
    added : list of _Set
    """
    min_spacing, min_gap, max_spacing = spacing
    idx = ms.members(s)
    lost = idx[bad[idx]]
    if max_spacing is None or len(idx) - len(lost) < 2:
        return st, []
    corner = _without_points(ms, st, lost)
    added: list = []
    for p in lost:
        e = int(ms.point_edge[p])
        for side, gap in zip((-1, 1), _point_gaps(cm, ms, int(p)), strict=True):
            if gap <= max_spacing:
                continue
            edge = (e - 1) % cm.n if side < 0 else e
            b = int(cm.edge_boundary[edge])
            end = cm.param(edge, 1.0 if side < 0 else 0.0)
            others = [o for o in current if o is not st] + [corner, *added]
            inner = [m for m in marks(b, others) if abs(m - end) > 1e-9]
            anchor = min(inner, key=lambda m: abs(m - end), default=None)
            if anchor is None:
                return st, []
            if _copies_gap(cm, graph.boundaries[b], min(end, anchor), max(end, anchor)) <= max_spacing:
                continue
            seed = _seam_set(cm, graph, b, end, KIND_SPACING, 0.0)
            moved = None if seed is None else _nearest_holding(cm, graph, seed, min(end, anchor), max(end, anchor), others, spacing, tp, cut)
            if moved is None:
                return st, []
            added.append(moved)
    return corner, added


def _nearest_holding(
    cm: ContourMap, graph, st: _Set, before: float, after: float, others: list, spacing: tuple, tp, cut: Cut
) -> _Set | None:
    """The seam set ``st`` moved to the nearest parameter between its anchors where all its tunnels hold (see :func:`_unseatable_sets`).

    ``cut``: the :class:`embroform.lacing.seating.Cut` of the contour.
    """
    min_spacing, min_gap, max_spacing = spacing
    b = graph.boundaries[st.boundary]
    k = len(b.vertices) - 1
    loop = bool(b.vertices[0] == b.vertices[-1])
    taken = np.vstack([_positions(cm, o) for o in others]) if others else np.zeros((0, 2))
    taken_arc = np.concatenate([_arcs(cm, o) for o in others]) if others else np.zeros(0)
    taken_tan = np.array([_tangent(cm, e, t) for o in others for e, t, _ in o.copies]).reshape(-1, 2)
    total = float(cm.arc[-1])
    steps = np.arange(MOVE_STEP, max(st.param - before, after - st.param), MOVE_STEP)
    for d in steps:
        for s_new in (st.param - d, st.param + d):
            if not before < s_new < after:
                continue
            cand = _seam_set(cm, graph, st.boundary, s_new % k if loop else s_new, st.kind, st.score)
            if cand is None or len(cand.copies) != len(st.copies):
                continue
            pos, arc = _positions(cm, cand), _arcs(cm, cand)
            along = np.abs(arc[:, None] - taken_arc[None])
            if len(taken) and (
                np.minimum(along, total - along).min() < min_spacing
                or np.linalg.norm(pos[:, None] - taken[None], axis=2).min() < min_gap
            ):
                continue
            if max_spacing is not None and max(_copies_gap(cm, b, before, s_new), _copies_gap(cm, b, s_new, after)) > max_spacing:
                continue
            # seated among the neighbours' merge points, which keep it apart along the contour
            along = np.abs(arc[:, None] - taken_arc[None])
            near = np.flatnonzero((np.minimum(along, total - along) < NEIGHBOUR_REACH_MM).any(axis=0))
            c_arc = np.concatenate([arc, taken_arc[near]])
            c_xy = np.vstack([pos, taken[near]])
            c_tan = np.vstack([[_tangent(cm, e, t) for e, t, _ in cand.copies], taken_tan[near].reshape(-1, 2)])
            centre, tangent, room = seat_tunnels(cm.xy, c_arc, c_xy, c_tan, tp, keep_apart_mm=min_spacing, open_ends=False, cut=cut)
            if not holds_tie_in(room[: len(pos)], tp).all():
                continue
            centre, tangent, room = seat_tunnels(cm.xy, c_arc, c_xy, c_tan, tp, keep_apart_mm=min_spacing, cut=cut)
            if not holds_tie_in(room[: len(pos)], tp).all():
                continue
            if not ends_on_sheet(pass_end_room(cm.xy, centre, tangent, tp, np.arange(len(pos)), cut=cut)).any():
                return cand
    return None


def _add_spacing(cm, graph, mesh, layout, accepted, max_spacing, min_spacing, min_gap, near, cancel, tp):
    """Add seam sets so no two neighbouring anchors on a boundary copy are too far apart."""
    corner_params: dict[int, list[float]] = {}
    for st in accepted:
        if st.boundary >= 0:
            corner_params.setdefault(st.boundary, []).append(st.param)
    glued: dict[int, tuple[int, int]] = {}
    for bi, span in zip(np.asarray(layout.kept), np.asarray(layout.touch_span).reshape(-1, 2), strict=False):
        glued[int(bi)] = (int(span[0]), int(span[1]) + 1)
    added: list[_Set] = []
    long_gaps = 0
    max_gap = 0.0
    for b in graph.boundaries:
        cancel.check()
        ch = np.asarray(b.vertices, dtype=np.int64)
        k = len(ch) - 1
        loop = bool(ch[0] == ch[-1])
        anchors = sorted(corner_params.get(b.index, []))
        if not loop:
            anchors = [0.0, *anchors, float(k)]
        if b.index in glued:
            lo, hi = glued[b.index]
            anchors = sorted([a for a in anchors if not lo < a < hi] + [float(lo), float(hi)])
        if loop and len(anchors) < 2:
            extra = [a for a in (0.0, k / 2.0) if a not in anchors][: 2 - len(anchors)]
            for a in extra:
                st = _seam_set(cm, graph, b.index, a, KIND_SPACING, 0.0)
                if st is not None:
                    added.append(st)
                    anchors.append(a)
            anchors.sort()
        if len(anchors) < 1:
            continue
        s3d = _chain_arclength(mesh, ch)
        intervals = list(zip(anchors[:-1], anchors[1:], strict=True))
        if loop:
            intervals.append((anchors[-1], anchors[0] + k))
        for a0, a1 in intervals:
            if b.index in glued and (a0, a1) == (float(glued[b.index][0]), float(glued[b.index][1])):
                continue
            gap = _copies_gap(cm, b, a0, a1)
            if max_spacing is None or gap <= max_spacing:
                max_gap = max(max_gap, gap)
                continue
            count = int(math.ceil(gap / max_spacing)) - 1
            while count > 0 and gap / (count + 1) < min_spacing:
                count -= 1
            if gap / (count + 1) > max_spacing:
                long_gaps += 1
            max_gap = max(max_gap, gap / (count + 1))
            # even in 3D arc length
            l0 = np.interp(a0, np.arange(k + 1), s3d) if a0 <= k else s3d[-1] + np.interp(a0 - k, np.arange(k + 1), s3d)
            l1 = np.interp(a1, np.arange(k + 1), s3d) if a1 <= k else s3d[-1] + np.interp(a1 - k, np.arange(k + 1), s3d)
            for i in range(1, count + 1):
                li = l0 + (l1 - l0) * i / (count + 1)
                li_mod = li % s3d[-1] if loop else li
                s = float(np.interp(li_mod, s3d, np.arange(k + 1)))
                st = _seam_set(cm, graph, b.index, s, KIND_SPACING, 0.0)
                if st is None:
                    continue
                pos = _positions(cm, st)
                if np.linalg.norm(pos[0] - pos[1]) < min_gap or _footprints_touch(cm, st, tp):
                    near.append((b.index, s))
                    continue
                added.append(st)
    return added, long_gaps, max_gap


def _assemble(cm, sets, near, candidates, dropped_close, dropped_crowded, added, long_gaps, max_gap, min_spacing, min_gap) -> MergeSets:
    rows = []
    for si, st in enumerate(sets):
        for e, t, p in st.copies:
            arc = cm.arc[e] + t * (cm.arc[e + 1] - cm.arc[e])
            rows.append((arc, si, e, t, p))
    rows.sort()
    first: dict[int, int] = {}
    for _, si, *_ in rows:
        first.setdefault(si, len(first))
    new_id = np.array([first[i] for i in range(len(sets))], dtype=np.int64) if sets else np.zeros(0, np.int64)
    inv = np.argsort(new_id)
    sets_sorted = [sets[i] for i in inv]
    p_xy, p_set, p_edge, p_t, p_arc, p_patch, p_b, p_s, p_tan, p_nrm, p_dir = ([] for _ in range(11))
    for arc, si, e, t, p in rows:
        st = sets[si]
        tan = _tangent(cm, e, t)
        p_xy.append(cm.at(e, t))
        p_set.append(new_id[si])
        p_edge.append(e)
        p_t.append(t)
        p_arc.append(arc)
        p_patch.append(p)
        p_b.append(st.boundary)
        p_s.append(st.param)
        p_tan.append(tan)
        p_nrm.append(np.array([tan[1], -tan[0]]))
        if st.boundary < 0:
            p_dir.append(0)
        else:
            ee = e if t > 0 or cm.edge_boundary[e] == st.boundary else (e - 1) % cm.n
            p_dir.append(int(cm.edge_dir[ee]))

    def arr(x, dt, shape=(0,)):
        return freeze(np.asarray(x, dtype=dt).reshape((-1, *shape[1:])) if len(x) else np.zeros(shape, dt))

    return MergeSets(
        point_xy=arr(p_xy, np.float64, (0, 2)),
        point_set=arr(p_set, np.int64),
        point_edge=arr(p_edge, np.int64),
        point_t=arr(p_t, np.float64),
        point_arc=arr(p_arc, np.float64),
        point_patch=arr(p_patch, np.int64),
        point_boundary=arr(p_b, np.int64),
        point_param=arr(p_s, np.float64),
        point_tangent=arr(p_tan, np.float64, (0, 2)),
        point_normal=arr(p_nrm, np.float64, (0, 2)),
        point_chain_dir=arr(p_dir, np.int64),
        set_kind=arr([s.kind for s in sets_sorted], np.int64),
        set_boundary=arr([s.boundary for s in sets_sorted], np.int64),
        set_param=arr([s.param for s in sets_sorted], np.float64),
        set_vertex=arr([s.vertex for s in sets_sorted], np.int64),
        set_score=arr([s.score for s in sets_sorted], np.float64),
        near_boundary=arr([b for b, _ in near], np.int64),
        near_param=arr([s for _, s in near], np.float64),
        candidates=int(candidates),
        dropped_close=int(dropped_close),
        dropped_crowded=int(dropped_crowded),
        added_spacing=int(added),
        long_gaps=int(long_gaps),
        max_gap_mm=float(max_gap),
        min_spacing_mm=float(min_spacing),
        min_gap_mm=float(min_gap),
        point_xyz=np.zeros((0, 3)),
        chain_offset=np.zeros(1, np.int64),
        chain_arclen_mm=np.zeros(0),
        chain_loop=np.zeros(0, bool),
        glued_lo=np.zeros(0),
        glued_hi=np.zeros(0),
        end_set=np.zeros((0, 2), np.int64),
    )


# ------------------------------------------------------------------ picture


def draw_points(merge_sets: MergeSets, layout, title: str = "") -> Canvas:
    """The contour with the merge sets numbered (paper Figure 7).

    Corner sets are drawn larger; each set's points are joined by a thin
    dashed line so the matching is visible.
    """
    ms = merge_sets
    c = Canvas(title=title or f"{ms.n_sets} merge sets, {ms.n_points} points")
    c.polygon(layout.contour_mm, fill="#f4f1ea", stroke="#333333", width=1.0)
    for s in range(ms.n_sets):
        idx = ms.members(s)
        if len(idx) >= 2:
            c.polyline(ms.point_xy[idx], stroke=colour(s), width=0.6, dash=True)
    for i in range(ms.n_points):
        s = int(ms.point_set[i])
        big = ms.set_kind[s] == KIND_CORNER
        c.dot(ms.point_xy[i], radius_px=3.5 if big else 2.5, fill=TUNNEL if big else "#1f4e9c")
        c.label(ms.point_xy[i] + 2.5 * ms.point_normal[i], str(s), size_px=8)
    return c
