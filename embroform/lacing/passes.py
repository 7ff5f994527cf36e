"""The string's pass through a tunnel and the boxes round the tunnels (paper section 3.3.1).

The string runs through each tunnel on a line ``d_out / 2`` beyond the cut
and is held by an entry and an exit stitch beside it. Both stitches must lie
outside every tunnel's skirt box and in the opening, ``OPENING_MARGIN_MM``
outside the cut: :func:`pass_ends` finds them. The seating
(:mod:`embroform.lacing.seating`) asks it where a tunnel's ends have no room,
the route (:mod:`embroform.lacing.route`) where each pass's ends go.
"""

from __future__ import annotations

import numpy as np

from ..geometry2d import Segments
from .nearest import SegmentIndex, segment_distances

__all__ = [
    "FACE_CLEARANCE_MM",
    "OPENING_MARGIN_MM",
    "PASS_LIFTS_MM",
    "PASS_TILTS_DEG",
    "Boxes",
    "capped_depth",
    "clearance_outside",
    "end_room",
    "pass_ends",
    "pass_floats",
    "pass_neighbours",
    "straight_pass",
    "tunnel_boxes",
]


class Boxes:
    """Oriented tunnel boxes for fast point and segment tests."""

    def __init__(self, centre: np.ndarray, along: np.ndarray, across: np.ndarray, lim: np.ndarray) -> None:
        self.c, self.a, self.n, self.lim = centre, along, across, lim

    def local(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(u, w) of a point (2,) in every box's frame, (t,) each; of points (k, 2), (k, t) each."""
        d = q[..., None, :] - self.c
        return np.einsum("...ij,ij->...i", d, self.a), np.einsum("...ij,ij->...i", d, self.n)

    def contains(self, q: np.ndarray, eps: float = 1e-9) -> np.ndarray:
        u, w = self.local(q)
        lim = self.lim
        return (u > lim[:, 0] + eps) & (u < lim[:, 1] - eps) & (w > lim[:, 2] + eps) & (w < lim[:, 3] - eps)

    def hits(self, p: np.ndarray, q: np.ndarray, eps: float = 1e-7) -> np.ndarray:
        """(t,) bool: does segment p-q pass through the open interior of each box; (k, t) for q (k, 2)."""
        u0, w0 = self.local(p)
        u1, w1 = self.local(q)
        t0 = np.zeros(u1.shape)
        t1 = np.ones(u1.shape)
        for s0, s1, lo, hi in ((u0, u1, self.lim[:, 0], self.lim[:, 1]), (w0, w1, self.lim[:, 2], self.lim[:, 3])):
            d = s1 - s0
            with np.errstate(divide="ignore", invalid="ignore"):
                ta = (lo + eps - s0) / d
                tb = (hi - eps - s0) / d
            lo_t = np.where(d > 0, ta, np.where(d < 0, tb, -np.inf))
            hi_t = np.where(d > 0, tb, np.where(d < 0, ta, np.inf))
            inside = (s0 > lo + eps) & (s0 < hi - eps)
            lo_t = np.where((d == 0) & ~inside, np.inf, lo_t)
            t0 = np.maximum(t0, lo_t)
            t1 = np.minimum(t1, hi_t)
        return t1 - t0 > 1e-9

    def corners(self, i: int, grow: float) -> np.ndarray:
        lo_u, hi_u, lo_w, hi_w = self.lim[i] + np.array([-grow, grow, -grow, grow])
        return np.array([self.c[i] + u * self.a[i] + w * self.n[i] for u, w in ((lo_u, lo_w), (hi_u, lo_w), (hi_u, hi_w), (lo_u, hi_w))])



PASS_TILTS_DEG = (0.0, 5.0, -5.0, 10.0, -10.0, 15.0, -15.0, 20.0, -20.0)
"""Tilts of the string's line through a tunnel tried when a stitch would fall in a neighbour's skirt box."""

PASS_LIFTS_MM = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0)
"""How far an entry or exit stitch may move out into the opening, across the tunnel, where the
contour curves toward the string (a concave stretch)."""

OPENING_MARGIN_MM = 0.5
"""Every entry and exit stitch sits at least this far outside the cut contour, in the opening."""

PASS_CLEAR_MM = 0.3
"""A pass laid with walls keeps its floats this far from theirs: an end stitch closer to another
pass than the routes' wall round that pass (0.1 mm) has no path through the opening, and on the
files' 0.1 mm grid the two would touch."""

FACE_CLEARANCE_MM = 0.25
"""The string enters a tunnel through its end at least this far from the tunnel's outer edge."""

FLOAT_STEP_MM = 0.1
"""Spacing of the points at which the float from a tunnel to an end stitch is checked for lying on the sheet
(the stitch plan holds a bent pass with stitches along it)."""


def tunnel_boxes(centre: np.ndarray, along: np.ndarray, across: np.ndarray, geo) -> tuple[Boxes, Boxes]:
    """The footprints and the skirt boxes of tunnels at ``centre`` along ``along``, ``across`` (t, 2) each (``geo``: TunnelGeometry)."""
    foot, skirt = (Boxes(centre, along, across, np.tile(lim, (len(centre), 1))) for lim in (geo.box(), geo.skirt_box))
    return foot, skirt


def end_room(line: np.ndarray, q: np.ndarray, own_skirt: Boxes, clearance, clear_q: np.ndarray | None = None) -> np.ndarray:
    """(k,) float64: how far outside the cut the end stitches ``q`` (k, 2) of a pass through ``line`` lie, mm.

    An end counts as far out as it lies (``clearance``, see
    :func:`clearance_outside`), and no further than ``OPENING_MARGIN_MM``
    beyond where its float to the tunnel comes nearest the sheet outside the
    tunnel's own skirt box ``own_skirt``: an end far along a curved stretch
    can lie in the opening while its float crosses the sheet. ``clear_q``:
    the ends' ``clearance`` where it is known. A float shorter outside the
    box than its end lies outside the cut is off the sheet (the distance to
    the cut changes by at most the distance moved) and is not sampled.
    """
    q = np.asarray(q, dtype=np.float64).reshape(-1, 2)
    # the float leaves the own skirt box (in which the point under the tunnel lies) at t0 of the way to the end
    (u0, w0), (u1, w1) = own_skirt.local(line), own_skirt.local(q)
    t0 = np.ones(len(q))
    for s0, s1, lo, hi in ((u0[0], u1[:, 0], *own_skirt.lim[0, :2]), (w0[0], w1[:, 0], *own_skirt.lim[0, 2:])):
        d = s1 - s0
        with np.errstate(divide="ignore", invalid="ignore"):
            t0 = np.minimum(t0, np.where(d > 0, (hi - s0) / d, np.where(d < 0, (lo - s0) / d, np.inf)))
    t0 = np.clip(t0, 0.0, 1.0)
    outside = (1.0 - t0) * np.hypot(*(q - line).T)
    room = clearance(q) if clear_q is None else np.asarray(clear_q, dtype=np.float64)
    ask = np.flatnonzero(room < outside)
    if not len(ask):
        return room
    count = np.maximum(np.ceil(outside[ask] / FLOAT_STEP_MM).astype(np.int64), 1)
    j = np.arange(int(count.max()) + 1)[:, None]
    t = t0[ask][None] + (1.0 - t0[ask])[None] * np.minimum(j, count[None]) / count[None]
    run = line[None, None, :] + t[..., None] * (q[ask] - line)[None]
    on_float = clearance(run.reshape(-1, 2)).reshape(t.shape).min(axis=0)
    room = room.copy()
    room[ask] = np.minimum(room[ask], on_float + OPENING_MARGIN_MM)
    return room


def pass_neighbours(line: np.ndarray, reach: float, skirt_lim: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """(j,) int64: the tunnels, centred at ``centres`` (t, 2), whose boxes :func:`pass_ends` looks at for a pass through ``line``.

    Those whose centres lie within the farthest end's reach (``reach``, 8 mm
    further, the largest lift) and two skirt boxes (``skirt_lim`` (t, 4) or (4,)).
    """
    far = reach + 8.0 + max(PASS_LIFTS_MM) + 2.0 * float(np.abs(skirt_lim).max())
    return np.flatnonzero(np.hypot(*(centres - line).T) <= far)


def pass_ends(
    line: np.ndarray,
    d: np.ndarray,
    out: np.ndarray,
    reach: float,
    half: float,
    face_room: float,
    skirt: Boxes,
    foot: Boxes,
    own: int,
    clearance,
    walls: Segments | None = None,
    wall_clear_mm: float = 0.0,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Entry and exit stitch points of a pass, outside every skirt box and in the opening (None if none).

    The string runs through the tunnel on ``line`` (the point under it) in
    direction ``d``; ``out`` points across, into the opening. Each end sits
    ``reach`` beyond the point under the tunnel, and may move further along
    (up to 8 mm) and out into the opening (``PASS_LIFTS_MM``, as long as
    the string still enters through the tunnel's end, ``face_room`` mm of
    lift at the end face, ``half`` from the centre); the whole pass may tilt
    a little (``PASS_TILTS_DEG``). An end must lie in no skirt box, its float
    to the tunnel must cross no other tunnel's footprint, and it must lie
    ``OPENING_MARGIN_MM`` outside the cut (``clearance`` maps (k, 2) points
    to their signed distance outside it), its float to the tunnel no
    nearer the sheet than the cut itself (:func:`end_room`). Where no pass
    has both ends that far out, the pass whose nearer end is farthest out is
    taken. With ``walls`` (the passes laid before), a float to the tunnel
    may cross none of them either, nor come within ``wall_clear_mm`` of
    one, and only a pass with both ends in the opening is returned.
    """
    near = pass_neighbours(line, reach, skirt.lim, foot.c)
    foot, skirt = (Boxes(b.c[near], b.a[near], b.n[near], b.lim[near]) for b in (foot, skirt))
    others = near != own
    mine = int(np.flatnonzero(~others)[0])
    own_skirt = Boxes(skirt.c[mine : mine + 1], skirt.a[mine : mine + 1], skirt.n[mine : mine + 1], skirt.lim[mine : mine + 1])
    further = np.arange(0.0, 8.01, 0.4)
    along, lift = np.repeat(further, len(PASS_LIFTS_MM)), np.tile(PASS_LIFTS_MM, len(further))
    fits = lift * half <= face_room * (reach + along)
    along, lift = along[fits], lift[fits]
    step = np.argsort(along + lift, kind="stable")
    along, lift = along[step], lift[step]
    best, best_clear = None, -np.inf
    for tilt in np.radians(PASS_TILTS_DEG):
        c, s = np.cos(tilt), np.sin(tilt)
        dd = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
        nn = np.array([c * out[0] - s * out[1], s * out[0] + c * out[1]])
        ends, worst = [], np.inf
        for sign in (-1.0, 1.0):
            q = line + (sign * dd)[None] * (reach + along)[:, None] + nn[None] * lift[:, None]
            clear = clearance(q)
            good = np.flatnonzero(clear >= OPENING_MARGIN_MM)
            rest = np.setdiff1d(np.arange(len(q)), good)
            order = np.concatenate([good, rest[np.argsort(-clear[rest], kind="stable")]])
            free = ~skirt.contains(q).any(axis=1) & ~(foot.hits(line, q) & others).any(axis=1)
            if walls is not None:
                free &= ~(walls.near(line, q, wall_clear_mm) if wall_clear_mm else walls.crossed_by(line, q))
            k = order[free[order]]
            if len(k):
                pick, room = _off_the_sheet(line, q, clear, k, own_skirt, clearance)
                ends.append(q[pick])
                worst = min(worst, room)
        if len(ends) < 2:
            continue
        if worst >= OPENING_MARGIN_MM:
            return ends[0], ends[1]
        if worst > best_clear:
            best, best_clear = (ends[0], ends[1]), worst
    return None if walls is not None else best


def straight_pass(line: np.ndarray, d: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """The ends of the pass straight along ``d`` through ``line``, ``reach`` each way: where :func:`pass_ends` finds none."""
    return line - d * reach, line + d * reach


def pass_floats(entry: np.ndarray, line: np.ndarray, exit_: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The segments of a pass that a pass laid after it may not cross: its two floats and the chord between its ends.

    The stitch plan lays a pass that bends less than its straightness
    tolerance as one float from end to end (:mod:`embroform.stitches`).
    """
    return [(entry, line), (line, exit_), (entry, exit_)]


FLOAT_CANDIDATES = 8
"""End stitches whose floats are checked at a time, in the order of preference, where the first one's crosses the sheet."""


def _off_the_sheet(line, q, clear, k, own_skirt: Boxes, clearance) -> tuple[int, float]:
    """The end ``q[i]`` to take, of the free candidates ``k`` in order of preference, and its :func:`end_room`.

    The first candidate, unless its float crosses the sheet; then the first
    whose room is ``OPENING_MARGIN_MM`` (looked at ``FLOAT_CANDIDATES`` at a
    time), else the one with the most room among the first few that many.
    """
    room = end_room(line, q[k[:1]], own_skirt, clearance, clear[k[:1]])
    if room[0] >= min(float(clear[k[0]]), OPENING_MARGIN_MM):
        return int(k[0]), float(room[0])
    best, best_room = int(k[0]), float(room[0])
    for lo in range(0, len(k), FLOAT_CANDIDATES):
        kk = k[lo : lo + FLOAT_CANDIDATES]
        room = end_room(line, q[kk], own_skirt, clearance, clear[kk])
        good = np.flatnonzero(room >= OPENING_MARGIN_MM)
        if len(good):
            return int(kk[good[0]]), float(room[good[0]])
        if room.max() > best_room:
            best, best_room = int(kk[int(np.argmax(room))]), float(room.max())
        if lo >= 3 * FLOAT_CANDIDATES or clear[kk[-1]] < OPENING_MARGIN_MM:
            break
    return best, best_room


def capped_depth(
    index: SegmentIndex, polygon, points: np.ndarray, box: tuple, reach: float, inside_cap: float = np.inf, outside_cap: float = np.inf
) -> tuple[np.ndarray, np.ndarray]:
    """Depth of ``points`` (k, 2): distance to the nearest segment of ``index`` that meets ``box``, positive inside ``polygon``, capped.

    The depth is capped at ``inside_cap`` inside ``polygon`` and at
    ``-outside_cap`` outside it. ``box``, a pair of (2,) corners, contains
    every point with ``reach`` to spare, so every segment within ``reach``
    of a point meets it: the nearest segment is found through the index
    where it lies that near or the side is capped within ``reach``; only
    the points farther from the cut, on an uncapped side, are measured
    against all the segments that meet the box (none: an infinite depth).

    Returns
    -------
    depth : (k,) float64
    boxed : (k,) bool
        The points measured against the box's segments: their depth
        depends on the box, the others' on the point alone.
    """
    import shapely

    inside = shapely.contains_xy(polygon, points[:, 0], points[:, 1])
    cap = np.where(inside, inside_cap, outside_cap)
    dist = index.nearest(points, np.minimum(cap, reach))
    boxed = np.isinf(dist) & (cap > reach)
    if boxed.any():
        seg = index.meeting(*box)
        if len(seg):
            far = points[boxed][:, None, :]
            dist[boxed] = segment_distances(far, index.a[seg][None], index.d[seg][None], index.ll[seg][None]).min(axis=1)
    dist = np.minimum(dist, cap)
    return np.where(inside, dist, -dist), boxed


CLEARANCE_REACH_MM = 10.0
"""The pass ends' distance outside the cut is measured up to this far (the seats only compare nearer ones)."""


def clearance_outside(seg_a: np.ndarray, seg_b: np.ndarray, poly, index: SegmentIndex | None = None):
    """Signed distance outside ``poly`` (contour segments ``seg_a``-``seg_b``) of points (k, 2), mm, capped at ``CLEARANCE_REACH_MM``.

    A point deeper inside than ``CLEARANCE_REACH_MM`` is measured to the
    segments near the points asked about together (within that reach of
    their bounding box), and where there are none, the points count as
    ``CLEARANCE_REACH_MM`` outside. ``index``: the segments' index, where
    one is at hand. The function keeps every answer: the seating asks about
    the same pass ends again for every seat it tries nearby.
    """
    index = SegmentIndex(seg_a, seg_b) if index is None else index
    known: dict[bytes, np.ndarray] = {}

    def clearance(q: np.ndarray) -> np.ndarray:
        q = np.ascontiguousarray(q, dtype=np.float64).reshape(-1, 2)
        key = q.tobytes()
        if key not in known:
            known[key] = _clearance(q)
        return known[key].copy()

    def _clearance(q: np.ndarray) -> np.ndarray:
        box = (q.min(axis=0) - CLEARANCE_REACH_MM, q.max(axis=0) + CLEARANCE_REACH_MM)
        depth = capped_depth(index, poly, q, box, CLEARANCE_REACH_MM, outside_cap=CLEARANCE_REACH_MM)[0]
        if np.isinf(depth).any():  # no segment near the points at all
            return np.full(len(q), CLEARANCE_REACH_MM)
        return np.minimum(-depth, CLEARANCE_REACH_MM)

    return clearance
