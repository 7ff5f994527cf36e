"""The lacing route: tunnels, connecting, skirting and detouring (paper section 3.3).

Tunnels
-------
Every merge point carries one hollow edge tunnel, centred on the point,
oriented across the contour (``across`` = outward unit normal, ``along`` =
unit tangent). Its footprint in its own frame (``u`` along, ``w`` across) is
``|u| <= length/2`` and ``-d_in <= w <= d_out``; its *skirt box* is the
footprint grown by ``skirt_margin`` on every side (both from
``params.tunnel.geometry``, :class:`embroform.tunnel.TunnelGeometry`).

Connecting
----------
The areas are visited in the order chosen by :mod:`embroform.lacing.areas`, each
from its chosen entry endpoint, zig-zagging step by step between its two
sides. The lacing runs through each tunnel along the boundary in the
direction the area gives it (the entry-direction rule), on the line
``w = d_out / 2`` through the tunnel's hollow part beyond the boundary: it
enters at a stitch point ``reach`` before the tunnel and leaves at a stitch
point ``reach`` after it, ``reach = length/2 + skirt_margin + stitch_gap/2``,
so both stitch points lie just outside the tunnel's own skirt box (the point
under the tunnel is a polyline vertex that is not a stitch point). Both must
also lie in the opening, ``OPENING_MARGIN_MM`` outside the cut: where the
contour curves toward the string they move further along and out across the
tunnel (:func:`_pass_ends`).

Each connection from one tunnel's exit to the next one's entry is first
routed through the *tight* opening (:class:`embroform.lacing.opening.OpeningPaths`
with the skirt boxes and the passes through the tunnels as walls), on its
area's side of a cut (:func:`area_cuts`): the areas' arcs along the contour
nest, so do a zig-zag's rungs, and shortest paths whose ends do not
interleave cross nowhere. An area whose rungs all have such a path and,
with its passes, cross nowhere takes them (:func:`_clean_ladders`). Every
other connection chooses among that path, the path through the *loose*
opening (only the footprints are walls) and the straight connection routed
around the footprints: the one that costs least in length, string on the
sheet and crossings with the rest of the lacing (:func:`_choose_paths`).

Skirting
--------
No lacing stitch point may lie inside any skirt box. A straight connection
that would cross any tunnel's footprint (the float would be caught by that
tunnel's stitches) is routed around the boxes by the shortest path through
the corners of the skirt boxes.

Detouring
---------
Straight connections only: each area is scanned inside-out (its connections
by increasing length, so the pair closest together first). A connection that
crosses one scanned before is detoured away from the patch so that it
becomes the outermost: the stitch points of the scanned lacing that lie on
the far side of it are projected onto it, and the detour's stitch points are
placed ``detour_offset`` beyond them along the projection direction (the
upper hull of those points, so the detour stays convex). A detour point that
would fall on the patch or in a skirt box is not used; that crossing is
reported with its place and reason.

Untangling
----------
Last, each area's connections that cross the area's lacing laid before them
are routed round it (:func:`_untangle`): a shortest path through the opening
with that lacing as walls, taken where it costs less; in three sweeps, step
by step from the apex outward, by the distance of the two tunnels, and step
by step inward. Then every connection that still crosses the rest of the
lacing is routed round all of it (:func:`_round_all`; a transit may hop over
a neck of the sheet), and floats that cross twice trade the stretch between
(:mod:`embroform.lacing.uncross`), in rounds until one changes nothing.
Where a corner tunnel's rungs in and out still cross, the string runs the
other way through it if its two rungs, rerouted so, cost less
(:func:`_turn_twisted_corners`).

Figures
-------
``lacing_length_mm`` is the polyline's length. ``pull_distance_mm`` is how
much string the person pulls out to close everything: the length of the
route between the first and the last tunnel centre, minus the length the
same string has on the closed object, where each tunnel sits at its merge
point's 3D position (times the scale) and the string runs straight from one
tunnel to the next (a lower bound of the closed length, so the pull figure
is an upper bound).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from ..draw import LACING, TUNNEL, Canvas
from ..geometry2d import (
    Segments,
    legs_cross_any,
    polyline_crossings,
    polyline_length,
    segments_cross,
)
from ..params import Params
from ..progress import NEVER, CancelToken, Progress, no_progress
from ..results import freeze
from ..tunnel import TunnelGeometry
from .areas import LacingAreas
from .opening import SIMPLIFY_MM, OpeningPaths
from .passes import (
    FACE_CLEARANCE_MM,
    OPENING_MARGIN_MM,
    PASS_CLEAR_MM,
    Boxes,
    clearance_outside,
    pass_ends,
    pass_floats,
    straight_pass,
    tunnel_boxes,
)
from .points import KIND_CORNER, MergeSets, seam_closure
from .uncross import in_area_crossers, swap_double_crossings

VERTEX_PASS_END = 0
VERTEX_TUNNEL = 1
VERTEX_SKIRT = 2
VERTEX_DETOUR = 3
VERTEX_OPENING = 4
VERTEX_TAIL = 5

TRANSIT = -1
"""Area of a run of the lacing that joins two areas."""

BETWEEN_AREAS = "between lacing of different areas"
"""The reason of a crossing whose two floats belong to different areas, or one to none."""

DETOUR_ROUNDS = 8
"""Rounds of re-detouring a connection that still crosses the scanned lacing."""


@dataclass(frozen=True)
class Route:
    """One continuous lacing and the tunnels it runs through.

    Attributes
    ----------
    lacing_xy : (k, 2) float64
        The lacing polyline, mm, hoop frame; starts and ends at free ends.
    lacing_stitch : (k,) bool
        Which vertices are stitch points (first and last are).
    lacing_tunnel : (k,) int64
        Tunnel whose centre a vertex is (the string passes under it), else -1.
    lacing_kind : (k,) int64
        What each vertex is: ``VERTEX_PASS_END`` (stitch before or after a
        tunnel), ``VERTEX_TUNNEL`` (the string under a tunnel, no stitch),
        ``VERTEX_SKIRT`` (stitch routing around skirt boxes) or
        ``VERTEX_DETOUR`` (stitch of a detour) or ``VERTEX_OPENING`` (bend of a
        path through the opening), ``VERTEX_TAIL`` (stitch of a string's tail,
        :mod:`embroform.lacing.strings`).
    lacing_area : (k,) int64
        Lacing area of the run from each vertex to the next; ``TRANSIT``
        (-1) on a connection between two areas and at the last vertex.
    tunnel_xy : (t, 2) float64
        Tunnel centres (on the boundary), mm.
    tunnel_across : (t, 2) float64
        Unit vector across the boundary, pointing out of the patch.
    tunnel_along : (t, 2) float64
        Unit vector along the boundary (the contour's counter-clockwise direction).
    tunnel_sign : (t,) int64
        +1 if the lacing runs through the tunnel along ``tunnel_along``, -1 against it.
    tunnel_set : (t,) int64
        Merge set of each tunnel.
    tunnel_point : (t,) int64
        Merge point of each tunnel (tunnel i is merge point i).
    tunnel_order : (t,) int64
        Tunnels in the order the lacing passes them.
    crossing_xy : (x, 2) float64
        Where the lacing still crosses itself after detouring.
    crossing_reason : tuple of str
        Why each crossing was left.
    skirt_violations : int
        Lacing stitch points inside a skirt box.
    extra_tunnel_passes : int
        Lacing segments crossing a tunnel footprint other than its own pass.
    tunnel_overlaps : int
        Pairs of tunnels whose footprints overlap.
    direction_violations : int
        Boundaries whose tunnels are not all entered from one direction of the seam.
    detours : int
        Connections detoured.
    unrouted : int
        Connections for which no path around the skirt boxes was found.
    lacing_length_mm, pull_distance_mm : float
    seams_laced_fraction : float
        Laced seam length / total seam length (3D; see ``points.seam_closure``).
    max_laced_gap_mm : float
        Longest seam piece between neighbouring closure points.
    merge_sets_unlaced : int
        Merge sets with at least one point the lacing does not pass.
    lacing_string : (k,) int64 or None
        String of each vertex when the lacing is several strings
        (:func:`embroform.lacing.strings.split_strings`); the polyline's
        segment between two strings is no thread. None: one string.
    """

    lacing_xy: np.ndarray
    lacing_stitch: np.ndarray
    lacing_tunnel: np.ndarray
    lacing_kind: np.ndarray
    lacing_area: np.ndarray
    tunnel_xy: np.ndarray
    tunnel_across: np.ndarray
    tunnel_along: np.ndarray
    tunnel_sign: np.ndarray
    tunnel_set: np.ndarray
    tunnel_point: np.ndarray
    tunnel_order: np.ndarray
    crossing_xy: np.ndarray
    crossing_reason: tuple[str, ...]
    skirt_violations: int
    extra_tunnel_passes: int
    tunnel_overlaps: int
    direction_violations: int
    detours: int
    unrouted: int
    lacing_length_mm: float
    pull_distance_mm: float
    seams_laced_fraction: float
    max_laced_gap_mm: float
    merge_sets_unlaced: int
    lacing_string: np.ndarray | None = None

    @property
    def n_tunnels(self) -> int:
        return int(len(self.tunnel_xy))

    @property
    def lacing_crossings(self) -> int:
        return int(len(self.crossing_xy))

    @property
    def straight_length_mm(self) -> float:
        """The string were every float straight from one tunnel's centre to the next one's, mm.

        The least string that passes the tunnels in this order, whatever way
        it takes between them: what the layout and the merge points leave the
        route. Tails and the steps between two strings are left out.
        """
        at = np.flatnonzero(self.lacing_tunnel >= 0)
        step = np.linalg.norm(np.diff(self.tunnel_xy[self.lacing_tunnel[at]], axis=0), axis=1)
        if self.lacing_string is not None:
            step = step[self.lacing_string[at][1:] == self.lacing_string[at][:-1]]
        return float(step.sum())

    def tunnel_specs(self) -> list:
        """The tunnels as :class:`embroform.stitches.TunnelSpec`, in lacing order."""
        from ..stitches import TunnelSpec

        return [
            TunnelSpec(self.tunnel_xy[i], self.tunnel_across[i], self.tunnel_along[i], int(self.tunnel_set[i]))
            for i in self.tunnel_order
        ]


# ------------------------------------------------------------------ geometry


def _shortest_around(
    p: np.ndarray,
    q: np.ndarray,
    foot: Boxes,
    skirt: Boxes,
    cancel: CancelToken,
    own: tuple[int, ...] = (),
    usable=None,
) -> list[np.ndarray] | None:
    """Waypoints of a shortest path p -> q crossing no footprint but the ``own`` ones (None if none found).

    Waypoints are skirt-box corners outside every skirt box; ``usable``
    (a predicate on a (2,) float64 point), when given, further restricts
    which corners may be used.
    """
    others = _other_feet(foot, own)

    def blocked(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return foot.hits(a, b) & others

    if not blocked(p, q).any():
        return []
    involved: set[int] = set(np.flatnonzero(blocked(p, q)).tolist())
    # corners just outside each skirt box first; farther rings only where tunnels crowd
    # so closely that the near corners of one lie in the skirt of the next
    rings = (0.05,)
    for _ in range(8):
        cancel.check()
        nodes = [p, q]
        for i in sorted(involved):
            for grow in rings:
                for c in skirt.corners(i, grow):
                    if not skirt.contains(c).any() and (usable is None or usable(c)):
                        nodes.append(c)
        pts = np.array(nodes)
        m = len(pts)
        dist = np.full(m, np.inf)
        prev = [-1] * m
        dist[0] = 0.0
        heap = [(0.0, 0)]
        blockers: set[int] = set()
        while heap:
            d, i = heapq.heappop(heap)
            if d > dist[i]:
                continue
            if i == 1:
                break
            js = np.delete(np.arange(1, m), i - 1) if i else np.arange(1, m)
            nd = d + np.linalg.norm(pts[js] - pts[i], axis=1)
            shorter = nd < dist[js]
            js, nd = js[shorter], nd[shorter]
            h = blocked(pts[i], pts[js])
            hit = h.any(axis=1)
            blockers.update(np.flatnonzero(h.any(axis=0)).tolist())
            for j, dj in zip(js[~hit].tolist(), nd[~hit].tolist(), strict=True):
                dist[j] = dj
                prev[j] = i
                heapq.heappush(heap, (dj, j))
        if np.isfinite(dist[1]):
            path = []
            j = prev[1]
            while j > 0:
                path.append(pts[j])
                j = prev[j]
            return path[::-1]
        new = blockers - involved
        if not new:
            if len(rings) > 1:
                return None
            rings = (0.05, 1.0, 2.5)
        involved |= new
    return None


def _upper_hull(points: np.ndarray) -> list[int]:
    """Indices of the upper convex hull of points sorted by x (endpoints included)."""
    hull: list[int] = []
    for i in range(len(points)):
        while len(hull) >= 2:
            o, a = points[hull[-2]], points[hull[-1]]
            b = points[i]
            if (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]) >= 0:
                hull.pop()
            else:
                break
        hull.append(i)
    return hull


# ------------------------------------------------------------------ route


def route(
    areas: LacingAreas,
    merge_sets: MergeSets,
    layout,
    params: Params,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
) -> Route:
    """Place the tunnels and route the one continuous lacing through them.

    Parameters
    ----------
    areas : LacingAreas
        Areas with their order and entry endpoints.
    merge_sets : MergeSets
    layout : Layout
        The contour (for the detour's patch test) and the scale.
    params : Params
        ``params.tunnel.geometry`` gives every dimension.
    progress, cancel
        Progress callback (stage ``"route"``) and cancel token.

    Returns
    -------
    Route
    """
    from shapely.geometry import Point, Polygon
    from shapely.prepared import prep

    ms, geo = merge_sets, params.tunnel.geometry
    t = ms.n_points
    # the seats, read once (MergeSets.tunnel_normal is derived on every access)
    t_xy, t_along, t_across = ms.tunnel_xy, ms.tunnel_tangent, ms.tunnel_normal
    foot, skirt = tunnel_boxes(t_xy, t_along, t_across, geo)
    patch = Polygon(np.asarray(layout.contour_mm))
    if not patch.is_valid:
        patch = patch.buffer(0)
    patch_p = prep(patch)

    def off_patch(c: np.ndarray) -> bool:
        return not patch_p.contains(Point(*c))

    contour = np.asarray(layout.contour_mm, dtype=np.float64)
    clearance = clearance_outside(contour, np.roll(contour, -1, axis=0), patch)

    # visits in lacing order
    visits: list[tuple[int, int, int]] = []  # (point, sign, area)
    for ai in areas.order:
        for p, sgn in areas.sequence(int(ai), int(areas.entry[ai])):
            visits.append((p, sgn, int(ai)))
    sign = np.zeros(t, dtype=np.int64)
    for p, sgn, _ in visits:
        sign[p] = sgn
    progress("route", 0.2, f"{len(visits)} tunnels")

    # pass segments with skirted stitch points
    passes = _lay_passes(visits, t_xy, t_along, t_across, geo, skirt, foot, clearance, cancel)

    # connections: the shortest path through the opening, else straight and around the footprints
    progress("route", 0.3, "paths through the opening")

    def in_opening(q: np.ndarray) -> bool:
        return bool(clearance(q.reshape(1, 2))[0] >= OPENING_MARGIN_MM)

    def in_skirt(q: np.ndarray) -> bool:
        return bool(skirt.contains(q).any())

    field = _field(patch, params.hoop)
    margin = OPENING_MARGIN_MM + SIMPLIFY_MM
    # the tight opening: skirt boxes and passes are walls, so paths round them are true shortest paths
    tight = OpeningPaths(
        patch, margin, geo.footprints(t_xy, t_along, geo.skirt_margin_mm), np.zeros((0, 4, 2)), in_skirt, field,
        [np.array(ps) for ps in passes],
    )
    # the loose one: only footprints are walls, bends at skirt-box corners (reaches ends the tight one walls in)
    corners = np.array([skirt.corners(k, 0.05) for k in range(t)]).reshape(-1, 4, 2)
    loose = OpeningPaths(patch, margin, geo.footprints(t_xy, t_along), corners, in_skirt, field)
    # the tight one with the sheet's necks open: a transit may hop over them
    necked = OpeningPaths(
        patch, margin, geo.footprints(t_xy, t_along, geo.skirt_margin_mm), np.zeros((0, 4, 2)), in_skirt, field,
        [np.array(ps) for ps in passes], neck_mm=TRANSIT_NECK_MM,
    )
    n_conn = len(passes) - 1
    ends = [(passes[i][2], passes[i + 1][0]) for i in range(n_conn)]
    conn_area = [visits[i][2] if visits[i][2] == visits[i + 1][2] else TRANSIT for i in range(n_conn)]
    cuts, common = area_cuts(areas, ms, np.asarray(layout.contour_mm))
    # rungs keep to their arc's side of the cut; a transit takes the common cut where there is one
    rungs = [tight.path(a, b, cancel, cuts.get(conn_area[i]) if conn_area[i] >= 0 else common) for i, (a, b) in enumerate(ends)]
    ladders = _clean_ladders(conn_area, rungs, ends, passes)
    through: list[list[list[np.ndarray]]] = []
    options: list[list[list[np.ndarray]]] = []
    for i, (a, b) in enumerate(ends):
        cancel.check()
        if rungs[i] == [] or conn_area[i] in ladders:
            # straight through the opening, or a rung of a ladder that crosses nowhere: nothing to choose
            through.append([rungs[i]])
            options.append(through[-1])
            continue
        ways = [w for w in (rungs[i], loose.path(a, b, cancel)) if w is not None]
        through.append([w for k, w in enumerate(ways) if not any(_same(w, v) for v in ways[:k])])
        own = (visits[i][0], visits[i + 1][0])
        way = _shortest_around(a, b, foot, skirt, cancel, own, in_opening)
        if not through[i]:  # no path through the opening: step out into it beside each end, else hop over the sheet
            out = _escaped(a, b, (tight, loose), foot, own, in_skirt, cancel)
            if out is None:
                out = _hopped(a, b, loose, foot, own, cancel)
            if out is not None:
                through[i].append(out)
            elif way is None:  # bends on the sheet only where nothing else is left
                way = _shortest_around(a, b, foot, skirt, cancel, own)
        options.append([*through[i], *([way] if way is not None else [])])
    unrouted = sum(1 for o in options if not o)
    fixed = pass_segments(passes)
    choice = _choose_paths(ends, options, conn_area, fixed, patch, cancel)
    pieces = [options[i][choice[i]] if options[i] else [] for i in range(n_conn)]
    in_open = {i for i in range(n_conn) if choice[i] < len(through[i])}
    progress("route", 0.5, "detouring")

    # detour inside-out within each area
    detours = 0
    detoured: set[int] = set()
    reasons: dict[int, str] = {}
    off = geo.detour_offset_mm
    scanned_pts: dict[int, list[np.ndarray]] = {}
    scanned_segs: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
    apex = {}
    for ai in range(areas.n_areas):
        first = areas.visit_point[(areas.visit_area == ai) & (areas.visit_step == 0)]
        apex[ai] = t_xy[first].mean(axis=0) if len(first) else np.zeros(2)
    order_conn = sorted(range(len(pieces)), key=lambda i: float(np.linalg.norm(passes[i + 1][1] - passes[i][1])))
    for i in order_conn:
        cancel.check()
        area = conn_area[i]
        if area < 0:
            continue
        path = [passes[i][2], *pieces[i], passes[i + 1][0]]
        segs = scanned_segs.setdefault(area, [])
        pts_scanned = scanned_pts.setdefault(area, [])
        if i not in in_open and segs and _path_crosses(path, segs):
            new = _detour(path, segs, off, apex[area], patch_p, skirt, Point)
            if not isinstance(new, str):
                new = _around_all(new, foot, skirt, cancel, (visits[i][0], visits[i + 1][0]), off_patch) or (
                    "no path around the tunnels for the detour that stays off the patch"
                )
            if not isinstance(new, str):
                new = _detour_point_fault(new[1:-1], patch_p, skirt, Point) or new
            if isinstance(new, str):
                reasons[i] = new
            elif _path_crosses(new, segs):
                reasons[i] = "no detour beyond the scanned lacing clears the crossing"
            else:
                pieces[i] = new[1:-1]
                path = new
                detours += 1
                detoured.add(i)
        segs.extend(zip(path[:-1], path[1:], strict=True))
        segs.append((passes[i][0], passes[i][2]))
        segs.append((passes[i + 1][0], passes[i + 1][2]))
        pts_scanned.extend([*path, passes[i][0], passes[i + 1][2]])
    progress("route", 0.7, "untangling")
    # inside-out by steps, then by tunnel distance (fans), then outside-in (a rung crossing one outside it)
    step_of = np.zeros(t, dtype=np.int64)
    step_of[areas.visit_point] = areas.visit_step
    # a zig-zag's rungs nest step by step from the apex outward, whichever end the lacing enters at
    nest = sorted(range(n_conn), key=lambda i: (int(max(step_of[visits[i][0]], step_of[visits[i + 1][0]])),
                                                 int(min(step_of[visits[i][0]], step_of[visits[i + 1][0]]))))
    pieces, walled = _untangle_and_trade(
        ends, pieces, conn_area, fixed, [v[2] for v in visits], (nest, order_conn, nest[::-1]),
        tight, loose, necked, cuts, patch, lambda q: in_opening(q) and not in_skirt(q), in_skirt, cancel,
    )
    turned = _turn_twisted_corners(ends, pieces, passes, visits, conn_area, fixed, ms, (tight, loose), cuts, patch, cancel)
    for i in turned:
        passes[i] = passes[i][::-1]
        visits[i] = (visits[i][0], -visits[i][1], visits[i][2])
        sign[visits[i][0]] = visits[i][1]
        walled |= {i - 1, i}
    in_open |= walled
    detoured -= walled
    for i in walled:
        reasons.pop(i, None)
    pieces = _share_grazed_bends(passes, pieces)
    progress("route", 0.8, "figures")

    # assemble the polyline
    xy: list[np.ndarray] = []
    stitch: list[bool] = []
    tun: list[int] = []
    kind: list[int] = []
    run_area: list[int] = []
    seg_own: list[set[int]] = []
    for i, (e, c, x) in enumerate(passes):
        p = visits[i][0]
        after = conn_area[i] if i < len(pieces) else TRANSIT
        xy += [e, c, x]
        stitch += [True, False, True]
        tun += [-1, p, -1]
        kind += [VERTEX_PASS_END, VERTEX_TUNNEL, VERTEX_PASS_END]
        run_area += [visits[i][2], visits[i][2], after]
        seg_own += [{p}, {p}]
        if i < len(pieces):
            for w in pieces[i]:
                xy.append(w)
                stitch.append(True)
                tun.append(-1)
                kind.append(VERTEX_OPENING if i in in_open else VERTEX_DETOUR if i in detoured else VERTEX_SKIRT)
                run_area.append(after)
            seg_own += [{p, visits[i + 1][0]}] * (len(pieces[i]) + 1)
    lac = np.array(xy, dtype=np.float64).reshape(-1, 2)
    mask = np.array(stitch, dtype=bool)
    tunnel_of = np.array(tun, dtype=np.int64)

    # figures
    stitch_pts = lac[mask]
    skirt_viol = int(sum(skirt.contains(q).any() for q in stitch_pts))
    extra = 0
    for k in range(len(lac) - 1):
        h = foot.hits(lac[k], lac[k + 1])
        extra += int(sum(1 for j in np.flatnonzero(h) if j not in seg_own[k]))
    overlaps = _tunnel_overlaps(foot)
    cx = polyline_crossings(lac) if len(lac) >= 4 else []
    seg_conn = _segment_connection(len(passes), pieces)
    crossing_xy, crossing_reason = [], []
    for i, j, where in cx:
        ci, cj = seg_conn[i], seg_conn[j]
        ai, aj = (int(run_area[k]) for k in (i, j))
        if ai != aj or ai < 0:
            why = BETWEEN_AREAS
        else:
            why = next((reasons[c] for c in (ci, cj) if c in reasons), None) or _in_area_reason((ci, cj), through, in_open)
        crossing_xy.append(where)
        crossing_reason.append(why)
    length = float(np.linalg.norm(np.diff(lac, axis=0), axis=1).sum()) if len(lac) > 1 else 0.0
    centres = np.flatnonzero(tunnel_of >= 0)
    if len(centres) >= 2:
        inner = lac[centres[0] : centres[-1] + 1]
        l2d = float(np.linalg.norm(np.diff(inner, axis=0), axis=1).sum())
        x3 = ms.point_xyz[tunnel_of[centres]] * float(layout.scale_mm_per_unit)
        l3d = float(np.linalg.norm(np.diff(x3, axis=0), axis=1).sum())
        pull = max(0.0, l2d - l3d)
    else:
        pull = 0.0
    visited = np.zeros(t, dtype=bool)
    visited[[p for p, _, _ in visits]] = True
    laced_sets = np.ones(ms.n_sets, dtype=bool)
    for p in np.flatnonzero(~visited):
        laced_sets[ms.point_set[p]] = False
    laced, total, max_gap = seam_closure(ms, laced_sets)
    dir_viol = direction_violations(ms, sign)
    progress("route", 1.0, "done")
    return Route(
        lacing_xy=freeze(lac),
        lacing_stitch=freeze(mask),
        lacing_tunnel=freeze(tunnel_of),
        lacing_kind=freeze(np.array(kind, dtype=np.int64)),
        lacing_area=freeze(np.array(run_area, dtype=np.int64)),
        tunnel_xy=freeze(np.array(t_xy)),
        tunnel_across=freeze(np.array(t_across)),
        tunnel_along=freeze(np.array(t_along)),
        tunnel_sign=freeze(sign),
        tunnel_set=freeze(np.array(ms.point_set)),
        tunnel_point=freeze(np.arange(t, dtype=np.int64)),
        tunnel_order=freeze(np.array([p for p, _, _ in visits], dtype=np.int64)),
        crossing_xy=freeze(np.array(crossing_xy, dtype=np.float64).reshape(-1, 2)),
        crossing_reason=tuple(crossing_reason),
        skirt_violations=skirt_viol,
        extra_tunnel_passes=int(extra),
        tunnel_overlaps=int(overlaps),
        direction_violations=int(dir_viol),
        detours=int(detours),
        unrouted=int(unrouted),
        lacing_length_mm=length,
        pull_distance_mm=float(pull),
        seams_laced_fraction=float(laced / total) if total > 0 else 1.0,
        max_laced_gap_mm=float(max_gap),
        merge_sets_unlaced=int((~laced_sets).sum()),
    )


def _lay_passes(visits, t_xy, t_along, t_across, geo: TunnelGeometry, skirt: Boxes, foot: Boxes, clearance, cancel: CancelToken):
    """Each visited tunnel's pass (entry stitch, point under the tunnel, exit stitch), in lacing order.

    Each pass is chosen by :func:`pass_ends` with the passes laid before it
    as walls where it can be (both ends in the opening), crossing none of
    them and, where that moves its ends no more than a tunnel's length,
    ``PASS_CLEAR_MM`` clear of them (moved further, an end runs past its
    neighbour into the rungs); else by the plain rule. A tunnel with no
    pass at all gets the straight one along it.
    """
    passes = []
    laid: list[tuple[np.ndarray, np.ndarray]] = []  # the passes' floats so far
    for p, sgn, _ in visits:
        cancel.check()
        line = t_xy[p] + t_across[p] * geo.pass_offset_mm
        args = (line, sgn * t_along[p], t_across[p], geo.reach_mm, geo.half_length_mm,
                geo.pass_offset_mm - FACE_CLEARANCE_MM, skirt, foot, p, clearance)
        ends = None
        if laid:
            walls = Segments(*np.array(laid).transpose(1, 0, 2))
            ends, clear = pass_ends(*args, walls=walls), pass_ends(*args, walls=walls, wall_clear_mm=PASS_CLEAR_MM)
            if clear is not None and (ends is None or np.hypot(*np.subtract(clear, ends).T).max() <= 2.0 * geo.half_length_mm):
                ends = clear
        if ends is None:
            ends = pass_ends(*args)
        if ends is None:
            ends = straight_pass(line, sgn * t_along[p], geo.reach_mm)
        passes.append((ends[0], line, ends[1]))
        laid += pass_floats(ends[0], line, ends[1])
    return passes


def area_arcs(areas: LacingAreas, ms: MergeSets, total: float) -> np.ndarray:
    """(a, 2) float64: the contour arc each area spans, as (start, length) in mm of contour arc.

    An area's points, read along the contour, span one arc: from the
    farthest point of its backward side, through the apex (between its
    first step's two points), to the farthest point of its forward side.
    """
    out = np.zeros((areas.n_areas, 2))
    for ai in range(areas.n_areas):
        sel = np.flatnonzero(areas.visit_area == ai)
        first = sel[areas.visit_step[sel] == areas.visit_step[sel].min()]
        back = areas.visit_point[first[areas.visit_side[first] == -1]]
        fwd = areas.visit_point[first[areas.visit_side[first] == 1]]
        if not len(back) or not len(fwd):
            out[ai] = (0.0, total)
            continue
        a0, a1 = float(ms.point_arc[back[0]]), float(ms.point_arc[fwd[0]])
        apex = (a0 + ((a1 - a0) % total) / 2) % total
        rel = (ms.point_arc[areas.visit_point[sel]] - apex) % total
        side = areas.visit_side[sel]
        f_far = float(rel[side == 1].max()) if (side == 1).any() else 0.0
        b_far = float((total - rel[side == -1]).max()) if (side == -1).any() else 0.0
        out[ai] = ((apex - b_far) % total, min(total, b_far + f_far))
    return out


def area_cuts(areas: LacingAreas, ms: MergeSets, contour: np.ndarray) -> tuple[dict[int, tuple], tuple | None]:
    """Cuts from the sheet out past the hoop's field that the lacing's paths must not cross.

    The opening round the sheet is a ring; a cut makes it a disc, in which
    shortest paths whose ends do not interleave along the contour never
    cross. The areas' arcs (:func:`area_arcs`) nest like the entries of the
    contour word they were zipped from, and a zig-zag's rungs nest one in
    the next, so rungs that keep to their arc's side of the sheet cross
    nowhere. A cut is a ray out of the sheet from a convex hull corner of
    the contour, straight away from the contour's centroid, so it leaves the
    sheet for good. Where a hull corner lies outside every arc, one cut
    serves every area (and the transits, second result); otherwise each
    outermost area gets a cut outside its arc (nearest the middle of the
    rest of the contour) and the areas nested in it share it.

    Returns
    -------
    cuts : dict
        Area -> (start, end) of its cut, both (2,) float64; areas without one left out.
    common : tuple or None
        The cut shared by all, if there is one.
    """
    from shapely.geometry import MultiPoint, Polygon

    if len(contour) < 3 or areas.n_areas == 0:
        return {}, None
    seg = np.hypot(*np.diff(np.vstack([contour, contour[:1]]), axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    total = float(seg.sum())
    ring = np.asarray(MultiPoint([tuple(q) for q in contour]).convex_hull.exterior.coords)[:-1]
    hull = np.array([int(np.argmin(np.hypot(*(contour - q).T))) for q in ring], dtype=np.int64)
    centre = np.asarray(Polygon(contour).buffer(0).centroid.coords[0])
    reach = 4.0 * float(np.ptp(contour, axis=0).max()) + 1000.0
    spans = area_arcs(areas, ms, total)

    def ray(k: int) -> tuple[np.ndarray, np.ndarray]:
        v = contour[hull[k]]
        d = (v - centre) / max(float(np.hypot(*(v - centre))), 1e-9)
        return v - 0.5 * d, v + reach * d

    # which arcs each hull corner lies inside
    rel = (arc[hull][:, None] - spans[:, 0][None]) % total
    inside = (rel > 0) & (rel < spans[:, 1][None])
    free = np.flatnonzero(~inside.any(axis=1))
    if len(free):
        h = arc[hull[free]][:, None]
        gap = np.minimum((spans[:, 0][None] - h) % total, (h - spans[:, 0][None] - spans[:, 1][None]) % total).min(axis=1)
        common = ray(int(free[np.argmax(gap)]))
        return {ai: common for ai in range(areas.n_areas)}, common
    cuts: dict[int, tuple] = {}
    for ai in range(areas.n_areas):
        holds = (spans[ai, 0] - spans[:, 0]) % total + spans[ai, 1] <= spans[:, 1] + 1e-6
        top = int(np.flatnonzero(holds)[np.argmax(spans[holds, 1])])
        out = np.flatnonzero(~inside[:, top])
        if not len(out):
            continue
        h_rel = (arc[hull[out]] - spans[top, 0] - spans[top, 1]) % total
        cuts[ai] = ray(int(out[np.argmin(np.abs(h_rel - (total - spans[top, 1]) / 2))]))
    return cuts, None


FIELD_MARGIN_MM = 1.0
"""The lacing stays this far inside the hoop's field."""


def _field(patch, hoop):
    """The hoop's field, shrunk by ``FIELD_MARGIN_MM``, centred on the patch (the export centres the design)."""
    from shapely.geometry import box

    (x0, y0, x1, y1), m = patch.bounds, FIELD_MARGIN_MM
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    hw, hh = hoop.width_mm / 2 - m, hoop.height_mm / 2 - m
    return box(cx - hw, cy - hh, cx + hw, cy + hh)


CROSSING_COST_MM = 50.0
"""What one crossing costs when a connection's path is chosen, in mm of string."""

SHEET_COST = 3.0
"""Extra cost of each mm of a transit's string on the sheet when its path is chosen (on top of its length)."""

TRANSIT_NECK_MM = 40.0
"""Where the sheet is narrower than this, a transit's path may cross it (at ``SHEET_COST``)."""

SHEET_COST_IN_AREA = 25.0
"""The same for a connection inside a lacing area: a rung on the sheet cannot shorten, so its seam stays open."""


def _sheet_cost(area: int) -> float:
    """What each mm on the sheet adds to a connection's cost: ``SHEET_COST_IN_AREA`` inside an area, else ``SHEET_COST``."""
    return SHEET_COST if area < 0 else SHEET_COST_IN_AREA


def _choose_paths(ends, options, conn_area: list[int], fixed: np.ndarray, patch, cancel: CancelToken, rounds: int = 3) -> list[int]:
    """Which of its candidate paths each connection takes.

    A path costs its length, plus :func:`_sheet_cost` per mm of it on the sheet,
    plus ``CROSSING_COST_MM`` per crossing with the rest of the lacing (the
    passes ``fixed`` and the other connections' current paths). Starting
    from the cheapest path of each connection alone, each connection in turn
    takes its cheapest path against the others' current ones, for a few
    rounds or until nothing changes.
    """
    legs = [[np.array([a, *w, b]) for w in opts] for (a, b), opts in zip(ends, options, strict=True)]
    alone = [[_alone_cost(p, patch, area) for p in ps] for ps, area in zip(legs, conn_area, strict=True)]
    choice = [int(np.argmin(c)) if c else -1 for c in alone]
    fixed_a, fixed_b = fixed[:, 0], fixed[:, 1]
    for _ in range(rounds):
        changed = False
        cur_a = [legs[i][c][:-1] if c >= 0 else np.zeros((0, 2)) for i, c in enumerate(choice)]
        cur_b = [legs[i][c][1:] if c >= 0 else np.zeros((0, 2)) for i, c in enumerate(choice)]
        for i in range(len(legs)):
            if len(legs[i]) < 2:
                continue
            cancel.check()
            oa = np.vstack([fixed_a, *cur_a[:i], *cur_a[i + 1 :]])
            ob = np.vstack([fixed_b, *cur_b[:i], *cur_b[i + 1 :]])
            cost = [alone[i][k] + CROSSING_COST_MM * _crossings(path, oa, ob) for k, path in enumerate(legs[i])]
            best = int(np.argmin(cost))
            if best != choice[i]:
                choice[i], changed = best, True
                cur_a[i], cur_b[i] = legs[i][best][:-1], legs[i][best][1:]
        if not changed:
            break
    return choice


def _alone_cost(path: np.ndarray, patch, area: int) -> float:
    """A path's (k, 2) cost on its own: its length plus :func:`_sheet_cost` per mm of it on the sheet."""
    import shapely

    return polyline_length(path) + _sheet_cost(area) * float(shapely.intersection(shapely.linestrings(path), patch).length)


def _crossings(path: np.ndarray, others_a: np.ndarray, others_b: np.ndarray) -> int:
    """How often a path (k, 2) crosses the segments ``others_a``-``others_b``."""
    return sum(int(segments_cross(p, q, others_a, others_b).sum()) for p, q in zip(path[:-1], path[1:], strict=True))


def _path_cost(path: np.ndarray, others_a: np.ndarray, others_b: np.ndarray, patch, area: int) -> float:
    """What a connection's path (k, 2) costs against the rest of the lacing (segments ``others_a``-``others_b``).

    :func:`_alone_cost` plus ``CROSSING_COST_MM`` per crossing: the measure
    :func:`_choose_paths` uses.
    """
    return _alone_cost(path, patch, area) + CROSSING_COST_MM * _crossings(path, others_a, others_b)


def pass_segments(passes) -> np.ndarray:
    """(2 p, 2, 2): the two segments of each pass (entry stitch to the point under the tunnel, and on to the exit)."""
    return np.array([[e, c, c, x] for e, c, x in passes]).reshape(-1, 2, 2)


def _untangle_and_trade(ends, pieces, conn_area, fixed, pass_area, orders, tight, loose, necked, cuts, patch, usable, in_skirt, cancel):
    """Each connection's bends after rounds of untangling (:func:`_untangle`) and trading double crossings.

    Each round untangles in each of ``orders``, routes every connection
    that crosses the rest of the lacing round all of it (:func:`_round_all`:
    rungs through the ``tight`` and ``loose`` openings, transits through
    the ``necked`` one too, which lets them hop over narrow parts of the
    sheet), untangles once more with the connections still crossing in
    their area last (each rerouted round all the rest of its area), then
    trades (:func:`embroform.lacing.uncross.swap_double_crossings`;
    ``usable``: whether a point may be a stitch). A trade moves stretches,
    after which a reroute may clear more; rounds stop when one changes no
    path, at most ``UNTANGLE_ROUNDS``. ``fixed`` holds the passes' segments
    (:func:`pass_segments`), ``pass_area`` each pass's area. Returns
    ``(pieces, walled)`` as :func:`_untangle` does, over all the rounds.
    """
    fixed_area = [a for a in pass_area for _ in (0, 1)]

    def through(area: int) -> tuple[OpeningPaths, ...]:
        return (tight, loose) if area >= 0 else (tight, loose, necked)

    walled: set[int] = set()
    tried: dict = {}

    def paths_of(pieces) -> list[np.ndarray]:
        return [np.array([a, *w, b]) for (a, b), w in zip(ends, pieces, strict=True)]

    for _ in range(UNTANGLE_ROUNDS):
        before = paths_of(pieces)
        for order in orders:
            pieces, more = _untangle(ends, pieces, conn_area, fixed, order, tight, loose, cuts, patch, in_skirt, cancel, tried)
            walled |= more
        pieces, more = _round_all(ends, pieces, conn_area, fixed, range(len(pieces)), through, cuts, patch, cancel)
        walled |= more
        crossing = in_area_crossers(paths_of(pieces), conn_area, fixed, fixed_area)
        if crossing:
            last = [i for i in orders[0] if i not in crossing] + [i for i in orders[0] if i in crossing]
            pieces, more = _untangle(ends, pieces, conn_area, fixed, last, tight, loose, cuts, patch, in_skirt, cancel, tried)
            walled |= more
            crossing = sorted(in_area_crossers(paths_of(pieces), conn_area, fixed, fixed_area))
            pieces, more = _round_all(ends, pieces, conn_area, fixed, crossing, through, cuts, patch, cancel)
            walled |= more
        paths, _ = swap_double_crossings(paths_of(pieces), conn_area, fixed, fixed_area, usable, cancel)
        pieces = [list(p[1:-1]) for p in paths]
        if _same(before, paths):
            break
    return pieces, walled


def _turn_twisted_corners(ends, pieces, passes, visits, conn_area, fixed, ms: MergeSets, openings, cuts, patch, cancel: CancelToken) -> list[int]:
    """The passes through corner tunnels to run the other way, the rungs in and out (``ends``, ``pieces``) already rerouted for it.

    A corner tunnel ends two boundaries, so no seam chain gives its
    direction (:func:`direction_violations` does not count it); where the
    contour turns at it, the area's side order can send the string in at
    the end nearer the next tunnel and out at the end nearer the last, and
    the rungs in and out cross. Where they do, both are rerouted to the
    swapped ends (:func:`_turned_rungs`) and the swap is made where the two
    cost less so. ``ends`` and ``pieces`` are changed in place; the caller
    turns the passes.
    """
    turned: list[int] = []
    for i in range(1, len(passes) - 1):
        area = conn_area[i - 1]
        if area < 0 or conn_area[i] != area or ms.set_kind[ms.point_set[visits[i][0]]] != KIND_CORNER:
            continue
        cancel.check()
        came, goes = _path(ends, pieces, i - 1), _path(ends, pieces, i)
        if not legs_cross_any(came[:-1], came[1:], goes[:-1], goes[1:]).any():
            continue
        oa, ob, rest = _rest_of_lacing(ends, pieces, (i - 1, i), fixed)
        bends = np.vstack([np.zeros((0, 2)), *rest])
        new_ends = ((ends[i - 1][0], passes[i][2]), (passes[i][0], ends[i][1]))
        new = _turned_rungs(came, goes, (oa, ob), bends, new_ends, openings, cuts.get(area), patch, area, cancel)
        if new is not None:
            ends[i - 1], ends[i] = new_ends
            pieces[i - 1], pieces[i] = new
            turned.append(i)
    return turned


def _turned_rungs(came, goes, rest, bends, new_ends, openings, cut, patch, area: int, cancel: CancelToken):
    """The bends of the two rungs between ``new_ends``, if they cost less than ``came`` and ``goes`` (:func:`_path_cost`), else None.

    Each is routed through each of ``openings`` round all the rest of the
    lacing (``rest``: its segments' starts and ends; ``bends``: further
    places to bend), the first found a wall for the second; the cheaper
    pair of paths is taken.
    """
    def walls(*paths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.vstack([rest[0], *(q[:-1] for q in paths)]), np.vstack([rest[1], *(q[1:] for q in paths)])

    def pair_cost(a: np.ndarray, b: np.ndarray) -> float:
        return _path_cost(a, *walls(b), patch, area) + _path_cost(b, *walls(a), patch, area)

    best, best_cost = None, pair_cost(came, goes) - 1e-9
    for opening in openings:
        extra = bends[opening.in_opening_all(bends)]
        first = opening.path(*new_ends[0], cancel, cut, walls(), extra)
        if first is None:
            continue
        p1 = np.array([new_ends[0][0], *first, new_ends[0][1]])
        second = opening.path(*new_ends[1], cancel, cut, walls(p1), extra)
        if second is None:
            continue
        cost = pair_cost(p1, np.array([new_ends[1][0], *second, new_ends[1][1]]))
        if cost < best_cost:
            best, best_cost = (first, second), cost
    return best


def _cheaper(cur: np.ndarray, new, oa: np.ndarray, ob: np.ndarray, patch, area: int, now: float) -> np.ndarray | None:
    """The path with bends ``new`` (None: no path) between the ends of ``cur``, if it costs less than ``now`` (:func:`_path_cost`), else None."""
    if new is None:
        return None
    cand = np.array([cur[0], *new, cur[-1]])
    return cand if _path_cost(cand, oa, ob, patch, area) < now - 1e-9 else None


def _path(ends, pieces, i: int) -> np.ndarray:
    """Connection ``i``'s path: its two ends with its bends between."""
    return np.array([ends[i][0], *pieces[i], ends[i][1]])


def _rest_of_lacing(ends, pieces, skip: tuple[int, ...], fixed: np.ndarray) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The lacing but the connections ``skip``: its segments' starts and ends, the passes' (``fixed``) first, and the other paths (:func:`_path`)."""
    rest = [_path(ends, pieces, j) for j in range(len(pieces)) if j not in skip]
    return np.vstack([fixed[:, 0], *(r[:-1] for r in rest)]), np.vstack([fixed[:, 1], *(r[1:] for r in rest)]), rest


def _round_all(ends, pieces, conn_area, fixed, which, openings, cuts, patch, cancel: CancelToken):
    """The connections ``which`` that cross the rest of the lacing, each routed round all of it where that costs less.

    For each, the shortest path through each opening of ``openings(area)``
    (on its area's side of the area's cut), with every other connection and
    every pass (``fixed``) as walls and their bends as further places to
    bend, so it crosses none of them. The cheapest replaces the connection's
    path where :func:`_path_cost` is lower. Returns ``(pieces, walled)`` as
    :func:`_untangle` does.
    """
    pieces = list(pieces)
    walled: set[int] = set()
    for i in which:
        cancel.check()
        cur = _path(ends, pieces, i)
        oa, ob, rest = _rest_of_lacing(ends, pieces, (i,), fixed)
        if not legs_cross_any(cur[:-1], cur[1:], oa, ob).any():
            continue
        area = conn_area[i]
        now = _path_cost(cur, oa, ob, patch, area)
        bends = np.vstack(rest)
        for opening in openings(area):
            extra = bends[opening.in_opening_all(bends)]
            new = opening.path(cur[0], cur[-1], cancel, cuts.get(area), (oa, ob), extra, limit=now)
            cand = _cheaper(cur, new, oa, ob, patch, area, now)
            if cand is not None:
                pieces[i] = new
                walled.add(i)
                now = _path_cost(cand, oa, ob, patch, area)
    return pieces, walled


def _untangle(
    ends, pieces, conn_area, fixed, order, tight: OpeningPaths, loose: OpeningPaths, cuts, patch, in_skirt, cancel: CancelToken,
    tried: dict | None = None,
):
    """Each area's connections, inside-out, routed round the lacing of the area laid before them where they cross it.

    The paper's detour (section 3.3.3) moves a crossing float outward, away
    from the patch, beyond the lacing it crosses. Here that is a shortest
    path through the ``tight`` opening (else the ``loose`` one, with the
    passes, ``fixed`` (m, 2, 2), as walls too) on the area's side of its
    cut, with the area's connections already scanned (in ``order``, the
    inner ones first) as walls and their bends and end stitches as further
    places to bend: it passes outside them, so it crosses none of them, and
    lies off the sheet. A connection is rerouted where it crosses the
    scanned ones or a pass. It takes the new path where that costs less
    (:func:`_path_cost`, crossings with all the rest of the lacing counted),
    so a connection never trades one crossing for more elsewhere. ``tried``
    keeps the paths looked for, by what they were asked with, across calls.

    Returns
    -------
    pieces : list
        Each connection's bends.
    walled : set of int
        The connections rerouted.
    """
    pieces = list(pieces)
    walled: set[int] = set()
    tried = {} if tried is None else tried

    by_area: dict[int, list[int]] = {}
    for i in order:
        if conn_area[i] >= 0:
            by_area.setdefault(conn_area[i], []).append(i)
    for area, conns in by_area.items():
        wall_a: list[np.ndarray] = []
        wall_b: list[np.ndarray] = []
        bends: list[np.ndarray] = []
        usable: tuple[list[bool], list[bool]] = ([], [])  # which bends each opening may bend at, as far as tested
        for i in conns:
            cancel.check()
            cur = _path(ends, pieces, i)
            walls = (np.array([*fixed[:, 0], *wall_a]), np.array([*fixed[:, 1], *wall_b]))
            if legs_cross_any(cur[:-1], cur[1:], *walls).any():
                oa, ob, _ = _rest_of_lacing(ends, pieces, (i,), fixed)
                now = _path_cost(cur, oa, ob, patch, area)
                for opening, more, ok in ((tight, None, usable[0]), (loose, fixed, usable[1])):
                    ok += [opening.in_opening(q) and not in_skirt(q) for q in bends[len(ok) :]]
                    extra = [q for q, u in zip(bends, ok, strict=True) if u]
                    wa, wb = np.array(wall_a).reshape(-1, 2), np.array(wall_b).reshape(-1, 2)
                    if more is not None:
                        wa, wb = np.vstack([wa, more[:, 0]]), np.vstack([wb, more[:, 1]])
                    key = hash((i, id(opening), cur.tobytes(), wa.tobytes(), wb.tobytes(), np.array(extra).tobytes(), now))
                    if key not in tried:  # a later sweep asks the same again where nothing near it changed
                        tried[key] = opening.path(cur[0], cur[-1], cancel, cuts.get(area), (wa, wb), extra, limit=now)
                    new = tried[key]
                    cand = _cheaper(cur, new, oa, ob, patch, area, now)
                    if cand is not None:
                        pieces[i] = new
                        walled.add(i)
                        cur = cand
                        break
            wall_a += list(cur[:-1])
            wall_b += list(cur[1:])
            bends += list(cur)
    return pieces, walled


def _clean_ladders(conn_area: list[int], rungs, ends, passes) -> set[int]:
    """Areas whose rungs all have a path through the tight opening and, with their passes, cross nowhere.

    ``rungs`` holds each connection's path through the tight opening (None
    where there is none). A clean area's rungs take those paths as they
    are; the other areas' rungs are chosen one by one against the rest of
    the lacing (:func:`_choose_paths`).
    """
    by_area: dict[int, list[int]] = {}
    for i, area in enumerate(conn_area):
        if area >= 0:
            by_area.setdefault(area, []).append(i)
    clean = set()
    for area, conns in by_area.items():
        if any(rungs[i] is None for i in conns):
            continue
        line = [passes[conns[0]][0], passes[conns[0]][1]]
        for i in conns:
            line += [ends[i][0], *rungs[i], ends[i][1], passes[i + 1][1]]
        line.append(passes[conns[-1] + 1][2])
        if not polyline_crossings(np.array(line)):
            clean.add(area)
    return clean


def _in_area_reason(conns: tuple[int, int], paths, in_open: set[int]) -> str:
    """Why two floats of one area cross: the cause, for the crossing list.

    ``conns`` are the two floats' connections (-1 for a pass), ``paths``
    each connection's paths through the opening (none where no path reaches
    its ends), ``in_open`` the connections that took one.
    """
    real = [c for c in conns if c >= 0]
    if any(not paths[c] for c in real):
        return "inside one area: a rung whose end no path through the opening reaches (a slit the grown sheet closes)"
    if any(c not in in_open for c in real):
        return "inside one area: a rung that took the straight connection, which cost less than going round"
    return "inside one area: rungs through the opening that still cross (the zig-zag is no clean ladder)"


def _same(a: list[np.ndarray], b: list[np.ndarray]) -> bool:
    """Whether two lists of bends are the same path."""
    return len(a) == len(b) and all(np.shape(p) == np.shape(q) and np.allclose(p, q) for p, q in zip(a, b, strict=True))


def _segment_connection(n_passes: int, pieces: list[list[np.ndarray]]) -> list[int]:
    """For each polyline segment, the connection index it belongs to (-1 inside a pass)."""
    out: list[int] = []
    for i in range(n_passes):
        out += [-1, -1]
        if i < len(pieces):
            out += [i] * (len(pieces[i]) + 1)
    return out


def _path_crosses(path: list[np.ndarray], segs: list[tuple[np.ndarray, np.ndarray]]) -> bool:
    a = np.array([s[0] for s in segs])
    b = np.array([s[1] for s in segs])
    return any(segments_cross(p, q, a, b).any() for p, q in zip(path[:-1], path[1:], strict=True))


UNTANGLE_ROUNDS = 4
"""At most this many rounds of untangling, each followed by trading the stretches between double crossings
(on the five benchmark meshes a round changes nothing after the third)."""

GRAZE_MM = 0.1
"""A leg passing this close to another connection's bend bends there too (the files' grid is 0.1 mm)."""


def _share_grazed_bends(passes, pieces: list[list[np.ndarray]]) -> list[list[np.ndarray]]:
    """Each connection's bends, with every other stitch point that one of its legs grazes added in order.

    Paths through the opening run tangent past the corners that other paths
    bend at, and past the stitch beside a neighbouring tunnel; on the files'
    0.1 mm grid such a touch may become a crossing. Bending at the shared
    point makes the two floats meet at one stitch point instead.
    """
    allb = np.unique(np.vstack([np.array(p).reshape(-1, 2) for p in pieces] + [np.array([p[0], p[2]]) for p in passes]), axis=0)
    out = []
    for i, piece in enumerate(pieces):
        pts = [passes[i][2], *piece, passes[i + 1][0]]
        new = []
        for a, b in zip(pts[:-1], pts[1:], strict=True):
            d = b - a
            ll = float(d @ d)
            if ll > 1e-12:
                t = np.clip(((allb - a) @ d) / ll, 0.0, 1.0)
                gap = np.hypot(*(allb - a - t[:, None] * d).T)
                k = np.flatnonzero((gap < GRAZE_MM) & (t * np.sqrt(ll) > GRAZE_MM) & ((1 - t) * np.sqrt(ll) > GRAZE_MM))
                new += [allb[j] for j in k[np.argsort(t[k])]]
            new.append(b)
        out.append(new[:-1])
    return out


def _escaped(a, b, ways, foot: Boxes, own: tuple[int, ...], in_skirt, cancel: CancelToken) -> list[np.ndarray] | None:
    """Bends of a connection whose ends no path through the opening reaches: out into the opening beside each end.

    Each end steps straight to the nearest point of the opening (of the
    first of ``ways``, :class:`OpeningPaths`, that reaches both and joins
    them), and a path through the opening joins the two; every bend lies in
    the opening and outside every skirt box, and the steps cross no
    footprint but the ``own`` tunnels'. None if no way does.
    """
    others = _other_feet(foot, own)
    for op in ways:
        a2, b2 = op.escape(a), op.escape(b)
        if in_skirt(a2) or in_skirt(b2) or (foot.hits(a, a2) & others).any() or (foot.hits(b2, b) & others).any():
            continue
        mid = op.path(a2, b2, cancel)
        if mid is not None:
            first = [] if np.allclose(a2, a) else [a2]
            last = [] if np.allclose(b2, b) else [b2]
            return [*first, *mid, *last]
    return None


HOP_TRIES = 40
"""How many corners of the opening, cheapest first, are tried as the far end of a hop over the sheet."""


def _hopped(a, b, opening: OpeningPaths, foot: Boxes, own: tuple[int, ...], cancel: CancelToken) -> list[np.ndarray] | None:
    """Bends of a connection with one end walled in: one straight hop over the sheet, then a path through the opening.

    Where tunnels wall in the part of the opening round one end (a narrow
    pocket), the string still leaves with no stitch on the sheet: one
    straight float from that end over the sheet to a corner of the opening
    that a path to the other end reaches. The hop crosses no footprint but
    the ``own`` tunnels'. Corners are tried by the lower bound of the cost
    (``SHEET_COST`` per mm of hop on top of its length, plus the straight
    distance on), the first ``HOP_TRIES``; the cheapest found is taken.
    None if neither end can hop.
    """
    others = _other_feet(foot, own)
    from_a, from_b = opening.reached(a), opening.reached(b)
    best, best_cost = None, np.inf
    for walled, other, inner, outer in ((a, b, from_a, from_b), (b, a, from_b, from_a)):
        corners = opening.nodes[outer & ~inner]
        hop = np.hypot(*(corners - walled).T)
        bound = (1.0 + SHEET_COST) * hop + np.hypot(*(corners - other).T)
        for k in np.argsort(bound, kind="stable")[:HOP_TRIES]:
            if bound[k] >= best_cost:
                break
            c = corners[k]
            if (foot.hits(walled, c) & others).any():
                continue
            mid = opening.path(c, other, cancel)
            if mid is None:
                continue
            cost = (1.0 + SHEET_COST) * hop[k] + polyline_length(np.array([c, *mid, other]))
            if cost < best_cost:
                best_cost, best = cost, [c, *mid] if walled is a else [*mid[::-1], c]
    return best


def _other_feet(foot: Boxes, own: tuple[int, ...]) -> np.ndarray:
    """(t,) bool: every tunnel's footprint but the ``own`` ones' (those a connection may cross)."""
    others = np.ones(len(foot.c), dtype=bool)
    others[list(own)] = False
    return others


def _around_all(
    path: list[np.ndarray], foot: Boxes, skirt: Boxes, cancel: CancelToken, own: tuple[int, ...], usable=None
) -> list[np.ndarray] | None:
    """Route every leg of a path around the tunnel footprints (None if a leg cannot be).

    ``usable`` restricts the corner waypoints as in :func:`_shortest_around`.
    """
    out = [path[0]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        way = _shortest_around(a, b, foot, skirt, cancel, own, usable)
        if way is None:
            return None
        out += [*way, b]
    return out


def _detour(path, segs, off: float, apex: np.ndarray, patch_p, skirt: Boxes, Point) -> list[np.ndarray] | str:
    """The connection detoured beyond the scanned lacing it crosses, away from the patch.

    "Away from the patch" is the side of the connection facing away from
    its area's apex (where the two boundaries meet): the scanned lacing lies
    between the connection and the apex. The stitch points of every scanned
    segment crossing the connection that lie on the far side are projected
    onto it; the detour's stitch points sit ``off`` beyond them along the
    projection direction (the upper hull of them, so the detour is convex).
    This repeats while the detour still crosses (at most a few rounds).
    Returns the detoured path, or why there is none.
    """
    p, q = path[0], path[-1]
    d = q - p
    length = float(np.linalg.norm(d))
    if length < 1e-9 or not segs:
        return "the connection has no length"
    u = d / length
    nrm = np.array([-u[1], u[0]])
    away = -nrm if float((apex - p) @ nrm) > 0 else nrm
    a = np.array([sg[0] for sg in segs])
    b = np.array([sg[1] for sg in segs])
    chosen = np.zeros((0, 2))
    cur = list(path)
    for _ in range(DETOUR_ROUNDS):
        hit = np.zeros(len(a), dtype=bool)
        for x, y in zip(cur[:-1], cur[1:], strict=True):
            hit |= segments_cross(x, y, a, b)
        if not hit.any():
            return cur
        chosen = np.vstack([chosen, a[hit], b[hit]])
        rel = chosen - p
        tau, h = rel @ u, rel @ away
        sel = (tau > 0.0) & (tau < length) & (h > -1e-9)
        if not sel.any():
            return "the lacing it crosses reaches past its ends, so no detour beside it clears the crossing"
        pts = np.vstack([[0.0, 0.0], np.stack([tau[sel], h[sel]], axis=1), [length, 0.0]])
        pts = pts[np.argsort(pts[:, 0], kind="stable")]
        out = [p]
        for k in _upper_hull(pts)[1:-1]:
            tt, hh = pts[k]
            w = p + tt * u + (hh + off) * away
            for _ in range(12):
                if not skirt.contains(w).any():
                    break
                w = w + off * away
            fault = _detour_point_fault([w], patch_p, skirt, Point)
            if fault:
                return fault
            out.append(w)
        out.append(q)
        cur = out
    return f"the detour still crosses after {DETOUR_ROUNDS} rounds"


def _detour_point_fault(points: list[np.ndarray], patch_p, skirt: Boxes, Point) -> str | None:
    """Why a detour's stitch points (each (2,) float64) cannot be used, or None if they all can.

    Every stitch point of a detour, including the corners added to route it
    around the tunnels, must lie off the patch and outside every skirt box.
    """
    for w in points:
        if patch_p.contains(Point(*w)):
            return "a detour stitch point would fall on the patch"
        if skirt.contains(w).any():
            return "a detour stitch point would fall in a tunnel's skirt box"
    return None


def _tunnel_overlaps(foot: Boxes) -> int:
    """Pairs of tunnel footprints that overlap (tested by corner containment and edges)."""
    count = 0
    for i in range(len(foot.c)):
        near = np.flatnonzero(np.linalg.norm(foot.c - foot.c[i], axis=1) < 10.0)
        ci = foot.corners(i, 0.0)
        for j in near:
            if j <= i:
                continue
            cj = foot.corners(int(j), 0.0)
            sub_i = Boxes(foot.c[[i]], foot.a[[i]], foot.n[[i]], foot.lim[[i]])
            sub_j = Boxes(foot.c[[j]], foot.a[[j]], foot.n[[j]], foot.lim[[j]])
            hit = any(sub_i.contains(c)[0] for c in cj) or any(sub_j.contains(c)[0] for c in ci)
            if not hit:
                hit = any(sub_j.hits(ci[k], ci[(k + 1) % 4])[0] for k in range(4))
            count += int(hit)
    return count


def direction_violations(ms: MergeSets, sign: np.ndarray) -> int:
    """Boundaries whose tunnels are not all entered from one direction of the seam chain.

    A tunnel's direction on its seam is ``sign * point_chain_dir`` (+1 when
    the lacing runs with the chain's increasing parameter). Corner tunnels
    sit where two boundaries end and are not counted.
    """
    bad = 0
    for b in np.unique(ms.point_boundary[ms.point_boundary >= 0]):
        sel = (ms.point_boundary == b) & (sign != 0)
        dirs = set((sign[sel] * ms.point_chain_dir[sel]).tolist())
        bad += int(len(dirs) > 1)
    return bad


def string_parts(rt: Route) -> list[np.ndarray]:
    """Vertex indices of each string of the lacing, in order (one part for one string)."""
    k = len(rt.lacing_xy)
    if rt.lacing_string is None:
        return [np.arange(k)]
    cuts = np.flatnonzero(np.diff(rt.lacing_string)) + 1
    return np.split(np.arange(k), cuts)


# ------------------------------------------------------------------ picture


def draw_route(rt: Route, layout, tunnel: TunnelGeometry, title: str = "") -> Canvas:
    """The contour, the tunnels (red, ``tunnel``'s footprints) and the lacing (purple), as in the paper's Figure 5."""
    c = Canvas(title=title or f"lacing {rt.lacing_length_mm:.0f} mm through {rt.n_tunnels} tunnels")
    c.polygon(layout.contour_mm, fill="#f4f1ea", stroke="#333333", width=1.0)
    for box in tunnel.corners(rt.tunnel_xy, rt.tunnel_along, across=rt.tunnel_across):
        c.polygon(box, fill=TUNNEL, stroke=TUNNEL, width=0.5)
    for part in string_parts(rt):
        if len(part) >= 2:
            c.polyline(rt.lacing_xy[part], stroke=LACING, width=1.2)
    if len(rt.lacing_xy) >= 2:
        for q in rt.lacing_xy[rt.lacing_stitch]:
            c.dot(q, radius_px=1.2, fill=LACING)
    for q in rt.crossing_xy:
        c.dot(q, radius_px=4.0, fill="#ff9900")
    return c
