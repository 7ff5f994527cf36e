"""Several pull-up strings (paper section 8.2): the lacing split between areas, each with two tails.

The route lays one string through every tunnel. On request
(``params.strings.mode``) this post-route step cuts it into several strings,
only where the route passes from one lacing area to the next (never inside an
area), so each string closes whole areas:

- ``"one"``: the route as it is;
- ``"areas"``: one string per lacing area; an area with fewer than
  ``params.strings.min_area_tunnels`` tunnels joins the string before or after
  it in the lacing order, whichever pulls less, so no string is a stub;
- ``N``: N strings of consecutive areas whose longest pull is as short as
  possible (an exact partition of the lacing order).

Where the route is cut, the connection between the two areas (the transit) is
dropped, and each string gets a *tail* at both ends, at least
:data:`embroform.fabrication.TAIL_MM` (10 cm) from the string's outermost
stitch beside its first (last) tunnel: a way to a serpentine of floats on the
stabiliser (:class:`_Room`). The serpentine lies wholly
``TAIL_SHEET_MARGIN_MM`` outside the cut, clear of every tunnel's skirt box,
inside the hoop's field and ``TAIL_CLEAR_MM`` clear of every other float; its
way is the one that crosses fewer other floats of two: along the dropped
transit (its half of it) while that stays off the sheet, or the shortest path
through the opening; its crossings with other floats are counted (a tail has
a free end and lifts off them).
Where the end stitch is walled in (a pocket the opening closes) and neither way
finds a serpentine, the tail hops: one straight float over the sheet that
touches no skirt box, as the route's hop out of a walled-in end does.
Where a tail finds no room, the lacing is not cut there after all and the
strings are chosen again; only the design's very first and last stitch may
keep the thread's own end as their tail, as with one string. After washing,
the serpentine's holding stitches unravel and the tail is free thread to grip.

Pull distance
-------------
The pull of a string is the route's figure (docs/route.md) restricted to it:
its length on the flat design from its first to its last tunnel centre minus
the length of the same string on the closed object (straight from tunnel to
tunnel at the merge points' 3D positions, times the scale): the string that
comes out when its seams close. Dropping the transits between strings drops
their share of the one-string pull, so the strings' pulls add up to the
one-string pull less those transits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..errors import StageError
from ..fabrication import TAIL_MM
from ..geometry2d import polyline_crossings, polyline_length
from ..params import Params
from ..progress import NEVER, CancelToken
from ..results import freeze
from ..tunnel import TunnelGeometry
from .opening import SIMPLIFY_MM, OpeningPaths
from .route import (
    BETWEEN_AREAS,
    OPENING_MARGIN_MM,
    TRANSIT,
    VERTEX_TAIL,
    Route,
    _field,
    string_parts,
)

TAIL_SHEET_MARGIN_MM = 1.0
"""A tail's serpentine stays this far outside the cut (its way off the sheet but for a hop, :meth:`_Room.tail`)."""

TAIL_PITCH_MM = 2.0
"""Distance between the rungs of a tail's serpentine."""

TAIL_RUNGS_MM = (12.0, 8.0, 5.0, 3.0)
"""Rung lengths of a tail's serpentine, tried together (12 mm fits one EXP record; 3 mm fits between rungs)."""

TAIL_CLEAR_MM = 0.6
"""A tail's serpentine keeps this far from every other float."""

TAIL_REACH_MM = 100.0
"""Farthest a tail's serpentine may start from the string's end stitch."""

TAIL_FAR_MM = 300.0
"""Where no serpentine fits within ``TAIL_REACH_MM``, how far it is looked for."""

TAIL_DIRECTIONS = 24
"""Directions from a tail's start in which its serpentine is looked for."""

TAIL_ALONG_STEP_MM = 10.0
"""Step along a dropped transit at which a tail's serpentine is looked for."""

TAIL_ALONG_REACH_MM = 25.0
"""Farthest a serpentine may sit from the dropped transit a tail follows."""

EDGE_TOUCH_MM = 0.05
"""A tail's float may touch the sheet or a skirt box for this length at most (where it leaves a stitch)."""

TAIL_CANDIDATES = 12
"""Nearest free serpentines to which a way through the opening is sought, per tail."""

TAIL_CROSSING_COST_MM = 5.0
"""What one crossing of a tail's way with another float costs, in mm of float."""

TAIL_CROSSING = "a string's tail crosses the lacing"
"""The reason of a crossing where a string's tail lies over the lacing."""


class StringsError(StageError):
    """The lacing cannot be split into the strings asked for."""

    stage = "route"


@dataclass(frozen=True)
class Strings:
    """The strings of a lacing, in embroidery (and pull) order.

    Attributes
    ----------
    mode : str
        What was asked (``one``, ``areas`` or the number).
    areas : tuple of tuple of int
        The lacing areas each string closes, in lacing order.
    tunnels : (s,) int64
        Tunnels each string runs through.
    pull_mm : (s,) float64
        Pull distance of each string (module docstring), mm.
    length_mm : (s,) float64
        Length of each string on the design, tails included, mm.
    tail_xy : (s, 2, 2) float64
        Free end of each string's start and end tail, mm, hoop frame.
    tail_length_mm : (s, 2) float64
        Length of each tail from the string's end stitch to its free end, mm.
    tail_patch : (s, 2) int64
        Patch of the cut contour nearest each tail's free end.
    tail_crossings : int
        Crossings of the tails' straight floats with other floats.
    joined : tuple of int
        Areas before which the lacing was not cut, although asked to, because
        a tail there found no room off the sheet (the two strings are one).
    tail_by_hand : (s, 2) bool
        Tails left to the operator, as with one string: where the design's
        first or last lacing stitch has no room for a tail, the top thread's
        end held at the machine's start, or the thread cut by hand at the
        colour stop, is the tail (:data:`embroform.fabrication.COLOUR_STOP_INSTRUCTION`).
    one_string_pull_mm : float
        The route's pull distance as one string.
    closed_mm : (s,) float64
        Length of each string on the closed object between its first and
        last tunnel (straight from tunnel to tunnel), mm: its pull is its
        length on the design between the same tunnels less this.
    """

    mode: str
    areas: tuple[tuple[int, ...], ...]
    tunnels: np.ndarray
    pull_mm: np.ndarray
    length_mm: np.ndarray
    tail_xy: np.ndarray
    tail_length_mm: np.ndarray
    tail_patch: np.ndarray
    tail_crossings: int
    tail_by_hand: np.ndarray
    one_string_pull_mm: float
    closed_mm: np.ndarray
    joined: tuple[int, ...] = ()

    @property
    def n_strings(self) -> int:
        return len(self.areas)


# ------------------------------------------------------------------ grouping


def _area_spans(route: Route) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """The areas in lacing order: each one's number, first and last tunnel-centre vertex, tunnels."""
    centres = np.flatnonzero(route.lacing_tunnel >= 0)
    area = np.asarray(route.lacing_area)[centres]
    starts = np.flatnonzero(np.r_[True, area[1:] != area[:-1]])
    ends = np.r_[starts[1:] - 1, len(centres) - 1]
    return [int(a) for a in area[starts]], centres[starts], centres[ends], ends - starts + 1


def _pull_table(route: Route, point_xyz: np.ndarray, scale: float):
    """A function of two tunnel-centre vertices ``i``, ``j``: the string's (flat, closed) length between them, mm."""
    xy = np.asarray(route.lacing_xy)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    centres = np.flatnonzero(route.lacing_tunnel >= 0)
    x3 = np.asarray(point_xyz)[route.lacing_tunnel[centres]] * scale
    chain = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(x3, axis=0), axis=1))])
    rank = {int(c): k for k, c in enumerate(centres)}

    def lengths(i: int, j: int) -> tuple[float, float]:
        return float(arc[j] - arc[i]), float(chain[rank[j]] - chain[rank[i]])

    return lengths


def _balanced_groups(costs, n_areas: int, n: int, shut: frozenset[int] = frozenset()) -> list[list[int]]:
    """Split areas ``0..n_areas-1`` into ``n`` consecutive groups minimising the longest pull.

    ``costs(i, j)`` is the pull of the group of areas ``i..j`` (inclusive);
    no group starts at an area in ``shut`` (no string may be cut before it).
    There must be at least ``n - 1`` other places to cut.
    """
    inf = math.inf
    best = np.full((n + 1, n_areas + 1), inf)
    cut = np.zeros((n + 1, n_areas + 1), np.int64)
    best[0, 0] = 0.0
    for g in range(1, n + 1):
        for j in range(g, n_areas + 1):
            for i in range(g - 1, j):
                if i in shut:
                    continue
                v = max(best[g - 1, i], costs(i, j - 1))
                if v < best[g, j]:
                    best[g, j], cut[g, j] = v, i
    groups, j = [], n_areas
    for g in range(n, 0, -1):
        i = int(cut[g, j])
        groups.append(list(range(i, j)))
        j = i
    return groups[::-1]


def _area_groups(mode: str | int, tunnels: np.ndarray, costs, min_tunnels: int,
                 shut: frozenset[int] = frozenset()) -> list[list[int]]:
    """Positions (in lacing order) of the areas of each string; never a cut before an area in ``shut``."""
    a = len(tunnels)
    if mode == "one":
        return [list(range(a))]
    if mode == "areas":
        groups: list[list[int]] = []
        for i in range(a):
            if groups and i in shut:
                groups[-1].append(i)
            else:
                groups.append([i])
        return _join_small(groups, tunnels, costs, min_tunnels)
    if int(mode) > a:
        raise StringsError(
            f"--strings {mode} asks for more strings than the lacing has areas ({a}); a string is "
            "never split inside an area.",
            f"Use at most --strings {a}, or --strings areas.",
        )
    return _balanced_groups(costs, a, min(int(mode), a - len(shut - {0})), shut - {0})


def _join_small(groups: list[list[int]], tunnels: np.ndarray, costs, min_tunnels: int) -> list[list[int]]:
    """Join every group with fewer than ``min_tunnels`` tunnels to the neighbour that pulls less.

    The smallest group is joined first; ``costs(i, j)`` is the pull of areas ``i..j``.
    """
    while len(groups) > 1:
        size = [int(tunnels[g].sum()) for g in groups]
        small = [k for k in range(len(groups)) if size[k] < min_tunnels]
        if not small:
            break
        k = min(small, key=lambda k: size[k])
        sides = [s for s in (k - 1, k + 1) if 0 <= s < len(groups)]
        s = min(sides, key=lambda s: costs(groups[s][0], groups[s][-1]))
        lo, hi = min(k, s), max(k, s)
        groups[lo:hi + 1] = [groups[lo] + groups[hi]]
    return groups


# ------------------------------------------------------------------ tails


def _serpentine(rung: float, length: float) -> np.ndarray:
    """(2n, 2) float64: a serpentine of ``rung`` mm rungs, ``TAIL_PITCH_MM`` apart, in its frame.

    ``u`` (column 0) grows away from the string, ``v`` (column 1) across;
    the thread along it is at least ``length`` mm.
    """
    n = max(1, math.ceil((length + TAIL_PITCH_MM) / (rung + TAIL_PITCH_MM)))
    pts = []
    for k in range(n):
        lo, hi = (-rung / 2, rung / 2) if k % 2 == 0 else (rung / 2, -rung / 2)
        pts += [(k * TAIL_PITCH_MM, lo), (k * TAIL_PITCH_MM, hi)]
    return np.asarray(pts, np.float64)


class _Room:
    """Where tails may go: off the sheet, out of the skirt boxes, inside the field, clear of floats.

    ``opening`` (:class:`embroform.lacing.opening.OpeningPaths`) finds each
    tail's way from the string's end stitch out to its serpentine.
    """

    def __init__(self, sheet, boxes, field, opening, floats: list[np.ndarray]) -> None:
        import shapely

        self.keep_off = shapely.union_all([sheet.buffer(TAIL_SHEET_MARGIN_MM), *boxes])
        self.sheet_and_boxes = shapely.union_all([sheet, *boxes])
        self.boxes = shapely.union_all(boxes)
        for g in (self.keep_off, self.sheet_and_boxes, self.boxes, field):
            shapely.prepare(g)
        self.field = field
        self.opening = opening
        self.floats = [np.asarray(f, np.float64) for f in floats if len(f) >= 2]
        self.taken: list = []

    def _obstacles(self):
        import shapely

        segs = np.concatenate([np.stack([f[:-1], f[1:]], axis=1) for f in self.floats])
        return shapely.STRtree([*shapely.linestrings(segs), *self.taken])

    def _places(self, end: np.ndarray, length: float, tree, reach: float,
                directions: int = TAIL_DIRECTIONS) -> list[tuple[float, np.ndarray, object]]:
        """Free serpentines up to ``reach`` from ``end``: per rung length and one of ``directions`` the nearest.

        Each as (distance, points, hull), nearest first.
        """
        import shapely

        out = []
        dists = np.arange(0.5, reach, max(1.0, reach / 100.0))
        th = np.radians(np.arange(0.0, 360.0, 360.0 / directions))
        u = np.stack([np.cos(th), np.sin(th)], axis=1)[:, None, None, :]  # (a, 1, 1, 2)
        v = np.stack([-np.sin(th), np.cos(th)], axis=1)[:, None, None, :]
        for rung in TAIL_RUNGS_MM:
            local = _serpentine(rung, length)
            depth = float(local[:, 0].max())
            box = np.array([[0.0, -rung / 2], [depth, -rung / 2], [depth, rung / 2], [0.0, rung / 2], [0.0, -rung / 2]])

            def place(q: np.ndarray) -> np.ndarray:  # (a, d, len(q), 2)
                return end + (q[None, None, :, :1] + dists[None, :, None, None]) * u + q[None, None, :, 1:] * v

            corners = place(box)
            hulls = shapely.polygons(corners.reshape(-1, 5, 2))
            ok = shapely.contains(self.field, hulls) & ~shapely.intersects(self.keep_off, hulls)
            cand = np.flatnonzero(ok)
            near = tree.query(hulls[cand], predicate="dwithin", distance=TAIL_CLEAR_MM)[0]
            ok[cand[near]] = False
            ok = ok.reshape(len(th), len(dists))
            for a in np.flatnonzero(ok.any(axis=1)):
                k = int(np.argmax(ok[a]))
                pts = end + (local[:, :1] + dists[k]) * u[a, 0, 0] + local[:, 1:] * v[a, 0, 0]
                out.append((float(np.hypot(*(pts[0] - end))), pts, hulls[a * len(dists) + k]))
        out.sort(key=lambda c: c[0])
        return out

    def tail(
        self, end: np.ndarray, length: float, cancel: CancelToken, hop: bool = False
    ) -> tuple[np.ndarray, int, object] | None:
        """The cheapest tail from ``end``, not yet laid (:meth:`take`); None: no room.

        Cheapest: the shortest way through the opening to a free serpentine,
        each crossing of it with another float counting ``TAIL_CROSSING_COST_MM``.
        Where ``end`` lies in a pocket that the opening closes, the way is
        one straight float, off the sheet; with ``hop`` it may cross the
        sheet, as the route's hop out of a walled-in end does, touching no
        skirt box.
        Returns its points after ``end``, its way's crossings and its serpentine's hull.
        """
        import shapely

        tree = self._obstacles()
        best, best_cost, best_hull = None, math.inf, None
        places = self._places(end, length, tree, TAIL_REACH_MM) or self._places(end, length, tree, TAIL_FAR_MM)
        for dist, pts, hull in places[:TAIL_CANDIDATES]:
            if dist >= best_cost:
                break
            cancel.check()
            bends = self.opening.path(end, pts[0], cancel)
            if bends is None:  # an end stitch in a pocket the opening's grown sheet closes: straight, if off the sheet
                straight = shapely.linestrings(np.vstack([end, pts[0]]))
                wall = self.boxes if hop else self.sheet_and_boxes
                if shapely.length(shapely.intersection(straight, wall)) >= EDGE_TOUCH_MM:
                    continue
                bends = []
            way = np.vstack([end, *bends, pts[0]])
            crossings = len(tree.query(shapely.linestrings(way), predicate="crosses"))
            cost = polyline_length(way) + TAIL_CROSSING_COST_MM * crossings
            if cost < best_cost:
                best, best_cost, best_hull = (np.vstack([*bends, pts]).reshape(-1, 2), crossings), cost, hull
        return None if best is None else (*best, best_hull)

    def take(self, end: np.ndarray, tail: tuple) -> tuple[np.ndarray, int]:
        """Lay ``tail`` (from :meth:`tail` or :meth:`along`) from ``end``: later tails keep clear of it."""
        points, crossings, hull = tail
        self.floats.append(np.vstack([end, points]))
        self.taken.append(hull)
        return points, crossings

    def along(self, way: np.ndarray, length: float, cancel: CancelToken) -> tuple[np.ndarray, int, object] | None:
        """A tail that follows ``way`` (the dropped transit, from the string's end stitch on) to a free serpentine.

        The serpentine sits a straight float away from a point of ``way``
        (tried every ``TAIL_ALONG_STEP_MM``, nearest first); the tail runs
        along ``way`` to that point, so it crosses only what the transit
        crossed. Returned as :meth:`tail` returns its tail, not yet laid;
        None if no point of ``way`` has a serpentine near it.
        """
        import shapely

        tree = self._obstacles()
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(way, axis=0).T))])
        for t in np.arange(0.0, arc[-1], TAIL_ALONG_STEP_MM):
            cancel.check()
            k = int(np.searchsorted(arc, t, side="right")) - 1
            k = min(k, len(way) - 2)
            f = (t - arc[k]) / max(arc[k + 1] - arc[k], 1e-12)
            at = way[k] + f * (way[k + 1] - way[k])
            lead = np.vstack([way[1:k + 1], at]) if t > 0 else np.zeros((0, 2))
            if len(lead) and shapely.length(shapely.intersection(
                    shapely.linestrings(np.vstack([way[0], lead])), self.sheet_and_boxes)) >= EDGE_TOUCH_MM:
                return None  # the transit runs onto the sheet here: no tail follows it farther
            for _, pts, hull in self._places(at, length, tree, TAIL_ALONG_REACH_MM, TAIL_DIRECTIONS // 2):
                conn = shapely.linestrings(np.vstack([at, pts[0]]))
                if shapely.length(shapely.intersection(conn, self.sheet_and_boxes)) >= EDGE_TOUCH_MM:
                    continue
                crossings = len(tree.query(shapely.linestrings(np.vstack([way[0], lead, pts[0]])), predicate="crosses"))
                return np.vstack([lead, pts]).reshape(-1, 2), crossings, hull
        return None


# ------------------------------------------------------------------ split


def split_strings(
    route: Route, merge_sets, layout, params: Params, cancel: CancelToken = NEVER
) -> tuple[Route, Strings]:
    """The route as the strings ``params.strings.mode`` asks for, and what each string is.

    Parameters
    ----------
    route : Route
        One continuous lacing (the route stage's result).
    merge_sets : MergeSets
        The merge points' 3D positions (for the pull distance).
    layout : Layout
        The cut contour, its patches and the scale.
    params : Params
        ``params.strings``, ``params.tunnel`` and ``params.hoop`` are used.

    Returns
    -------
    route : Route
        With ``"one"`` the route itself; else the strings one after another,
        ``lacing_string`` giving each vertex's string, their tails' vertices
        ``VERTEX_TAIL`` stitch points of no area (``TRANSIT``), the transits
        between strings dropped, ``lacing_length_mm`` the strings' length
        and the crossings of the strings as laid (``pull_distance_mm`` stays
        the one-string figure; each string's is in ``Strings.pull_mm``).
    strings : Strings

    Raises
    ------
    StringsError
        If more strings are asked for than the lacing has areas.
    """
    mode = params.strings.mode
    order, first, last, tunnels = _area_spans(route)
    lengths = _pull_table(route, merge_sets.point_xyz, float(layout.scale_mm_per_unit))

    def closed(i: int, j: int) -> float:
        return lengths(int(first[i]), int(last[j]))[1]

    def costs(i: int, j: int) -> float:
        flat, shut = lengths(int(first[i]), int(last[j]))
        return max(0.0, flat - shut)

    one = float(route.pull_distance_mm)
    if mode == "one":
        return route, _one_string(route, order, tunnels, one, closed(0, len(order) - 1))
    shut: frozenset[int] = frozenset()
    while True:  # a cut where a tail finds no room off the sheet is no cut: join those two strings
        groups = _area_groups(mode, tunnels, costs, params.strings.min_area_tunnels, shut)
        spans = [(int(first[g[0]]) - 1, int(last[g[-1]]) + 1) for g in groups]  # the strings' outer stitches
        laid, tails = _laid(route, layout, params, spans, cancel)
        short = tails.pop("short")
        if not short:
            break
        shut |= {groups[s + k][0] for s, k in short}
    return laid, Strings(
        mode=str(mode),
        areas=tuple(tuple(order[i] for i in g) for g in groups),
        tunnels=freeze(np.array([int(tunnels[g].sum()) for g in groups], np.int64)),
        pull_mm=freeze(np.array([costs(g[0], g[-1]) for g in groups])),
        length_mm=freeze(np.array([polyline_length(laid.lacing_xy[part]) for part in string_parts(laid)])),
        one_string_pull_mm=one, closed_mm=freeze(np.array([closed(g[0], g[-1]) for g in groups])),
        joined=tuple(sorted(order[i] for i in shut)), **tails,
    )


def _one_string(route: Route, order: list[int], tunnels: np.ndarray, one: float, shut: float) -> Strings:
    xy = np.asarray(route.lacing_xy)
    return Strings(
        mode="one", areas=(tuple(order),), tunnels=freeze(np.array([int(tunnels.sum())])),
        pull_mm=freeze(np.array([one])), length_mm=freeze(np.array([float(route.lacing_length_mm)])),
        tail_xy=freeze(np.stack([xy[0], xy[-1]])[None]), tail_length_mm=freeze(np.zeros((1, 2))),
        tail_patch=freeze(np.full((1, 2), -1, np.int64)), tail_crossings=0,
        tail_by_hand=freeze(np.ones((1, 2), bool)), one_string_pull_mm=one,
        closed_mm=freeze(np.array([shut])),
    )


def _laid(route: Route, layout, params: Params, spans: list[tuple[int, int]], cancel: CancelToken) -> tuple[Route, dict]:
    """Cut the route to the strings' ``spans`` (first and last vertex of each) and give each string its two tails.

    Returns the route of the strings and the tails' fields of :class:`Strings`, with
    ``short``: (string, 0 start / 1 end) of each tail that found no room (the
    design's first and last lacing stitch excepted: their tails are the
    thread's own ends, ``tail_by_hand``).
    """
    import shapely
    from shapely.geometry import Polygon

    geo = params.tunnel.geometry
    xy = np.asarray(route.lacing_xy)
    sheet = shapely.make_valid(Polygon(np.asarray(layout.contour_mm)))
    t_xy, t_along = np.asarray(route.tunnel_xy), np.asarray(route.tunnel_along)
    boxes = list(geo.footprints(t_xy, t_along, geo.skirt_margin_mm))
    corners = geo.corners(t_xy, t_along, geo.skirt_margin_mm + 0.05)
    field = _field(sheet, params.hoop)
    in_boxes = shapely.union_all(boxes)
    shapely.prepare(in_boxes)
    opening = OpeningPaths(sheet, OPENING_MARGIN_MM + SIMPLIFY_MM, geo.footprints(t_xy, t_along), corners,
                           lambda q: bool(shapely.contains_xy(in_boxes, q[0], q[1])), field)
    room = _Room(sheet, boxes, field, opening, [xy[a:b + 1] for a, b in spans])
    n = len(spans)
    tails: list[list[np.ndarray]] = [[np.zeros((0, 2)), np.zeros((0, 2))] for _ in spans]
    ways = {}
    for s in range(n - 1):  # the dropped transit between two strings, halved: one half per tail
        way = xy[spans[s][1]:spans[s + 1][0] + 1]
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(way, axis=0).T))])
        mid = int(np.searchsorted(arc, arc[-1] / 2))
        ways[(s, 1)] = way[:max(mid, 1) + 1]
        ways[(s + 1, 0)] = way[::-1][:max(len(way) - mid, 1) + 1]
    crossings = 0
    short: list[tuple[int, int]] = []
    by_hand = np.zeros((n, 2), bool)
    for s, (a, b) in enumerate(spans):
        for k, end in enumerate((xy[a], xy[b])):
            found = [room.along(ways[(s, k)], TAIL_MM, cancel) if (s, k) in ways else None, room.tail(end, TAIL_MM, cancel)]
            found = [f for f in found if f is not None]
            if not found:  # a walled-in end: its tail hops over the sheet
                found = [f for f in (room.tail(end, TAIL_MM, cancel, hop=True),) if f is not None]
            got = room.take(end, min(found, key=lambda f: f[1])) if found else None
            if got is None:
                outer = (s, k) in ((0, 0), (n - 1, 1))  # the design's first and last lacing stitch
                by_hand[s, k] = outer
                if not outer:
                    short.append((s, k))
            else:
                tails[s][k] = got[0]
                crossings += got[1]
    cols: dict[str, list[np.ndarray]] = {name: [] for name in ("xy", "stitch", "tunnel", "kind", "area", "string")}

    def add(s: int, p_xy, p_st, p_tu, p_ki, p_ar) -> None:
        for name, v in zip(cols, (np.asarray(p_xy, np.float64).reshape(-1, 2), p_st, p_tu, p_ki, p_ar,
                                   np.full(len(p_xy), s)), strict=True):
            cols[name].append(np.asarray(v))

    def add_tail(s: int, t: np.ndarray) -> None:
        m = len(t)
        add(s, t, np.ones(m, bool), np.full(m, -1), np.full(m, VERTEX_TAIL), np.full(m, TRANSIT))

    tail_xy = np.zeros((n, 2, 2))
    tail_len = np.zeros((n, 2))
    for s, ((a, b), (head, foot)) in enumerate(zip(spans, tails, strict=True)):
        add_tail(s, head[::-1])
        area = np.array(route.lacing_area[a:b + 1])
        area[-1] = TRANSIT  # the run after the string's last stitch is its tail
        add(s, xy[a:b + 1], route.lacing_stitch[a:b + 1], route.lacing_tunnel[a:b + 1], route.lacing_kind[a:b + 1], area)
        add_tail(s, foot)
        for k, (end, t) in enumerate(((xy[a], head), (xy[b], foot))):
            tail_xy[s, k] = t[-1] if len(t) else end
            tail_len[s, k] = polyline_length(np.vstack([end, t]))
    out = {name: np.concatenate(v) for name, v in cols.items()}
    string = out["string"].astype(np.int64)
    lengths = [polyline_length(out["xy"][string == s]) for s in range(n)]
    laid = replace(
        route,
        lacing_xy=freeze(out["xy"]), lacing_stitch=freeze(out["stitch"].astype(bool)),
        lacing_tunnel=freeze(out["tunnel"].astype(np.int64)), lacing_kind=freeze(out["kind"].astype(np.int64)),
        lacing_area=freeze(out["area"].astype(np.int64)), lacing_string=freeze(string),
        lacing_length_mm=float(sum(lengths)),
        **_crossings(route, out["xy"], string, out["kind"]),
    )
    return laid, {
        "tail_xy": freeze(tail_xy), "tail_length_mm": freeze(tail_len),
        "tail_patch": freeze(_nearest_patch(layout, tail_xy.reshape(-1, 2)).reshape(-1, 2)),
        "tail_crossings": int(crossings), "short": short, "tail_by_hand": freeze(by_hand),
    }


def _crossings(route: Route, xy: np.ndarray, strings: np.ndarray, kind: np.ndarray) -> dict:
    """The crossings of the strings as laid, with the route's reason where the route had the crossing."""
    fake = np.flatnonzero(strings[1:] != strings[:-1])
    tail = (kind[:-1] == VERTEX_TAIL) | (kind[1:] == VERTEX_TAIL)
    old = np.asarray(route.crossing_xy).reshape(-1, 2)
    where, why = [], []
    for i, j, at in polyline_crossings(xy) if len(xy) >= 4 else []:
        if i in fake or j in fake:
            continue
        where.append(at)
        if tail[i] or tail[j]:
            why.append(TAIL_CROSSING)
            continue
        near = np.flatnonzero(np.hypot(*(old - at).T) < 1e-6) if len(old) else []
        why.append(route.crossing_reason[int(near[0])] if len(near) else BETWEEN_AREAS)
    return {"crossing_xy": freeze(np.asarray(where, np.float64).reshape(-1, 2)), "crossing_reason": tuple(why)}


def _nearest_patch(layout, points: np.ndarray) -> np.ndarray:
    """(k,) int64: the patch owning the contour edge nearest each point."""
    c = np.asarray(layout.contour_mm)
    a, b = c, np.roll(c, -1, axis=0)
    d = b - a
    out = np.empty(len(points), np.int64)
    for k, q in enumerate(points):
        t = np.clip(((q - a) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-12), 0.0, 1.0)
        out[k] = int(np.asarray(layout.contour_patch)[int(np.argmin(np.hypot(*(a + t[:, None] * d - q).T)))])
    return out


def where_words(layout, point: np.ndarray, patch: int) -> str:
    """Where a tail's free end is, for the operator: the side of the design and the nearest patch."""
    x0, y0 = np.asarray(layout.contour_mm).min(axis=0)
    x1, y1 = np.asarray(layout.contour_mm).max(axis=0)
    fx = (point[0] - x0) / max(x1 - x0, 1e-9)
    fy = (point[1] - y0) / max(y1 - y0, 1e-9)
    row = "top" if fy > 2 / 3 else "bottom" if fy < 1 / 3 else ""
    col = "right" if fx > 2 / 3 else "left" if fx < 1 / 3 else ""
    side = f"{row} {col}".strip() or "middle"
    return f"{side}, near patch {patch}" if patch >= 0 else side


def string_metrics(strings: Strings, layout) -> dict:
    """The strings' figures for ``metrics.json`` (docs/metrics.md, route)."""
    rows = []
    for s in range(strings.n_strings):
        tails = [] if strings.mode == "one" else [
            {"end": end, "x_mm": round(float(strings.tail_xy[s, k, 0]), 3), "y_mm": round(float(strings.tail_xy[s, k, 1]), 3),
             "length_mm": round(float(strings.tail_length_mm[s, k]), 3), "by_hand": bool(strings.tail_by_hand[s, k]),
             "where": where_words(layout, strings.tail_xy[s, k], int(strings.tail_patch[s, k]))}
            for k, end in enumerate(("start", "end"))
        ]
        rows.append({"string": s + 1, "areas": list(strings.areas[s]), "tunnels": int(strings.tunnels[s]),
                     "pull_distance_mm": round(float(strings.pull_mm[s]), 3),
                     "length_mm": round(float(strings.length_mm[s]), 3), "tails": tails})
    return {
        "strings": strings.n_strings,
        "strings_mode": strings.mode,
        "string_pull_distance_mm": [r["pull_distance_mm"] for r in rows],
        "pull_distance_max_mm": round(float(np.max(strings.pull_mm)), 3),
        "string_list": rows,
        "string_tail_crossings": strings.tail_crossings,
        "strings_joined_at_areas": list(strings.joined),
    }


def draw_strings(route: Route, strings: Strings, layout, tunnel: TunnelGeometry):
    """The route's picture (:func:`embroform.lacing.route.draw_route`) with each tail's free end numbered by its string."""
    from .route import draw_route

    title = "" if strings.mode == "one" else (
        f"{strings.n_strings} strings, {route.lacing_length_mm:.0f} mm through {route.n_tunnels} tunnels; "
        f"longest pull {float(np.max(strings.pull_mm)):.0f} mm")
    c = draw_route(route, layout, tunnel, title)
    if strings.mode != "one":
        for s in range(strings.n_strings):
            for k in range(2):
                c.dot(strings.tail_xy[s, k], radius_px=3.0, fill="#1f77b4")
                c.label(strings.tail_xy[s, k], str(s + 1), size_px=14, fill="#1f77b4")
    return c
