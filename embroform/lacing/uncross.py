"""Two floats that cross each other twice trade the stretch between the two crossings.

Where connection A crosses connection B at X and again at Y, A runs
A1-X-A2-Y-A3 and B runs B1-X-B2-Y-B3. Giving A the stretch B2 and B the
stretch A2 lays the very same string (the same segments, so every other
crossing stays where it is), but at X and at Y the two strings now meet at
one stitch point instead of crossing: around X the four rays alternate
A1, B1, A2, B2, and each new string takes two neighbouring ones. Each trade
removes two crossings; one is made only where both crossing points are valid
stitch points (in the opening, in no skirt box) and the crossings inside
lacing areas do not grow in number (stretches that move from a transit to a
rung, or between areas, carry their other crossings with them). A path that
crosses itself first loses the loop.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..geometry2d import segment_crossings
from ..progress import NEVER, CancelToken

MIN_FLOAT_MM = 0.3
"""No trade makes a float shorter than this (the files' grid is 0.1 mm, and shorter stitches merge)."""


@dataclass(frozen=True)
class _Hit:
    """A crossing between connections ``a`` and ``b`` at ``xy``, at position ``pos_a`` along a (leg + fraction), ``pos_b`` along b."""

    a: int
    b: int
    xy: np.ndarray
    pos_a: float
    pos_b: float


def swap_double_crossings(
    paths: list[np.ndarray],
    area: list[int],
    fixed: np.ndarray,
    fixed_area: list[int],
    usable: Callable[[np.ndarray], bool],
    cancel: CancelToken = NEVER,
) -> tuple[list[np.ndarray], int]:
    """The connections' paths after every trade the rules above allow, made one at a time until none is left.

    Parameters
    ----------
    paths : list of (k, 2) arrays
        Each connection's whole path, from the exit stitch of one tunnel to
        the entry stitch of the next.
    area : list of int
        Each connection's lacing area (negative for a transit).
    fixed : (m, 2, 2) float
        Segments that never move (the passes through the tunnels).
    fixed_area : list of int
        The area of each fixed segment.
    usable : callable
        Whether a point may be a stitch point.
    cancel : CancelToken

    Returns
    -------
    paths : list of (k, 2) arrays
    swaps : int
        Trades made (each removed two crossings).
    """
    paths = [_without_loops(np.asarray(p, dtype=np.float64), usable) for p in paths]
    swaps = 0
    tried: set[tuple[int, int, int]] = set()  # (a, b, number of their crossings) found not to trade
    while True:
        cancel.check()
        hits = _hits(paths, fixed)
        trade = _first_trade(hits, paths, area, fixed_area, usable, tried)
        if trade is None:
            return paths, swaps
        a, b, pa, pb = trade
        paths[a], paths[b] = pa, pb
        swaps += 1


def in_area_crossers(paths: list[np.ndarray], area: list[int], fixed: np.ndarray, fixed_area: list[int]) -> set[int]:
    """The connections with a crossing inside their lacing area (with a connection or a fixed segment of that area)."""
    out = set()
    for h in _hits(paths, fixed):
        if _inside(area, fixed_area, h.a, h.b):
            out |= {h.a, *([h.b] if h.b >= 0 else [])}
    return out


def _inside(area, fixed_area, u: int, v: int) -> bool:
    """Whether connection ``u`` and connection or fixed segment ``v`` (negative: fixed segment -1 - v) lace one area."""
    av = area[v] if v >= 0 else fixed_area[-1 - v]
    return area[u] >= 0 and area[u] == av


def _floats_long_enough(path: np.ndarray) -> bool:
    """Whether every float of a path is at least ``MIN_FLOAT_MM`` long."""
    return bool(np.hypot(*np.diff(path, axis=0).T).min() >= MIN_FLOAT_MM)


def _without_loops(path: np.ndarray, usable: Callable[[np.ndarray], bool]) -> np.ndarray:
    """The path with every loop cut off where it crosses itself (at a point that may be a stitch).

    Cutting a loop keeps only parts of the path's own legs, so it crosses
    nothing new; a loop round nothing would only pull tight.
    """
    while True:
        for i, j, xy in segment_crossings(path[:-1], path[1:], skip=2):
            cut = np.vstack([path[: i + 1], xy, path[j + 1 :]])
            if usable(xy) and _floats_long_enough(cut):
                path = cut
                break
        else:
            return path


def _hits(paths: list[np.ndarray], fixed: np.ndarray) -> list[_Hit]:
    """Every crossing between two different connections, or a connection and a fixed segment (``b`` = -1 - its index)."""
    owner, leg, a, b = [], [], [], []
    for i, p in enumerate(paths):
        owner += [i] * (len(p) - 1)
        leg += range(len(p) - 1)
        a.append(p[:-1])
        b.append(p[1:])
    owner += [-1 - k for k in range(len(fixed))]
    leg += [0] * len(fixed)
    a.append(fixed[:, 0].reshape(-1, 2))
    b.append(fixed[:, 1].reshape(-1, 2))
    sa, sb = np.vstack(a), np.vstack(b)
    out = []
    for i, j, xy in segment_crossings(sa, sb):
        if owner[i] == owner[j] or (owner[i] < 0 and owner[j] < 0):
            continue
        if owner[i] < 0:
            i, j = j, i
        out.append(_Hit(owner[i], owner[j], xy, leg[i] + _fraction(sa[i], sb[i], xy), leg[j] + _fraction(sa[j], sb[j], xy)))
    return out


def _fraction(a: np.ndarray, b: np.ndarray, q: np.ndarray) -> float:
    """Where q lies along segment a-b, as a fraction below 1 (so that leg + fraction keeps the leg)."""
    d = b - a
    return float(np.clip(((q - a) @ d) / max(float(d @ d), 1e-18), 0.0, 1.0 - 1e-9))


def _first_trade(hits, paths, area, fixed_area, usable, tried):
    """(a, b, a's new path, b's new path) of the first pair crossing twice that may trade, or None."""
    by_pair: dict[tuple[int, int], list[_Hit]] = {}
    for h in hits:
        if h.b >= 0:
            key = (h.a, h.b) if h.a < h.b else (h.b, h.a)
            by_pair.setdefault(key, []).append(h if h.a < h.b else _Hit(h.b, h.a, h.xy, h.pos_b, h.pos_a))
    for (a, b), pair in by_pair.items():
        if len(pair) < 2 or (a, b, len(pair)) in tried:
            continue
        pair.sort(key=lambda h: h.pos_a)
        for x, y in zip(pair[:-1], pair[1:], strict=True):
            new = _traded(paths[a], paths[b], x, y)
            if new is not None and usable(x.xy) and usable(y.xy) and _in_areas_change(hits, a, b, x, y, area, fixed_area) <= 0:
                return a, b, *new
        tried.add((a, b, len(pair)))
    return None


def _traded(pa: np.ndarray, pb: np.ndarray, x: _Hit, y: _Hit) -> tuple[np.ndarray, np.ndarray] | None:
    """The two paths after trading their stretches between crossings x and y (x before y along a), or None if a float gets too short."""
    a1, a2, a3 = _split(pa, x.pos_a, y.pos_a, x.xy, y.xy)
    forward = x.pos_b < y.pos_b
    b1, b2, b3 = _split(pb, *((x.pos_b, y.pos_b, x.xy, y.xy) if forward else (y.pos_b, x.pos_b, y.xy, x.xy)))
    b_x_to_y = b2 if forward else b2[::-1]
    new_a = np.vstack([a1, b_x_to_y[1:-1], a3])
    new_b = np.vstack([b1, (a2 if forward else a2[::-1])[1:-1], b3])
    return (new_a, new_b) if _floats_long_enough(new_a) and _floats_long_enough(new_b) else None


def _split(p: np.ndarray, s: float, t: float, ps: np.ndarray, pt: np.ndarray):
    """Path p cut at positions s < t (points ps, pt): the part up to ps, ps to pt, and from pt (each with its cut points)."""
    i, j = int(s), int(t)
    return (
        np.vstack([p[: i + 1], ps]),
        np.vstack([ps, p[i + 1 : j + 1], pt]),
        np.vstack([pt, p[j + 1 :]]),
    )


def _in_areas_change(hits, a, b, x: _Hit, y: _Hit, area, fixed_area) -> int:
    """How many more crossings inside lacing areas the trade of a's and b's stretches between x and y leaves."""
    def inside(u: int, v: int) -> bool:
        return _inside(area, fixed_area, u, v)

    lo_a, hi_a = x.pos_a, y.pos_a
    lo_b, hi_b = sorted((x.pos_b, y.pos_b))
    change = -2 * int(inside(a, b))
    for h in hits:
        for me, other, pos in ((h.a, h.b, h.pos_a), (h.b, h.a, h.pos_b)):
            if other in (a, b):
                continue
            if me == a and lo_a < pos < hi_a:
                change += int(inside(b, other)) - int(inside(a, other))
            elif me == b and lo_b < pos < hi_b:
                change += int(inside(a, other)) - int(inside(b, other))
    return change
