"""The stitch plan: the lacing route and the tunnels as machine records (paper 3.1-3.3).

A :class:`StitchPlan` is an ordered list of records ``(x, y, kind)`` in
millimetres, in the hoop frame (the hoop centre at (0, 0), y up), in two
colour blocks:

1. **lacing** (purple): very sparse stitches, one penetration per stitch point
   of the route, with the top thread floating in between (several centimetres
   is normal, section 3.1). The float is one ``STITCH`` record; the encoder of
   each file format turns a move longer than the format allows into jump
   records ending in that one penetration (see ``embroform.export``). A
   lacing of several pull-up strings (:mod:`embroform.lacing.strings`) is
   one run of stitches per string, each string's last penetration the end
   of its tail, then a ``TRIM`` and a ``JUMP`` to the next string's first
   penetration: the only trims in the block.
2. **tunnels** (red), after one colour change whose instruction tells the
   operator to change the top thread and to swap the removable (or
   water-soluble) lacing bobbin for normal bobbin thread.

Each hollow edge tunnel (sections 3.2 and 3.3, Figure 3) is, in the tunnel's
own frame (``s`` along the boundary, ``c`` across it, positive outward)::

    outer line  c = +d_out    O(s1)     O(s3)      O(s4)  ...
    inner line  c = -d_in   I(s0) I(s2)  I(s4)

with ``s_k = -L/2 + k g`` (``L`` the tunnel length 3.2 mm, ``g`` the stitch
gap 0.8 mm, so five stations). The needle makes: tie-in ``I(s0) I(s1) I(s0)``
(two 0.8 mm stitches on the patch, ``d_in`` inside the boundary); the first
zig-zag ``O(s1) I(s2) O(s3) I(s4)``; a closing leg to ``O(s4)``; the second
zig-zag back on the complementary stations ``I(s3) O(s2) I(s1) O(s0)``; a
closing leg to ``I(s0)``; tie-off ``I(s1) I(s0)``. Every line across the
string then has a penetration every 0.8 mm, the legs cross the string
(which runs along the boundary through the tunnel) and the part beyond the
boundary is hollow once the stabiliser is washed away. A tunnel starts and
ends at the same point, so travel between tunnels is one jump (with a trim
before it when the gap is longer than ``params.stitch.trim_gap_mm``).

The tunnels' span across the string is ``d_in + d_out`` (4 mm at the paper's
values, its Figure 12 names them the tunnel's width on and off the patch);
``TunnelParams.width_mm`` (3 mm) is the span of a plain tunnel over a sliding
string inside a patch (``TunnelSpec(edge=False)``, section 3.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np

from .errors import StageError
from .fabrication import COLOUR_STOP_INSTRUCTION
from .geometry2d import polyline_length
from .params import Params, StitchParams, TunnelParams
from .progress import NEVER, CancelToken, Progress, no_progress
from .results import freeze


class StitchPlanError(StageError):
    """The route or the tunnels cannot become a stitch plan."""

    stage = "stitches"


class StitchKind(IntEnum):
    """Kind of one stitch-plan record."""

    STITCH = 0
    """Move to (x, y) and penetrate there (the move may be a long float)."""
    JUMP = 1
    """Move the frame to (x, y) without penetrating."""
    TRIM = 2
    """Cut the threads at the current position."""
    COLOR_CHANGE = 3
    """Stop for the colour change (the operator's instruction applies)."""
    END = 4
    """End of the design."""


LACING_COLOUR = "#7b2d8e"
"""Purple, as in the paper's figures."""
TUNNEL_COLOUR = "#d0202a"
"""Red, as in the paper's figures."""


EXP_MAX_MOVE_UNITS = 127
"""EXP's largest move per record in 0.1 mm; the plan's jump figure uses it."""

STRAIGHT_TOLERANCE_MM = 0.3
"""A run between stitch points that stays this close to its chord is straight."""
CORNER_DEG = 20.0
"""A route vertex turning more than this holds the thread with a stitch."""
_DUPLICATE_MM = 0.05


# ------------------------------------------------------------------ inputs


def _vec2(value: Any, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=np.float64).reshape(-1)
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        raise StitchPlanError(f"A tunnel's {name} must be two finite numbers, got {value!r}.")
    return freeze(a.copy())


@dataclass(frozen=True)
class TunnelSpec:
    """Where one tunnel goes (an output of the route stage).

    Attributes
    ----------
    position : (2,) float
        The point on the boundary, mm, hoop frame.
    across : (2,) float
        Unit vector across the boundary, from inside the patch to outside.
    along : (2,) float
        Unit vector along the boundary (the string's direction in the tunnel).
    merge_set : int
        The merge set this tunnel belongs to.
    edge : bool
        A hollow edge tunnel reaching ``d_in`` inside and ``d_out`` beyond the
        boundary (default); ``False`` for a plain tunnel of ``width_mm`` over
        a sliding string inside a patch.
    """

    position: np.ndarray
    across: np.ndarray
    along: np.ndarray
    merge_set: int
    edge: bool = True

    def __post_init__(self) -> None:
        for name in ("position", "across", "along"):
            object.__setattr__(self, name, _vec2(getattr(self, name), name))
        for name in ("across", "along"):
            n = float(np.hypot(*getattr(self, name)))
            if abs(n - 1.0) > 1e-6:
                raise StitchPlanError(
                    f"A tunnel's {name} vector must have unit length, it has length {n:.6g}."
                )
        if abs(float(self.across @ self.along)) > 1e-3:
            raise StitchPlanError(
                f"Tunnel of merge set {self.merge_set}: 'across' and 'along' must be perpendicular."
            )


# ------------------------------------------------------------------ result


@dataclass(frozen=True)
class StitchPlan:
    """Ordered machine records in mm, hoop frame, in two colour blocks.

    Attributes
    ----------
    xy : (n, 2) float64
        Record positions, mm (for TRIM, COLOR_CHANGE and END: the current position).
    kinds : (n,) int8
        :class:`StitchKind` of each record.
    block_starts : (2,) int64
        First record of each colour block (lacing at 0, tunnels right after
        the colour change).
    colours : tuple of str
        ``#rrggbb`` per block.
    colour_names : tuple of str
        ``("lacing", "tunnels")``.
    colour_stop_instruction : str
        What the operator does at the colour stop.
    tunnel_ranges : (m, 2) int64
        ``[first, stop)`` record indices of each tunnel's stitches; the first
        ``tie_in_count`` records of a range are its tie-in stitches.
    tunnel_merge_sets : (m,) int64
        Merge set of each tunnel, in stitching order.
    tie_in_count : int
    figures : dict
        ``stitches``, ``lacing_stitches``, ``tunnel_stitches``, ``jumps`` (jump
        records at EXP's 12.7 mm limit), ``trims``, ``colour_changes``,
        ``tunnels``, ``lacing_stitches_in_skirts`` (route stitch points inside a
        tunnel's skirt box: should be 0), ``lacing_length_mm``, ``longest_float_mm``,
        ``design_width_mm``, ``design_height_mm``, ``embroidery_minutes``.
    """

    xy: np.ndarray
    kinds: np.ndarray
    block_starts: np.ndarray
    colours: tuple[str, ...]
    colour_names: tuple[str, ...]
    colour_stop_instruction: str
    tunnel_ranges: np.ndarray
    tunnel_merge_sets: np.ndarray
    tie_in_count: int
    figures: dict[str, Any] = field(default_factory=dict)

    @property
    def colour_change_index(self) -> int:
        """Index of the one COLOR_CHANGE record."""
        return int(np.flatnonzero(self.kinds == StitchKind.COLOR_CHANGE)[0])

    def penetrations(self) -> np.ndarray:
        """(p, 2) float64: positions of every needle penetration, in order."""
        return self.xy[self.kinds == StitchKind.STITCH]

    def block_penetrations(self, block: int) -> np.ndarray:
        """(p, 2) float64: penetrations of colour block 0 (lacing) or 1 (tunnels)."""
        stop = (
            len(self.kinds)
            if block == len(self.block_starts) - 1
            else int(self.block_starts[block + 1])
        )
        sl = slice(int(self.block_starts[block]), stop)
        return self.xy[sl][self.kinds[sl] == StitchKind.STITCH]

    def tie_in_points(self) -> np.ndarray:
        """(m, k, 2) float64: each tunnel's tie-in stitch positions."""
        starts = self.tunnel_ranges[:, 0]
        idx = starts[:, None] + np.arange(self.tie_in_count)[None, :]
        return self.xy[idx]

    def needle_extent(self) -> tuple[float, float, float, float]:
        """``(min_x, min_y, max_x, max_y)`` of all STITCH and JUMP positions, mm."""
        moving = np.isin(self.kinds, (StitchKind.STITCH, StitchKind.JUMP))
        pts = self.xy[moving]
        return (
            float(pts[:, 0].min()),
            float(pts[:, 1].min()),
            float(pts[:, 0].max()),
            float(pts[:, 1].max()),
        )

    def translated(self, offset: np.ndarray) -> StitchPlan:
        """The same plan moved by ``offset`` (2,) mm (figures unchanged)."""
        xy = freeze(self.xy + np.asarray(offset, float).reshape(1, 2))
        return StitchPlan(
            xy,
            self.kinds,
            self.block_starts,
            self.colours,
            self.colour_names,
            self.colour_stop_instruction,
            self.tunnel_ranges,
            self.tunnel_merge_sets,
            self.tie_in_count,
            dict(self.figures),
        )


# ------------------------------------------------------------------ lacing


def _chord_deviation(run: np.ndarray) -> float:
    a, b = run[0], run[-1]
    d = b - a
    n = float(np.hypot(*d))
    rel = run[1:-1] - a
    if n < 1e-12:
        return float(np.hypot(*rel.T).max()) if len(rel) else 0.0
    return float(np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0]).max() / n) if len(rel) else 0.0


def _resample(run: np.ndarray, count: int) -> np.ndarray:
    """``count - 1`` points at equal arc length strictly inside ``run`` (m, 2)."""
    seg = np.hypot(*np.diff(run, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    targets = cum[-1] * np.arange(1, count) / count
    return np.column_stack([np.interp(targets, cum, run[:, 0]), np.interp(targets, cum, run[:, 1])])


def _hold_run(run: np.ndarray, spacing_mm: float) -> list[np.ndarray]:
    """Holding stitch points strictly inside one run between two stitch points."""
    if len(run) <= 2 or _chord_deviation(run) <= STRAIGHT_TOLERANCE_MM:
        return []
    d_in = run[1:-1] - run[:-2]
    d_out = run[2:] - run[1:-1]
    ang = np.degrees(
        np.abs(
            np.arctan2(
                d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0], (d_in * d_out).sum(axis=1)
            )
        )
    )
    corners = [0, *(np.flatnonzero(ang > CORNER_DEG) + 1).tolist(), len(run) - 1]
    out: list[np.ndarray] = []
    for k, (i, j) in enumerate(zip(corners[:-1], corners[1:], strict=True)):
        piece = run[i : j + 1]
        if len(piece) > 2 and _chord_deviation(piece) > STRAIGHT_TOLERANCE_MM:
            count = max(2, math.ceil(polyline_length(piece) / spacing_mm))
            out.extend(_resample(piece, count))
        if k < len(corners) - 2:
            out.append(run[j])
    return out


def lacing_stitch_points(
    lacing_xy: np.ndarray,
    stitch_mask: np.ndarray,
    curve_spacing_mm: float,
    keep_out: list[TunnelSpec] | tuple[TunnelSpec, ...] = (),
    tunnel_params: TunnelParams | None = None,
) -> np.ndarray:
    """Needle penetrations of the lacing.

    A penetration at every stitch point of the route; between two stitch
    points the thread floats straight. Where the route between two stitch
    points is not straight (it deviates more than ``STRAIGHT_TOLERANCE_MM``
    from the chord) it is held by extra stitches: one at each vertex turning
    more than ``CORNER_DEG`` and, on curved pieces, at equal arc-length
    spacing of at most ``curve_spacing_mm``. No holding stitch is ever put
    inside a tunnel's skirt box (section 3.3.1): the string passes under the
    tunnel there, and a lacing stitch would be bound by the tunnel stitches.

    Parameters
    ----------
    lacing_xy : (k, 2) float
        The lacing route, mm, hoop frame.
    stitch_mask : (k,) bool
        Which vertices are stitch points; the first and last must be.
    curve_spacing_mm : float
    keep_out : sequence of TunnelSpec
        Tunnels whose skirt boxes get no holding stitch.
    tunnel_params : TunnelParams, optional
        Dimensions of the skirt boxes (default ``TunnelParams()``).

    Returns
    -------
    (p, 2) float64
    """
    xy = np.asarray(lacing_xy, dtype=np.float64)
    mask = np.asarray(stitch_mask, dtype=bool)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2:
        raise StitchPlanError(
            f"The lacing must be a (k, 2) polyline with k >= 2, got shape {xy.shape}."
        )
    if mask.shape != (len(xy),):
        raise StitchPlanError(
            f"The lacing stitch mask has shape {mask.shape}, expected ({len(xy)},)."
        )
    if not np.all(np.isfinite(xy)):
        raise StitchPlanError("The lacing polyline has non-finite coordinates.")
    if not (mask[0] and mask[-1]):
        raise StitchPlanError(
            "The lacing must start and end at a stitch point.",
            "This is a defect of the route stage: its first and last vertices anchor the string.",
        )
    if curve_spacing_mm <= 0:
        raise StitchPlanError("params.stitch.curve_stitch_spacing_mm must be positive.")
    idx = np.flatnonzero(mask)
    tp = tunnel_params or TunnelParams()
    pts: list[np.ndarray] = [xy[idx[0]]]
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        held = _hold_run(xy[a : b + 1], curve_spacing_mm)
        if held and keep_out:
            inside = in_skirt_boxes(np.asarray(held), keep_out, tp)
            held = [h for h, bad in zip(held, inside, strict=True) if not bad]
        pts.extend(held)
        pts.append(xy[b])
    out = np.asarray(pts)
    keep = np.concatenate([[True], np.hypot(*np.diff(out, axis=0).T) > _DUPLICATE_MM])
    return out[keep]


# ------------------------------------------------------------------ tunnels


def in_skirt_boxes(points: np.ndarray, tunnels, tp: TunnelParams) -> np.ndarray:
    """(n,) bool: which points (n, 2) mm lie in any tunnel's skirt box.

    The box is the tunnel's footprint grown by ``skirt_margin_mm`` on every
    side (``tp.geometry.box``), boundary included.
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    out = np.zeros(len(pts), dtype=bool)
    geo = tp.geometry
    for t in tunnels:
        rel = pts - t.position
        s = rel @ t.along
        c = rel @ t.across
        _, u_hi, w_lo, w_hi = geo.box(geo.skirt_margin_mm, t.edge)
        out |= (np.abs(s) <= u_hi) & (c >= w_lo) & (c <= w_hi)
    return out


def tunnels_from_arrays(
    position: np.ndarray, across: np.ndarray, along: np.ndarray, merge_set: np.ndarray
) -> list[TunnelSpec]:
    """Tunnel specs from the route stage's arrays, with ``along`` made orthonormal to ``across``.

    Parameters
    ----------
    position, across, along : (t, 2) float
    merge_set : (t,) int

    Raises
    ------
    StitchPlanError
        If a direction is degenerate or ``along`` is far from perpendicular.
    """
    pos = np.asarray(position, float).reshape(-1, 2)
    acr = np.asarray(across, float).reshape(-1, 2)
    alo = np.asarray(along, float).reshape(-1, 2)
    out = []
    for i in range(len(pos)):
        a = acr[i] / max(float(np.hypot(*acr[i])), 1e-300)
        t = alo[i] / max(float(np.hypot(*alo[i])), 1e-300)
        if not (np.isfinite(a).all() and np.isfinite(t).all()) or abs(float(a @ t)) > 0.2:
            raise StitchPlanError(
                f"Tunnel {i}: its across and along directions are degenerate or not perpendicular."
            )
        t = t - (t @ a) * a
        out.append(
            TunnelSpec(pos[i], a, t / np.hypot(*t), int(np.asarray(merge_set).reshape(-1)[i]))
        )
    return out


def plan_from_route(
    route: Any, params: Params, *, progress: Progress = no_progress, cancel: CancelToken = NEVER
):
    """:func:`build_stitch_plan` from a route-stage result (``embroform.lacing.route.Route``).

    Uses its ``lacing_xy``, ``lacing_stitch``, ``lacing_string``, ``tunnel_xy``,
    ``tunnel_across``, ``tunnel_along`` and ``tunnel_set``.
    """
    tunnels = tunnels_from_arrays(
        route.tunnel_xy, route.tunnel_across, route.tunnel_along, route.tunnel_set
    )
    return build_stitch_plan(
        route.lacing_xy, route.lacing_stitch, tunnels, params, progress=progress, cancel=cancel,
        lacing_string=getattr(route, "lacing_string", None),
    )


TIE_IN_COUNT = 3


def tunnel_local_points(tp: TunnelParams, edge: bool = True) -> np.ndarray:
    """One tunnel's penetrations in its own frame (see the module docstring).

    Returns
    -------
    (15, 2) float64
        ``(s, c)``: ``s`` along the boundary, ``c`` across it (positive outward).
    """
    geo = tp.geometry
    stations, s = geo.gaps, geo.stations_mm
    inner, outer = geo.box(edge=edge)[2:]
    seq: list[tuple[float, float]] = [(s[0], inner), (s[1], inner), (s[0], inner)]
    seq += [(s[k], outer if k % 2 else inner) for k in range(1, stations + 1)]
    seq += [(s[stations], outer)]
    seq += [(s[k], inner if k % 2 else outer) for k in range(stations - 1, -1, -1)]
    seq += [(s[0], inner), (s[1], inner), (s[0], inner)]
    return np.asarray(seq, dtype=np.float64)


def tunnel_points(spec: TunnelSpec, tp: TunnelParams, flip: bool = False) -> np.ndarray:
    """One tunnel's penetrations, mm, hoop frame; ``flip`` starts at the other end.

    Returns
    -------
    (q, 2) float64
    """
    local = tunnel_local_points(tp, spec.edge)
    sign = -1.0 if flip else 1.0
    return (
        spec.position
        + np.outer(sign * local[:, 0], spec.along)
        + np.outer(local[:, 1], spec.across)
    )


# ------------------------------------------------------------------ figures


def move_records(xy_units: np.ndarray, kinds: np.ndarray, max_units: int) -> int:
    """Jump records a format with ``max_units`` per record needs for a plan.

    Parameters
    ----------
    xy_units : (n, 2) int
        Positions in 0.1 mm.
    kinds : (n,) int
    max_units : int
    """
    moving = np.isin(kinds, (StitchKind.STITCH, StitchKind.JUMP))
    pos = np.vstack([[0, 0], xy_units[moving]])
    steps = np.abs(np.diff(pos, axis=0)).max(axis=1)
    pieces = np.ceil(steps / max_units).astype(np.int64)
    is_jump = kinds[moving] == StitchKind.JUMP
    return int(np.where(is_jump, pieces, np.maximum(pieces - 1, 0)).sum())


def estimate_minutes(
    stitches: int, jumps: int, trims: int, colour_changes: int, sp: StitchParams
) -> float:
    """Embroidery time: penetrations at the machine speed, plus fixed times.

    ``stitches * 60 / machine_speed_spm + jumps * jump_s + trims * trim_s +
    colour_changes * colour_change_s``, in minutes.
    """
    seconds = stitches * 60.0 / sp.machine_speed_spm + jumps * sp.jump_s
    seconds += trims * sp.trim_s + colour_changes * sp.colour_change_s
    return seconds / 60.0


def lacing_float_ends(kinds: np.ndarray, block_starts: np.ndarray) -> np.ndarray:
    """(f,) int64: the record ending each lacing float (it starts at the record before).

    A float joins two consecutive lacing penetrations of one string; the
    move from one string to the next (a trim and a jump) is none.
    """
    b1 = int(block_starts[1])
    return np.flatnonzero((kinds[1:b1] == StitchKind.STITCH) & (kinds[: b1 - 1] == StitchKind.STITCH)) + 1


def lacing_floats(xy: np.ndarray, kinds: np.ndarray, block_starts: np.ndarray) -> np.ndarray:
    """(f,) float64: length of every lacing float (:func:`lacing_float_ends`), mm."""
    k = lacing_float_ends(kinds, block_starts)
    return np.hypot(*(xy[k] - xy[k - 1]).T)


def plan_figures(
    xy: np.ndarray, kinds: np.ndarray, block_starts: np.ndarray, sp: StitchParams
) -> dict[str, Any]:
    """The figures of a plan (see :class:`StitchPlan`)."""
    units = np.rint(xy * 10).astype(np.int64)
    is_st = kinds == StitchKind.STITCH
    lacing = is_st[: block_starts[1]]
    floats = lacing_floats(xy, kinds, block_starts)
    floats = floats if len(floats) else np.zeros(1)
    stitches = int(is_st.sum())
    jumps = move_records(units, kinds, EXP_MAX_MOVE_UNITS)
    trims = int((kinds == StitchKind.TRIM).sum())
    ccs = int((kinds == StitchKind.COLOR_CHANGE).sum())
    moving = np.isin(kinds, (StitchKind.STITCH, StitchKind.JUMP))
    ext = np.ptp(xy[moving], axis=0)
    b1 = int(block_starts[1])
    sewn = is_st[b1:-1] & is_st[b1 + 1:]  # thread lies between two consecutive stitches only
    tunnel_thread = float(np.hypot(*np.diff(xy[b1:], axis=0)[sewn].T).sum()) if sewn.any() else 0.0
    per_block = [
        (int(is_st[a:b].sum()), move_records(units[a:b], kinds[a:b], EXP_MAX_MOVE_UNITS),
         int((kinds[a:b] == StitchKind.TRIM).sum()))
        for a, b in ((0, b1), (b1, len(kinds)))
    ]
    return {
        "stitches": stitches,
        "lacing_stitches": int(lacing.sum()),
        "tunnel_stitches": stitches - int(lacing.sum()),
        "jumps": jumps,
        "trims": trims,
        "colour_changes": ccs,
        "lacing_length_mm": round(float(floats.sum()), 3),
        "longest_float_mm": round(float(floats.max()), 3),
        "design_width_mm": round(float(ext[0]), 3),
        "design_height_mm": round(float(ext[1]), 3),
        "embroidery_minutes": round(estimate_minutes(stitches, jumps, trims, ccs, sp), 2),
        "lacing_minutes": round(estimate_minutes(*per_block[0], 0, sp), 2),
        "tunnel_minutes": round(estimate_minutes(*per_block[1], 0, sp), 2),
        "tunnel_thread_mm": round(tunnel_thread, 1),
    }


# ------------------------------------------------------------------ plan


def _order_tunnels(
    tunnels: list[TunnelSpec], ends: np.ndarray, start: np.ndarray, cancel: CancelToken
):
    """Greedy nearest-end order; returns ``[(index, flip), ...]``.

    ``ends`` is (m, 2, 2): the start/end point of each tunnel unflipped and flipped.
    """
    left = np.ones(len(tunnels), dtype=bool)
    here = start
    order: list[tuple[int, bool]] = []
    for _ in range(len(tunnels)):
        cancel.check()
        d = np.hypot(*(ends - here).transpose(2, 0, 1))
        d[~left] = np.inf
        i, f = np.unravel_index(int(np.argmin(d)), d.shape)
        order.append((int(i), bool(f)))
        left[i] = False
        here = ends[i, f]
    return order


def build_stitch_plan(
    lacing_xy: np.ndarray,
    lacing_stitch_mask: np.ndarray,
    tunnels: list[TunnelSpec] | tuple[TunnelSpec, ...],
    params: Params,
    *,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
    lacing_string: np.ndarray | None = None,
) -> StitchPlan:
    """Turn the lacing route and the tunnel placements into a stitch plan.

    Parameters
    ----------
    lacing_xy : (k, 2) float
        The lacing polyline, mm, hoop frame (several strings one after
        another when ``lacing_string`` is given).
    lacing_stitch_mask : (k,) bool
        Which vertices are stitch points (first and last must be).
    tunnels : sequence of TunnelSpec
        Where the tunnels go; they are stitched in a nearest-neighbour order
        starting from the end of the lacing.
    params : Params
        ``params.tunnel`` and ``params.stitch`` are used.
    lacing_string : (k,) int, optional
        The string of each vertex when the lacing is several strings: each
        string is its own run of lacing stitches, with a trim and a jump
        between two strings (docs/machine-files.md). Default: one string.

    Returns
    -------
    StitchPlan

    Raises
    ------
    StitchPlanError
        For a malformed route or no tunnels.
    """
    tunnels = list(tunnels)
    if not tunnels:
        raise StitchPlanError(
            "There are no tunnels to stitch.",
            "The route stage placed no tunnels; check the merge sets.",
        )
    sp = params.stitch
    pts = np.asarray(lacing_xy, dtype=np.float64)
    mask = np.asarray(lacing_stitch_mask, dtype=bool)
    which = np.zeros(len(pts), np.int64) if lacing_string is None else np.asarray(lacing_string, np.int64)
    if which.shape != mask.shape:
        raise StitchPlanError(f"The lacing's string numbers have shape {which.shape}, expected {mask.shape}.")
    xy: list[np.ndarray] = []
    kinds: list[np.ndarray] = []
    laces = []
    for k, part in enumerate(np.split(np.arange(len(pts)), np.flatnonzero(np.diff(which)) + 1)):
        lace = lacing_stitch_points(pts[part], mask[part], sp.curve_stitch_spacing_mm, tunnels, params.tunnel)
        if k:  # the next string: the machine cuts the thread at the end of the last one's tail
            xy.append(xy[-1][-1:])
            kinds.append(np.array([StitchKind.TRIM]))
        xy += [lace[:1], lace]
        kinds += [np.array([StitchKind.JUMP]), np.full(len(lace), StitchKind.STITCH)]
        laces.append(lace)
    lace = np.vstack(laces)
    progress("stitches", 0.1, f"{len(lace)} lacing stitches in {len(laces)} string(s)")
    here = lace[-1]
    xy.append(here[None])
    kinds.append(np.array([StitchKind.COLOR_CHANGE]))
    block_start = sum(len(x) for x in xy)

    shapes = [tunnel_points(t, params.tunnel, False) for t in tunnels]
    ends = np.stack(
        [
            np.stack([s[0], tunnel_points(t, params.tunnel, True)[0]])
            for s, t in zip(shapes, tunnels, strict=True)
        ]
    )
    order = _order_tunnels(tunnels, ends, here, cancel)
    n = block_start
    ranges: list[tuple[int, int]] = []
    merge_sets: list[int] = []
    for k, (i, flip) in enumerate(order):
        cancel.check()
        pts = tunnel_points(tunnels[i], params.tunnel, flip)
        gap = float(np.hypot(*(pts[0] - here)))
        if k > 0 and gap > sp.trim_gap_mm:
            xy.append(here[None])
            kinds.append(np.array([StitchKind.TRIM]))
            n += 1
        xy.append(pts[:1])
        kinds.append(np.array([StitchKind.JUMP]))
        n += 1
        xy.append(pts)
        kinds.append(np.full(len(pts), StitchKind.STITCH))
        ranges.append((n, n + len(pts)))
        merge_sets.append(tunnels[i].merge_set)
        n += len(pts)
        here = pts[-1]
        if k % 16 == 0:
            progress("stitches", 0.1 + 0.9 * k / len(order), f"tunnel {k + 1} of {len(order)}")
    xy += [here[None], here[None]]
    kinds += [np.array([StitchKind.TRIM]), np.array([StitchKind.END])]

    all_xy = np.vstack(xy).astype(np.float64)
    all_kinds = np.concatenate(kinds).astype(np.int8)
    starts = np.array([0, block_start], dtype=np.int64)
    figures = plan_figures(all_xy, all_kinds, starts, sp)
    figures["tunnels"] = len(tunnels)
    figures["strings"] = len(laces)
    figures["lacing_stitches_in_skirts"] = int(in_skirt_boxes(lace, tunnels, params.tunnel).sum())
    progress(
        "stitches", 1.0, f"{figures['stitches']} stitches, {figures['embroidery_minutes']} min"
    )
    return StitchPlan(
        xy=freeze(all_xy),
        kinds=freeze(all_kinds),
        block_starts=freeze(starts),
        colours=(LACING_COLOUR, TUNNEL_COLOUR),
        colour_names=("lacing", "tunnels"),
        colour_stop_instruction=COLOUR_STOP_INSTRUCTION,
        tunnel_ranges=freeze(np.asarray(ranges, dtype=np.int64).reshape(-1, 2)),
        tunnel_merge_sets=freeze(np.asarray(merge_sets, dtype=np.int64)),
        tie_in_count=TIE_IN_COUNT,
        figures=figures,
    )


def draw_stitch_plan(plan: StitchPlan, contour_mm: np.ndarray | None = None):
    """A colour-coded picture of the plan: lacing purple, tunnels red, jumps dashed grey.

    Returns
    -------
    embroform.draw.Canvas
    """
    from .draw import Canvas

    c = Canvas(
        title=f"stitch plan: {plan.figures.get('stitches', 0)} stitches, {len(plan.tunnel_ranges)} tunnels"
    )
    if contour_mm is not None:
        c.polygon(np.asarray(contour_mm, float), fill="#f2efe8", stroke="#888888", width=1.0)
    cc = plan.colour_change_index
    pos = plan.xy[0]
    for i in range(1, len(plan.kinds)):
        k = plan.kinds[i]
        if k == StitchKind.JUMP and np.any(plan.xy[i] != pos):
            c.polyline(np.stack([pos, plan.xy[i]]), stroke="#bbbbbb", width=0.6, dash=True)
        elif k == StitchKind.STITCH:
            colour = plan.colours[0] if i < cc else plan.colours[1]
            c.polyline(np.stack([pos, plan.xy[i]]), stroke=colour, width=1.2 if i < cc else 0.8)
        pos = plan.xy[i]
    for p in plan.block_penetrations(0):
        c.dot(p, 1.8, plan.colours[0])
    return c
