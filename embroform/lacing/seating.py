"""Seat each tunnel where the fabric can hold it (paper sections 3.2 and 6.2).

A hollow edge tunnel is a bar 3.2 mm long across the boundary, reaching
``d_in`` (2 mm) into the patch and ``d_out`` (2 mm) beyond it. Its tie-in and
tie-off stitches sit on the inner edge of that bar. Laid naively, centred on
its merge point and square to the one contour edge it falls on, a tunnel at a
sharp corner of the cut has its inner corners outside the patch (a spike is
narrower than 2 mm there) or its outer corners on the neighbouring patch (the
two sides of a notch are closer than 2 mm there). The paper warns that too
little material under the tie-in tears (section 6.2).

:func:`seat_tunnels` therefore looks, for every tunnel, at positions up to
``seat_shift_mm`` along the contour from its merge point and at directions up
to ``seat_turn_deg`` off the local chord of the contour, never closer to a
neighbouring seat than the merge points' spacing rule asks (7 mm along the
contour, so that tunnels keep their order and each pass's end stitches stay
out of the next tunnel's skirt box) nor onto another tunnel's footprint. Where
the contour folds back at a corner, a seat that makes the string through one
tunnel meet the skirt box of another when they did not before must gain
``PASS_BLOCK_PENALTY_MM`` more room to be taken. The
tunnels with the least room choose first and may use all the slack their
neighbours leave. Each keeps the seat whose worst stitch has the most room: the
smallest of the inner stitches' depth inside the cut and the outer stitches'
distance outside it, each counted up to its full reach. Ties go to the
smallest move and turn, so a tunnel on a straight boundary stays where it was;
one that has 90 % of its reach where it is (``SETTLED``) is not moved at all.
A tunnel that finds no seat within ``seat_shift_mm`` that holds its tie-in
(:func:`holds_tie_in`: on a spike or a thin arm)
searches ``FAR_SHIFT`` times as far, still within its neighbours' slack; one
that finds none there either keeps its best seat and its room says so
Where no seat holds even then (an arm narrower than ``2 d_in``: from the
crossed side the inner stitches come too near the far side), the tunnel also
steps out across the contour by up to ``d_in / 2`` (``OUT_STEP_MM`` at a
time), so that its inner stitches sit nearer the arm's middle; an arm at
least ``d_in`` wide then holds them ``shallow_tie_in_mm`` deep. One that
holds nowhere keeps its best seat and its room says so
(:func:`embroform.lacing.points.merge_points` then drops or moves its set).

Last, every tunnel whose string has no entry or exit stitch in the opening
(:func:`embroform.lacing.passes.pass_ends`, the route's own rule: beside a
corner whose next side the tangent runs onto, or crowded by a neighbour whose
skirt box covers the opening) looks again within ``FAR_SHIFT`` times
``seat_shift_mm`` and its neighbours' slack for the nearest seat whose pass
ends lie in it, or failing that further out than now; its tie-in must still
hold (or keep its room) and no neighbour's pass ends may come nearer the sheet.
Then every two tunnels closer in a straight line than they keep apart along
the contour (round a concave corner) whose passes do not part
(:func:`_passes_part`: laid one after the other, either first, the second
has a pass that crosses none of the first's floats) move, the cheaper of the
two, to the nearest seat within that reach, further from the other, where
they part, under the same conditions and without parting any other
neighbour's pass from the moved one's.

The merge point itself (its contour edge, parameter and arc length) does not
move; only where its tunnel is stitched does.
"""

from __future__ import annotations

import numpy as np

from ..geometry2d import Segments, outward
from ..params import TunnelParams
from .nearest import SegmentIndex
from .passes import (
    FACE_CLEARANCE_MM,
    OPENING_MARGIN_MM,
    Boxes,
    capped_depth,
    clearance_outside,
    end_room,
    pass_ends,
    pass_floats,
    pass_neighbours,
    straight_pass,
    tunnel_boxes,
)

__all__ = ["Cut", "ends_on_sheet", "holds_tie_in", "pass_end_room", "seat_tunnels", "tunnel_room"]

SETTLED = 0.9
"""A tunnel with this fraction of its full reach where it is stays there unsearched."""

FAR_SHIFT = 2.0
"""A tunnel with no seat within ``seat_shift_mm`` that holds its tie-in (:func:`holds_tie_in`)
searches this many times as far along the contour."""

OUT_STEP_MM = 0.25
"""Step (mm) by which a tunnel on an arm too thin for its tie-in moves out across the contour,
up to ``d_in / 2``: its inner stitches then sit nearer the arm's middle (``d_in - out`` deep)."""

PASS_BLOCK_PENALTY_MM = 0.5
"""Room (mm) a seat must gain to be taken although it puts its string into a neighbour's skirt
box, or a neighbour's string into its own, where the merge point's own frame does not: fabric
under the tie-ins comes first, and the route's tilt search can often still clear the ends."""


def holds_tie_in(room: np.ndarray, tp: TunnelParams) -> np.ndarray:
    """Whether seats of the given room (:func:`tunnel_room`) hold their tie-ins.

    A seat holds when its worst stitch has at least ``shallow_tie_in_mm / d_in_mm``
    (a half) of its reach: a tie-in less deep than ``TunnelGeometry.shallow_tie_in_mm``
    has too little fabric under it (section 6.2).
    """
    geo = tp.geometry
    return np.asarray(room) >= geo.full_room_mm * geo.shallow_tie_in_mm / geo.d_in_mm - 1e-9


class Cut:
    """The cut contour made ready for the seating's measurements, to share among the calls on one contour.

    It keeps what it has measured: the seating asks again about the same
    seats, and about the same pass ends among the same neighbours, for
    every seat it tries nearby and every set it moves. Each answer is the
    one the measurement gives (a seat's room only where it depends on the
    seat alone, see :meth:`rooms`).

    Attributes
    ----------
    xy : (c, 2) float64
        The contour, mm.
    poly : shapely Polygon
        Inside it (made valid where the contour touches itself), prepared.
    index : SegmentIndex
        Its segments, from point ``e`` to ``e + 1``.
    clearance : callable
        :func:`embroform.lacing.passes.clearance_outside` of the contour,
        which keeps its answers too.
    """

    def __init__(self, contour_mm: np.ndarray) -> None:
        import shapely

        self.xy = np.asarray(contour_mm, dtype=np.float64)
        polygon = shapely.Polygon(self.xy)
        if not polygon.is_valid:
            polygon = polygon.buffer(0)
        shapely.prepare(polygon)
        self.poly = polygon
        seg_b = np.roll(self.xy, -1, axis=0)
        self.index = SegmentIndex(self.xy, seg_b)
        self.clearance = clearance_outside(self.xy, seg_b, polygon, self.index)
        # per tunnel geometry (held, so that its id stays its own) and per kind of answer
        self._known: dict[int, tuple[object, dict[str, dict]]] = {}

    def _table(self, geo, kind: str) -> dict:
        """The answers of one ``kind`` for tunnels of geometry ``geo``."""
        return self._known.setdefault(id(geo), (geo, {}))[1].setdefault(kind, {})

    def meet(self, c: np.ndarray, t: np.ndarray, oc: np.ndarray, ot: np.ndarray, tp: TunnelParams) -> np.ndarray:
        """:func:`_footprints_meet` of the frames ``c``, ``t`` among the tunnels ``oc``, ``ot``, kept per frame."""
        return self._among(_footprints_meet, c, t, oc, ot, tp)

    def blocked(self, c: np.ndarray, t: np.ndarray, oc: np.ndarray, ot: np.ndarray, tp: TunnelParams) -> np.ndarray:
        """:func:`_passes_blocked` of the frames ``c``, ``t`` among the tunnels ``oc``, ``ot``, kept per frame."""
        return self._among(_passes_blocked, c, t, oc, ot, tp)

    def _among(self, measure, c, t, oc, ot, tp: TunnelParams) -> np.ndarray:
        """(k,) bool: ``measure`` of each frame among the other tunnels, which it tests frame by frame."""
        known = self._table(tp.geometry, measure.__name__)
        others = oc.tobytes() + ot.tobytes()
        keys = [(others, row.tobytes()) for row in np.hstack([c, t])]
        miss = [j for j, key in enumerate(keys) if key not in known]
        if miss:
            known.update(zip((keys[j] for j in miss), measure(c[miss], t[miss], oc, ot, tp).tolist(), strict=True))
        return np.array([known[key] for key in keys], dtype=bool)

    def rooms(self, c: np.ndarray, a: np.ndarray, tp: TunnelParams) -> np.ndarray:
        """(k,) float64: :func:`_room` of the frames ``c``, ``a`` (k, 2) asked about together.

        A frame's room is kept where none of its stitches lies farther from
        the cut than the search reach on its uncapped side (:func:`capped_depth`),
        as then it depends on the frame alone; the others are measured with
        all the frames asked about, as :func:`_room` measures them.
        """
        known = self._table(tp.geometry, "room")
        keys = [row.tobytes() for row in np.hstack([c, a])]
        miss = [j for j, key in enumerate(keys) if key not in known]
        if miss:
            room, alone = _room(c[miss], a[miss], self.index, self.poly, tp)
            if not alone.all():
                room, alone = _room(c, a, self.index, self.poly, tp)
                for key, r, keep in zip(keys, room.tolist(), alone.tolist(), strict=True):
                    if keep:
                        known[key] = r
                return room
            known.update(zip((keys[j] for j in miss), room.tolist(), strict=True))
        return np.array([known[key] for key in keys], dtype=np.float64)

    def ends_room(self, i: int, c: np.ndarray, t: np.ndarray, centre: np.ndarray, tangent: np.ndarray, geo) -> float:
        """:func:`_ends_room` of tunnel ``i`` at ``c`` along ``t``, kept for the same tunnels about it (:func:`pass_neighbours`)."""
        known = self._table(geo, "ends")
        cc, tt, _, line = _with_seat(i, c, t, centre, tangent, geo)
        near = pass_neighbours(line, geo.reach_mm, geo.skirt_box, cc)
        key = (cc[near].tobytes(), tt[near].tobytes(), int(np.searchsorted(near, i)))
        if key not in known:
            known[key] = _ends_room(i, c, t, centre, tangent, self.clearance, geo)
        return known[key]

    def parts(self, i: int, j: int, centre: np.ndarray, tangent: np.ndarray, geo) -> bool:
        """:func:`_passes_part` of tunnels ``i`` and ``j``, kept for the same tunnels about them (:func:`pass_neighbours`)."""
        known = self._table(geo, "parts")
        nn = outward(tangent)
        lines = centre[[i, j]] + nn[[i, j]] * geo.pass_offset_mm
        near = np.union1d(*(pass_neighbours(q, geo.reach_mm, geo.skirt_box, centre) for q in lines))
        key = (centre[near].tobytes(), tangent[near].tobytes(), int(np.searchsorted(near, i)), int(np.searchsorted(near, j)))
        if key not in known:
            known[key] = _passes_part(i, j, centre, tangent, self.clearance, geo)
        return known[key]


def pass_end_room(
    contour_mm: np.ndarray,
    centre: np.ndarray,
    tangent: np.ndarray,
    tp: TunnelParams,
    which: np.ndarray | None = None,
    cut: Cut | None = None,
) -> np.ndarray:
    """(k,) float64: how far outside the cut the nearer pass end of each seated tunnel lies, mm.

    The pass ends are the route's (:func:`embroform.lacing.passes.pass_ends`)
    among all the tunnels as seated; -inf where no pass has both ends
    outside every skirt box. ``which`` picks the tunnels asked about (all by
    default); ``cut``, the :class:`Cut` of ``contour_mm`` where one is at hand.
    """
    cut = Cut(contour_mm) if cut is None else cut
    c = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    t = np.asarray(tangent, dtype=np.float64).reshape(-1, 2)
    ask = range(len(c)) if which is None else np.asarray(which).reshape(-1).tolist()
    return np.array([cut.ends_room(i, c[i], t[i], c, t, tp.geometry) for i in ask])


def ends_on_sheet(ends_room: np.ndarray) -> np.ndarray:
    """Whether pass ends of the given room (:func:`pass_end_room`) lie on the sheet.

    On the sheet means more than ``OPENING_MARGIN_MM`` inside the cut, the
    depth from which ``lacing_penetrations_in_sheet`` counts a penetration
    (../shared/docs/lacing.md); such a tunnel's seat has no pass in the opening.
    """
    return np.asarray(ends_room) < -OPENING_MARGIN_MM


def _at_arc(xy: np.ndarray, arc: np.ndarray, s: np.ndarray) -> np.ndarray:
    """(k, 2) float64: the points at arc lengths ``s`` (wrapped) along a closed contour."""
    n = len(xy)
    s = np.mod(s, float(arc[-1]))
    e = np.clip(np.searchsorted(arc, s, side="right") - 1, 0, n - 1)
    a, b = xy[e], xy[(e + 1) % n]
    t = ((s - arc[e]) / np.maximum(arc[e + 1] - arc[e], 1e-12))[:, None]
    return a + t * (b - a)


def tunnel_room(centre: np.ndarray, tangent: np.ndarray, contour_mm: np.ndarray, tp: TunnelParams) -> np.ndarray:
    """(t,) float64: each tunnel's room, mm; ``d_in``/``d_out``-capped, negative when a stitch is on the wrong side.

    The room of a tunnel is the smallest, over its stitches, of the inner
    stitches' depth inside the contour and the outer stitches' distance
    outside it, each relative to its full reach (``d_in`` and ``d_out``), in
    mm of the smaller reach.
    """
    return _tunnel_rooms(centre, tangent, Cut(contour_mm), tp)


def _tunnel_rooms(centre: np.ndarray, tangent: np.ndarray, cut: Cut, tp: TunnelParams) -> np.ndarray:
    """:func:`tunnel_room` of each tunnel, measured on ``cut``."""
    c = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
    a = np.asarray(tangent, dtype=np.float64).reshape(-1, 2)
    # one tunnel at a time: _room looks only at the contour segments near the frames it is given
    return np.array([cut.rooms(c[i : i + 1], a[i : i + 1], tp)[0] for i in range(len(c))])


def _room(c: np.ndarray, a: np.ndarray, index: SegmentIndex, poly, tp: TunnelParams) -> tuple[np.ndarray, np.ndarray]:
    """Room (see :func:`tunnel_room`) of candidate frames ``c`` (k, 2) with tangents ``a`` (k, 2).

    Also (k,) bool: the frames whose room depends on theirs alone, none of
    their stitches measured to the contour near all the frames together
    (:func:`embroform.lacing.passes.capped_depth`).
    """
    geo = tp.geometry
    s, (inner, outer) = geo.stations_mm, geo.box()[2:]
    nrm = outward(a)
    base = c[:, None, :] + s[None, :, None] * a[:, None, :]
    pin = (base + inner * nrm[:, None, :]).reshape(-1, 2)
    pout = (base + outer * nrm[:, None, :]).reshape(-1, 2)
    # the segments within this reach of a stitch (or of any of them, where none lies within it of one)
    reach = geo.half_length_mm + max(geo.d_in_mm, geo.d_out_mm) + 1.0
    box = (np.minimum(pin.min(axis=0), pout.min(axis=0)) - reach, np.maximum(pin.max(axis=0), pout.max(axis=0)) + reach)
    unit = geo.full_room_mm
    k = len(c)
    depth_in, boxed_in = capped_depth(index, poly, pin, box, reach, inside_cap=geo.d_in_mm)
    depth_out, boxed_out = capped_depth(index, poly, pout, box, reach, outside_cap=geo.d_out_mm)
    din = np.minimum(depth_in / geo.d_in_mm, 1.0).reshape(k, -1).min(axis=1)
    dout = np.minimum(-depth_out / geo.d_out_mm, 1.0).reshape(k, -1).min(axis=1)
    alone = ~(boxed_in.reshape(k, -1).any(axis=1) | boxed_out.reshape(k, -1).any(axis=1))
    return unit * np.minimum(din, dout), alone


def _footprints_meet(c: np.ndarray, t: np.ndarray, oc: np.ndarray, ot: np.ndarray, tp: TunnelParams) -> np.ndarray:
    """(k,) bool: whether each candidate footprint meets any of the other tunnels' footprints."""
    import shapely

    others = shapely.union_all(tp.geometry.footprints(oc, ot))
    return shapely.intersects(tp.geometry.footprints(c, t), others)


def _skirts_and_passes(c: np.ndarray, t: np.ndarray, tp: TunnelParams) -> tuple[np.ndarray, np.ndarray]:
    """(k,) shapely skirt boxes and (k,) pass lines of tunnels centred at ``c`` along ``t``.

    The skirt box is the footprint grown by ``skirt_margin_mm`` all round; the
    pass line is the string's straight run through the tunnel, ``d_out / 2``
    beyond the cut, out to its end stitches.
    """
    import shapely

    geo = tp.geometry
    skirts = geo.footprints(c, t, grow=geo.skirt_margin_mm)
    n = outward(t)
    reach = geo.reach_mm
    mid = c + n * geo.pass_offset_mm
    passes = shapely.linestrings(np.stack([mid - reach * t, mid + reach * t], axis=1))
    return skirts, passes


def _passes_blocked(c: np.ndarray, t: np.ndarray, oc: np.ndarray, ot: np.ndarray, tp: TunnelParams) -> np.ndarray:
    """(k,) bool: whether a candidate's pass runs into another tunnel's skirt box, or another's into its."""
    import shapely

    skirts, passes = _skirts_and_passes(c, t, tp)
    o_skirts, o_passes = _skirts_and_passes(oc, ot, tp)
    return shapely.intersects(passes, shapely.union_all(o_skirts)) | shapely.intersects(skirts, shapely.union_all(o_passes))


def _score(c, t, shift, turn, out, room, others, cut: Cut, tp: TunnelParams) -> np.ndarray:
    """(k,) float64: how good each candidate seat is; the best is taken.

    Full room is full room (rounded to 0.01 mm): then the smallest move, step
    out and turn win. ``others`` is ``(centres, tangents, own_blocked)`` of the
    neighbouring tunnels: a seat whose footprint meets one of theirs is out; one
    whose string and a neighbour's skirt box meet loses ``PASS_BLOCK_PENALTY_MM``
    unless the merge point's own frame (``own_blocked``) already does.
    """
    oc, ot, own_blocked = others
    sc = np.round(room, 2) - 1e-3 * (np.abs(shift) + out) - 1e-4 * np.degrees(np.abs(turn))
    if len(oc):
        if not own_blocked:
            sc[cut.blocked(c, t, oc, ot, tp)] -= PASS_BLOCK_PENALTY_MM
        sc[cut.meet(c, t, oc, ot, tp)] = -np.inf
    return sc


def seat_tunnels(
    contour_mm: np.ndarray,
    point_arc: np.ndarray,
    point_xy: np.ndarray,
    point_tangent: np.ndarray,
    tp: TunnelParams,
    keep_apart_mm: float | None = None,
    open_ends: bool = True,
    cut: Cut | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where to stitch each merge point's tunnel.

    Parameters
    ----------
    contour_mm : (c, 2) float
        The cut contour, counter-clockwise, mm.
    point_arc : (p,) float
        Arc length of each merge point from contour point 0, mm.
    point_xy, point_tangent : (p, 2) float
        Merge points and their contour tangents (counter-clockwise).
    tp : TunnelParams
        Dimensions, ``seat_shift_mm`` and ``seat_turn_deg``.
    keep_apart_mm : float, optional
        Closest two seats may come along the contour; default the merge
        points' own spacing rule (``TunnelGeometry.spacing_mm``, 7 mm), so that
        each pass's end stitches stay out of the neighbouring tunnel's skirt
        box.
    open_ends : bool
        Move a tunnel whose pass has no entry and exit stitch in the opening
        where one has (:func:`_open_the_ends`); False when only the rooms
        are asked for.
    cut : Cut, optional
        The :class:`Cut` of ``contour_mm``, where one is at hand (it keeps
        the pass ends' clearances for the next call on the same contour).

    Returns
    -------
    centre : (p, 2) float64
        Tunnel centres: on the contour, or up to ``d_in / 2`` beyond it on a
        thin arm.
    tangent : (p, 2) float64
        Unit vectors along the tunnel (close to the contour's direction).
    room : (p,) float64
        The chosen seat's room (see :func:`tunnel_room`).
    """
    xy = np.asarray(contour_mm, dtype=np.float64)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1))])
    total = float(arc[-1])
    parc = np.asarray(point_arc, dtype=np.float64)
    pxy = np.asarray(point_xy, dtype=np.float64).reshape(-1, 2)
    ptan = np.asarray(point_tangent, dtype=np.float64).reshape(-1, 2)
    m = len(parc)
    centre, tangent, room = pxy.copy(), ptan.copy(), np.zeros(m)
    if m == 0 or total <= 0:
        return centre, tangent, room
    cut = Cut(xy) if cut is None else cut
    # neighbours along the contour (cyclic); seats are tracked by their signed arc offset
    by_arc = np.argsort(parc, kind="stable")
    rank = np.empty(m, dtype=np.int64)
    rank[by_arc] = np.arange(m)
    prev_of = by_arc[(rank - 1) % m]
    next_of = by_arc[(rank + 1) % m]
    offset = np.zeros(m)

    def gap(a: int, b: int) -> float:
        """Arc from seat ``a`` forward to seat ``b`` (the whole contour for a single tunnel)."""
        if a == b:
            return total
        return float((parc[b] + offset[b] - parc[a] - offset[a]) % total)

    geo = tp.geometry
    max_turn = np.deg2rad(max(tp.seat_turn_deg, 0.0))
    half = geo.half_length_mm
    keep_apart = keep_apart_mm if keep_apart_mm is not None else geo.spacing_mm
    full = geo.full_room_mm

    def frames(s0: float, shifts: np.ndarray, turns: np.ndarray, fallback: np.ndarray):
        """Candidate centres, tangents, signed shifts and signed turns for shifts x turns around arc ``s0``."""
        c = _at_arc(xy, arc, s0 + shifts)
        chord = _at_arc(xy, arc, s0 + shifts + half) - _at_arc(xy, arc, s0 + shifts - half)
        chord[np.linalg.norm(chord, axis=1) <= 1e-9] = fallback
        chord /= np.linalg.norm(chord, axis=1, keepdims=True)
        ang = (np.arctan2(chord[:, 1], chord[:, 0])[:, None] + turns[None, :]).reshape(-1)
        return (
            np.repeat(c, len(turns), axis=0),
            np.stack([np.cos(ang), np.sin(ang)], axis=1),
            np.repeat(shifts, len(turns)),
            np.tile(turns, len(shifts)),
        )

    def grid(lo: float, hi: float, step: float) -> np.ndarray:
        g = np.concatenate([np.arange(0.0, -lo - 1e-9, -step)[1:], np.arange(0.0, hi + 1e-9, step)])
        return np.unique(np.concatenate([g, [-lo, hi]]))

    # coarse (0.5 mm, 10 degrees), then fine (0.25 mm, 5 degrees) around the best coarse seat
    coarse_turns = np.unique(np.concatenate([np.arange(0.0, max_turn + 1e-9, np.deg2rad(10.0)), [max_turn]]))
    coarse_turns = np.unique(np.concatenate([-coarse_turns, coarse_turns]))
    room[:] = _tunnel_rooms(pxy, ptan, cut, tp)
    # the tunnels with least room choose first; each may use all the slack its neighbours leave
    for i in (int(k) for k in np.argsort(room, kind="stable")):
        here = room[i]
        if here >= SETTLED * full:  # room enough where it is: a tunnel only moves off a sharp corner
            break
        for shift in (tp.seat_shift_mm, FAR_SHIFT * tp.seat_shift_mm):
            lim_lo = min(shift, max(0.0, gap(int(prev_of[i]), i) - keep_apart))
            lim_hi = min(shift, max(0.0, gap(i, int(next_of[i])) - keep_apart))
            c, t, sh, tu = frames(parc[i], grid(lim_lo, lim_hi, 0.5), coarse_turns, ptan[i])
            r = cut.rooms(c, t, tp)
            if holds_tie_in(r.max(), tp):  # its tie-in holds within this reach: search no further
                break
        k = int(np.argmax(np.round(r, 2) - 1e-3 * np.abs(sh) - 1e-4 * np.degrees(np.abs(tu))))
        fine_s = np.unique(np.clip(sh[k] + np.arange(-0.5, 0.51, 0.25), -lim_lo, lim_hi))
        fine_t = np.unique(np.clip(tu[k] + np.deg2rad(np.arange(-10.0, 10.1, 5.0)), -max_turn, max_turn))
        c2, t2, sh2, tu2 = frames(parc[i], fine_s, fine_t, ptan[i])
        # the merge point's own frame first: kept unless something has more room
        cand_c = np.vstack([pxy[i : i + 1], c, c2])
        cand_t = np.vstack([ptan[i : i + 1], t, t2])
        cand_shift = np.concatenate([[0.0], sh, sh2])
        cand_turn = np.concatenate([[0.0], tu, tu2])
        r_all = np.concatenate([[here], r, cut.rooms(c2, t2, tp)])
        # never onto another tunnel: a seat whose footprint meets a neighbour's (across a notch) is out;
        # nor where its string and a neighbour's skirt box would meet when they do not at the merge point
        # (two tunnels turning toward each other across a corner leave no room for the end stitches)
        near = np.flatnonzero(np.linalg.norm(centre - pxy[i], axis=1) < FAR_SHIFT * tp.seat_shift_mm + 3 * geo.length_mm)
        near = near[near != i]
        own_blocked = bool(len(near)) and bool(cut.blocked(pxy[i : i + 1], ptan[i : i + 1], centre[near], tangent[near], tp)[0])
        others = (centre[near], tangent[near], own_blocked)
        score = _score(cand_c, cand_t, cand_shift, cand_turn, 0.0, r_all, others, cut, tp)
        score[0] = np.round(here, 2) + 1e-3  # the merge point's own frame stays possible and wins ties
        best = int(np.argmax(score))
        if not holds_tie_in(r_all[best], tp):  # a thin arm: step out until the tie-ins sit within it
            ws = OUT_STEP_MM * np.arange(1, round(0.5 * geo.d_in_mm / OUT_STEP_MM) + 1)
            nrm = outward(cand_t)
            k0 = len(cand_c)
            out_c = np.vstack([cand_c + w * nrm for w in ws])
            out_t = np.tile(cand_t, (len(ws), 1))
            out_sh, out_tu = np.tile(cand_shift, len(ws)), np.tile(cand_turn, len(ws))
            out_w = np.repeat(ws, k0)
            out_r = cut.rooms(out_c, out_t, tp)
            score = np.concatenate([score, _score(out_c, out_t, out_sh, out_tu, out_w, out_r, others, cut, tp)])
            cand_c, cand_t = np.vstack([cand_c, out_c]), np.vstack([cand_t, out_t])
            cand_shift, r_all = np.concatenate([cand_shift, out_sh]), np.concatenate([r_all, out_r])
            best = int(np.argmax(score))
        centre[i], tangent[i], room[i] = cand_c[best], cand_t[best], r_all[best]
        offset[i] = cand_shift[best]
    if not open_ends:
        return centre, tangent, room

    def moves(i: int):
        """Seats for tunnel ``i`` within ``FAR_SHIFT`` times ``seat_shift_mm`` and its neighbours' slack, and their cost."""
        lim_lo = min(FAR_SHIFT * tp.seat_shift_mm, max(0.0, gap(int(prev_of[i]), i) - keep_apart))
        lim_hi = min(FAR_SHIFT * tp.seat_shift_mm, max(0.0, gap(i, int(next_of[i])) - keep_apart))
        c, t, sh, tu = frames(parc[i], grid(lim_lo, lim_hi, 0.5), coarse_turns, ptan[i])
        return c, t, sh, np.abs(sh) + 0.01 * np.degrees(np.abs(tu))

    def take(i: int, c, t, sh, k: int) -> None:
        centre[i], tangent[i], room[i] = c[k], t[k], cut.rooms(c[k : k + 1], t[k : k + 1], tp)[0]
        offset[i] = sh[k]

    for i in range(m):
        if cut.ends_room(i, centre[i], tangent[i], centre, tangent, geo) >= OPENING_MARGIN_MM:
            continue
        c, t, sh, cost = moves(i)
        k = _open_the_ends(i, c, t, cost, centre, tangent, room[i], cut, tp)
        if k is not None:
            take(i, c, t, sh, k)
    for i, j in _crowded(centre, keep_apart):
        if cut.parts(i, j, centre, tangent, geo):
            continue
        found = []  # the cheaper of the two tunnels' moves
        for a, b in ((i, j), (j, i)):
            c, t, sh, cost = moves(a)
            k = _part_the_passes(a, b, c, t, cost, centre, tangent, room[a], cut, tp)
            if k is not None:
                found.append((cost[k], a, c, t, sh, k))
        if found:
            _, a, *seat = min(found, key=lambda f: f[0])
            take(a, *seat)
    return centre, tangent, room


def _with_seat(i: int, c: np.ndarray, t: np.ndarray, centre: np.ndarray, tangent: np.ndarray, geo) -> tuple:
    """The tunnels' centres, tangents and normals (t, 2) with tunnel ``i`` at ``c`` along ``t``, and its pass's line (2,)."""
    cc, tt = centre.copy(), tangent.copy()
    cc[i], tt[i] = c, t
    nn = outward(tt)
    return cc, tt, nn, cc[i] + nn[i] * geo.pass_offset_mm


def _lay(i: int, cc: np.ndarray, tt: np.ndarray, nn: np.ndarray, boxes, clearance, geo, walls: Segments | None = None):
    """Tunnel ``i``'s pass ends by :func:`embroform.lacing.passes.pass_ends` among the tunnels ``cc``, ``tt``, ``nn``
    (``boxes``: their :func:`embroform.lacing.passes.tunnel_boxes`), and its line."""
    foot, skirt = boxes
    line = cc[i] + nn[i] * geo.pass_offset_mm
    args = (line, tt[i], nn[i], geo.reach_mm, geo.half_length_mm, geo.pass_offset_mm - FACE_CLEARANCE_MM, skirt, foot, i, clearance)
    return pass_ends(*args, walls=walls), line


def _ends_room(i: int, c: np.ndarray, t: np.ndarray, centre: np.ndarray, tangent: np.ndarray, clearance, geo) -> float:
    """How far outside the cut the nearer of tunnel ``i``'s pass ends lies with the tunnel at ``c`` along ``t``.

    The ends are the route's (:func:`embroform.lacing.passes.pass_ends`),
    among the other tunnels as seated in ``centre`` and ``tangent``, each
    counted no further out than its float (:func:`embroform.lacing.passes.end_room`);
    -inf where no pass has both ends outside every skirt box.
    """
    cc, tt, nn, _ = _with_seat(i, c, t, centre, tangent, geo)
    ends, line = _lay(i, cc, tt, nn, tunnel_boxes(cc, tt, nn, geo), clearance, geo)
    if ends is None:
        return -np.inf
    own = Boxes(cc[i : i + 1], tt[i : i + 1], nn[i : i + 1], geo.skirt_box[None])
    return float(end_room(line, np.array(ends), own, clearance).min())


def _passes_part(i: int, j: int, centre: np.ndarray, tangent: np.ndarray, clearance, geo) -> bool:
    """Whether tunnels ``i`` and ``j`` can have their passes laid one after the other, either one first.

    The route lays the passes in lacing order, which the seating does not
    know: the first takes its plain pass (:func:`embroform.lacing.passes.pass_ends`,
    else the straight one), the second one that crosses none of the
    first's floats (:func:`embroform.lacing.passes.pass_floats`). Two
    tunnels turning toward each other round a concave corner can leave no
    such pair: every end of the one lies beyond the other.
    """
    nn = outward(tangent)
    boxes = tunnel_boxes(centre, tangent, nn, geo)
    for a, b in ((i, j), (j, i)):
        ends, line = _lay(a, centre, tangent, nn, boxes, clearance, geo)
        if ends is None:
            ends = straight_pass(line, tangent[a], geo.reach_mm)
        walls = Segments(*np.array(pass_floats(ends[0], line, ends[1])).transpose(1, 0, 2))
        if _lay(b, centre, tangent, nn, boxes, clearance, geo, walls)[0] is None:
            return False
    return True


def _crowded(centre: np.ndarray, keep_apart: float) -> list[tuple[int, int]]:
    """The pairs of tunnels whose centres lie closer than ``keep_apart`` in a straight line (round a corner, across a slit)."""
    from scipy.spatial import cKDTree

    return sorted(tuple(map(int, p)) for p in cKDTree(centre).query_pairs(keep_apart - 1e-9))


def _open_the_ends(i, c, t, cost, centre, tangent, room_now, cut: Cut, tp: TunnelParams) -> int | None:
    """The candidate seat ``(c[k], t[k])`` that puts tunnel ``i``'s pass ends furthest into the opening, or None.

    A tunnel beside a corner or a slit, crowded by a neighbour, can have
    no entry or exit stitch outside the cut: the tangent runs onto the next
    patch, or the neighbour's skirt box covers the opening. Of the seats
    :func:`_movable` allows, the first by ``cost`` (move and turn) whose
    ends lie ``OPENING_MARGIN_MM`` outside the cut wins; where none does,
    the one whose nearer end lies furthest out, if that is further out
    than now.
    """
    geo = tp.geometry
    order, keep = _movable(i, c, t, cost, centre, tangent, room_now, cut, tp)
    best, best_room = None, cut.ends_room(i, centre[i], tangent[i], centre, tangent, geo)
    for k in order:
        here = cut.ends_room(i, c[k], t[k], centre, tangent, geo)
        if here > best_room + 1e-6 and _keeps_neighbours(i, c[k], t[k], centre, tangent, keep, cut, geo):
            best, best_room = k, here
            if here >= OPENING_MARGIN_MM:
                break
    return best


def _part_the_passes(i, j, c, t, cost, centre, tangent, room_now, cut: Cut, tp: TunnelParams) -> int | None:
    """The first candidate seat ``(c[k], t[k])`` by ``cost`` at which tunnel ``i``'s pass and tunnel ``j``'s part, or None.

    Parting is :func:`_passes_part`. The seat must lie further from ``j``
    than ``i`` does now and be one :func:`_movable` allows, with ``i``'s
    own ends no nearer the sheet than now (or than ``OPENING_MARGIN_MM``
    outside it), and every other neighbour's pass that parts from ``i``'s
    now must still part from it.
    """
    geo = tp.geometry
    order, keep = _movable(i, c, t, cost, centre, tangent, room_now, cut, tp)
    apart = np.linalg.norm(c - centre[j], axis=1) > np.linalg.norm(centre[i] - centre[j]) + 1e-9
    order = [k for k in order if apart[k]]
    floor = min(OPENING_MARGIN_MM, cut.ends_room(i, centre[i], tangent[i], centre, tangent, geo))
    crowd = [b for b in np.flatnonzero(np.linalg.norm(centre - centre[i], axis=1) < geo.spacing_mm).tolist() if b not in (i, j)]
    parted = [b for b in crowd if cut.parts(i, b, centre, tangent, geo)]
    for k in order:
        moved_c, moved_t, _, _ = _with_seat(i, c[k], t[k], centre, tangent, geo)
        if not all(cut.parts(i, b, moved_c, moved_t, geo) for b in (j, *parted)):
            continue
        if cut.ends_room(i, c[k], t[k], centre, tangent, geo) >= floor - 1e-6 and _keeps_neighbours(i, c[k], t[k], centre, tangent, keep, cut, geo):
            return k
    return None


def _movable(i, c, t, cost, centre, tangent, room_now, cut: Cut, tp: TunnelParams) -> tuple[list[int], dict[int, float]]:
    """The candidate seats tunnel ``i`` may move to, by ``cost``, and the room its neighbours' ends must keep.

    A seat counts only if its tie-in holds (or has no less room than now)
    and its footprint meets no other. Each neighbour's ends must stay as far
    out as they are, or ``OPENING_MARGIN_MM`` outside the cut
    (:func:`_keeps_neighbours`).
    """
    geo = tp.geometry
    r = cut.rooms(c, t, tp)
    near = np.flatnonzero(np.linalg.norm(centre - centre[i], axis=1) < 4.0 * geo.spacing_mm)
    near = near[near != i]
    ok = holds_tie_in(r, tp) | (r >= room_now - 1e-9)
    if len(near):
        ok &= ~cut.meet(c, t, centre[near], tangent[near], tp)
    keep = {j: min(OPENING_MARGIN_MM, cut.ends_room(j, centre[j], tangent[j], centre, tangent, geo)) for j in near.tolist()}
    return np.flatnonzero(ok)[np.argsort(cost[ok], kind="stable")].tolist(), keep


def _keeps_neighbours(i, c, t, centre, tangent, keep: dict[int, float], cut: Cut, geo) -> bool:
    """Whether, with tunnel ``i`` moved to ``c`` along ``t``, every neighbour's ends lie as far out as ``keep`` asks."""
    moved_c, moved_t, _, _ = _with_seat(i, c, t, centre, tangent, geo)
    return all(cut.ends_room(j, centre[j], tangent[j], moved_c, moved_t, geo) >= lim - 1e-6 for j, lim in keep.items())
