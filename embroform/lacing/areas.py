"""Lacing areas and their order (paper section 4.3).

Zipping
-------
The contour read counter-clockwise is a cyclic *word* of merge points, each
labelled with its merge set. Where two neighbouring entries of the word
belong to the same set the contour folds back on itself: a V-shaped gap
whose apex is a place where the patches touch (an end of a kept boundary's
touching edge, Figure 8a's point S). Tracing from such an apex along both
sides pairs the points one by one, which is the zig-zag a lacing can close
(one *step* per pair). A paired set is collapsed in the word: a two-point set
disappears, a set with more points (a 3D corner) stays as one merged entry
carrying no tunnel of its own. Tracing stops where the next two entries do
not match.

Merging areas (the paper's k loop)
----------------------------------
Tracing from the apexes alone leaves areas that stop at corners (Figure
8b). The paper merges an area with a neighbour that shares a set, looking
``2k - 1`` points past the end, for k = 1, 2, ... . Here areas of at most k
sets are collapsed in the word, which is exactly what lets the neighbour's
trace see past them: when a collapse makes the merged entry of a shared set
adjacent to its next copy, the trace that stopped there continues (the
zipping goes on past the 3D corner). A collapsed area of a single set (k =
1) is merged into the area that continues through it: its tunnels are laced
inline at that step. If a continuation could belong to two areas, it goes to
the smaller one. Sets still in the word when no trace can continue are
reported with their positions (``unassigned``).

Direction of the lacing
-----------------------
On the forward side of an area (the side traced counter-clockwise) the
lacing runs through each tunnel along the contour's direction, on the
backward side against it; traversing the area from its far end reverses
both. Because the two copies of a seam run in opposite contour directions,
this means every tunnel of a seam is entered in the same direction of the
seam's 3D chain (the paper's entry-direction rule, which prevents loops
after pull-up). Where two areas lace the same seam (the two sides of a
touching edge), their traversal directions are coupled; the couplings are
solved as a two-colouring, and conflicts, if any, are counted.

Order
-----
Each area has four endpoints (first or last step, backward or forward side)
and the entry endpoint fixes the exit. Simulated annealing (``AreasParams``:
initial temperature 1, cooling 0.99 per iteration, 3000 iterations) searches
the visiting order of the areas and the traversal direction of each coupled
group, with the best entry endpoints for an order found exactly by dynamic
programming. The cost is the total length of the straight connections
between areas; temperatures are in units of the mean cost change of a random
move (so the schedule is scale free), the temperature is cooled once per
sweep of three proposals per area, a search stuck for ``REHEAT_AFTER``
proposals restarts from the best state at ``REHEAT_T * t0``, and the best
state found is polished by first-improvement local moves.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..draw import TUNNEL, Canvas, colour
from ..geometry2d import segments_cross
from ..params import Params
from ..progress import NEVER, CancelToken, Progress, no_progress
from ..results import freeze
from .points import MergeSets


@dataclass(frozen=True)
class LacingAreas:
    """Merge points grouped into lacing areas, with their order and entries.

    Attributes
    ----------
    visit_area : (v,) int64
        Area of each visit; visits are sorted by area, then step.
    visit_step : (v,) int64
        Step (pair) index within the area, from the apex outward.
    visit_point : (v,) int64
        Merge point laced at the visit (each point exactly once).
    visit_side : (v,) int64
        -1 backward side (traced clockwise), +1 forward side.
    area_sets : (a,) int64
        Number of merge sets laced in each area.
    area_group : (a,) int64
        Direction-coupling group of each area.
    area_flip : (a,) int64
        +1 if the group's base direction is flipped by the chosen order.
    area_direction : (a,) int64
        +1 traversed from the apex outward, -1 from the far end inward.
    area_endpoints : (a, 4, 2) float64
        Positions of the four endpoints: first step backward/forward, last
        step backward/forward, mm.
    order : (a,) int64
        Areas in visiting order.
    entry : (a,) int64
        Entry endpoint of each area (0..3, as in ``area_endpoints``).
    connect_length_mm : float
        Total straight connection length between consecutive areas.
    anneal_iterations : int
    direction_conflicts : int
        Seams whose tunnels could not all be entered from one direction.
    merged_single : int
        One-set areas merged into a neighbour (k = 1).
    k_max : int
        Largest k used by the merging loop.
    unassigned : (u,) int64
        Merge sets left out of every area.
    unassigned_xy : (u, 2) float64
        A position of each unassigned set, mm.
    """

    visit_area: np.ndarray
    visit_step: np.ndarray
    visit_point: np.ndarray
    visit_side: np.ndarray
    area_sets: np.ndarray
    area_group: np.ndarray
    area_flip: np.ndarray
    area_direction: np.ndarray
    area_endpoints: np.ndarray
    order: np.ndarray
    entry: np.ndarray
    connect_length_mm: float
    anneal_iterations: int
    direction_conflicts: int
    merged_single: int
    k_max: int
    unassigned: np.ndarray
    unassigned_xy: np.ndarray

    @property
    def n_areas(self) -> int:
        return int(len(self.area_sets))

    def sequence(self, area: int, entry: int) -> list[tuple[int, int]]:
        """Visits of an area entered at ``entry``: [(point, sign along the contour tangent)].

        ``entry`` 0/1 start at the first step (backward/forward side first),
        2/3 at the last step. The sign is +1 where the lacing runs through
        the tunnel in the contour's direction.
        """
        sel = np.flatnonzero(self.visit_area == area)
        steps = sorted(set(self.visit_step[sel].tolist()))
        rev = entry >= 2
        first_side = -1 if entry % 2 == 0 else 1
        if rev:
            steps = steps[::-1]
        out: list[tuple[int, int]] = []
        for st in steps:
            here = sel[self.visit_step[sel] == st]
            for side in (first_side, -first_side):
                for v in here[self.visit_side[here] == side]:
                    sign = int(side) * (-1 if rev else 1)
                    out.append((int(self.visit_point[v]), sign))
        return out


# ------------------------------------------------------------------ zipping


class _Word:
    """The contour word as a cyclic doubly linked list of entries."""

    def __init__(self, point_set: np.ndarray) -> None:
        n = len(point_set)
        self.set = list(map(int, point_set))
        self.fresh: list[list[int]] = [[i] for i in range(n)]
        self.prev = [(i - 1) % n for i in range(n)]
        self.next = [(i + 1) % n for i in range(n)]
        self.alive = [True] * n
        self.owner: list[int] = [-1] * n  # area whose step produced a merged entry
        self.remaining: dict[int, int] = {}
        for s in self.set:
            self.remaining[s] = self.remaining.get(s, 0) + 1
        self.count = n

    def remove(self, i: int) -> None:
        p, q = self.prev[i], self.next[i]
        self.next[p], self.prev[q] = q, p
        self.alive[i] = False
        self.count -= 1

    def merge(self, a: int, b: int, area: int) -> tuple[int | None, int, int]:
        """Collapse adjacent same-set entries a, b (b = next[a]).

        Returns (merged entry or None, left neighbour, right neighbour).
        """
        s = self.set[a]
        left, right = self.prev[a], self.next[b]
        self.remaining[s] -= 1
        if self.remaining[s] <= 1 or self.count <= 2:
            self.remove(a)
            self.remove(b)
            self.remaining[s] = 0
            return None, left, right
        # keep a as the merged entry
        self.fresh[a] = []
        self.owner[a] = area
        self.remove(b)
        return a, self.prev[a], self.next[a]


def _zip(ms: MergeSets, cancel: CancelToken):
    """Trace every area; returns steps per area and the continuation links."""
    w = _Word(ms.point_set)
    areas: list[list[tuple[list[int], list[int]]]] = []
    links: list[tuple[int, int, int]] = []  # (area, step, merged-entry owner area)
    n = len(ms.point_set)
    if n < 2:
        return w, areas, links

    def trace(a: int, b: int, area: int) -> None:
        while True:
            cancel.check()
            if w.count < 2 or not (w.alive[a] and w.alive[b]) or w.next[a] != b or w.set[a] != w.set[b] or a == b:
                return
            for e in (a, b):
                if not w.fresh[e] and w.owner[e] >= 0 and w.owner[e] != area:
                    links.append((area, len(areas[area]), w.owner[e]))
            areas[area].append((list(w.fresh[a]), list(w.fresh[b])))
            m, left, right = w.merge(a, b, area)
            if m is None:
                a, b = left, right
            elif w.set[left] == w.set[m]:
                a, b = left, m
            elif w.set[right] == w.set[m]:
                a, b = m, right
            else:
                return

    apexes = [i for i in range(n) if ms.point_set[i] == ms.point_set[(i + 1) % n]]
    for i in apexes:
        j = (i + 1) % n
        if w.alive[i] and w.alive[j] and w.next[i] == j and w.set[i] == w.set[j]:
            areas.append([])
            trace(i, j, len(areas) - 1)
            if not areas[-1]:
                areas.pop()
    # a word that still holds matching neighbours (no apex seen): keep tracing
    changed = True
    while changed and w.count >= 2:
        changed = False
        for i in range(n):
            if w.alive[i] and w.set[i] == w.set[w.next[i]] and w.next[i] != i:
                areas.append([])
                trace(i, w.next[i], len(areas) - 1)
                changed = True
                break
    return w, areas, links


# ------------------------------------------------------------------ ordering


REHEAT_AFTER = 300
"""Annealing iterations without a new best before restarting from the best state."""
REHEAT_T = 0.3
"""Temperature (fraction of t0) after such a restart."""


def _dp_entries(order: np.ndarray, cost: np.ndarray, allowed: np.ndarray) -> tuple[float, np.ndarray]:
    """Best entries for a fixed order (exact). cost (a, a, 4, 4) from exit of i entered at k to j entered at l."""
    big = 1e18
    f = np.where(allowed[order[0]], 0.0, big)
    back = []
    for x, y in zip(order[:-1], order[1:], strict=True):
        tot = f[:, None] + cost[x, y] + np.where(allowed[y], 0.0, big)[None, :]
        arg = np.argmin(tot, axis=0)
        back.append(arg)
        f = tot[arg, np.arange(4)]
    last = int(np.argmin(f))
    best = float(f[last])
    ent = [last]
    for arg in reversed(back):
        ent.append(int(arg[ent[-1]]))
    return best, np.array(ent[::-1], dtype=np.int64)


def anneal_order(
    cost: np.ndarray,
    allowed: np.ndarray,
    groups: np.ndarray,
    t0: float,
    cooling: float,
    iterations: int,
    seed: int,
    cancel: CancelToken = NEVER,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
    """Order areas and choose entries minimising the total connection cost.

    Parameters
    ----------
    cost : (a, a, 4, 4) float64
        ``cost[i, j, k, l]``: connection from area i entered at k to area j
        entered at l.
    allowed : (a, 4) bool
        Entries allowed with the group's base direction.
    groups : (a,) int64
        Direction-coupling group of each area; flipping a group swaps each
        member's allowed entries 0/1 with 2/3.
    t0, cooling, iterations
        Annealing schedule. Temperatures are in units of the mean cost
        change of a random move at the start; the temperature multiplies by
        ``cooling`` after every sweep of ``3 a`` proposals (three per area;
        cooling every proposal freezes a 7-area search in a local optimum
        long before 3000 iterations, see tests/route/test_areas.py). The
        best state is finally polished by best-improvement moves.
    seed : int

    Returns
    -------
    order : (a,) int64
    entry : (a,) int64
    flips : (g,) bool
    total : float
    iterations : int
        Iterations run.
    """
    a = len(cost)
    if a == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, bool), 0.0, 0
    ng = int(groups.max()) + 1 if len(groups) else 0
    rng = np.random.default_rng(seed)
    finite = cost[np.isfinite(cost)]
    unit = float(np.mean(finite)) if finite.size and np.mean(finite) > 0 else 1.0

    def allowed_for(flips: np.ndarray) -> np.ndarray:
        al = allowed.copy()
        fl = flips[groups]
        al[fl] = allowed[fl][:, [2, 3, 0, 1]]
        return al

    def evaluate(order, flips):
        return _dp_entries(order, cost, allowed_for(flips))

    # greedy start: nearest neighbour on the best-case cost
    near = cost.min(axis=(2, 3))
    order = [0]
    left = set(range(1, a))
    while left:
        nxt = min(left, key=lambda j: near[order[-1], j])
        order.append(nxt)
        left.remove(nxt)
    cur_o = np.array(order, dtype=np.int64)
    cur_f = np.zeros(ng, dtype=bool)
    cur_c, cur_e = evaluate(cur_o, cur_f)
    best = (cur_o.copy(), cur_e.copy(), cur_f.copy(), cur_c)
    def propose(o: np.ndarray, f: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        move = int(rng.integers(4 if flippable else 3)) if a >= 2 else 3
        if move == 3:
            f = f.copy()
            if flippable:
                g = flippable[int(rng.integers(len(flippable)))]
                f[g] = ~f[g]
            return o, f
        i, j = (int(x) for x in rng.integers(a, size=2))
        while j == i:
            j = int(rng.integers(a))
        lst = o.tolist()
        if move == 0:
            i, j = min(i, j), max(i, j)
            lst[i : j + 1] = lst[i : j + 1][::-1]
        elif move == 1:
            lst[i], lst[j] = lst[j], lst[i]
        else:
            lst.insert(j, lst.pop(i))
        return np.array(lst, dtype=np.int64), f

    flippable = [g for g in range(ng) if np.any(allowed[groups == g][:, :2] != allowed[groups == g][:, 2:])]

    # temperature unit: the mean cost change of a random move from the start
    deltas = [abs(evaluate(*propose(cur_o, cur_f))[0] - cur_c) for _ in range(min(32, 4 * a))]
    deltas = [d for d in deltas if np.isfinite(d) and d > 0]
    unit = float(np.mean(deltas)) if deltas else unit
    t = t0
    it = 0
    sweep = 3 * max(1, a)
    last_best = 0
    if a >= 2 or ng > 0:
        for it in range(1, iterations + 1):
            if it % 64 == 0:
                cancel.check()
            o, f = propose(cur_o, cur_f)
            c, e = evaluate(o, f)
            delta = (c - cur_c) / unit
            if delta <= 0 or rng.random() < math.exp(-delta / max(t, 1e-12)):
                cur_o, cur_f, cur_c, cur_e = o, f, c, e
                if c < best[3] - 1e-12:
                    best = (o.copy(), e.copy(), f.copy(), c)
                    last_best = it
            if it % sweep == 0:
                t *= cooling
            if it - last_best > REHEAT_AFTER:
                # stuck: restart from the best state, warmed up again (the schedule continues)
                cur_o, cur_e, cur_f, cur_c = best[0].copy(), best[1].copy(), best[2].copy(), best[3]
                t = max(t, REHEAT_T * t0)
                last_best = it
    best = _polish(best, evaluate, a, cancel)
    order_best, entries_seq, flips, total = best
    entry = np.zeros(a, dtype=np.int64)
    entry[order_best] = entries_seq
    return order_best, entry, flips, float(total), it


def _polish(best, evaluate, a: int, cancel: CancelToken, passes: int = 10):
    """First-improvement local search (moves of one area, swaps, reversals) from the annealed best."""
    o, e, f, c = best
    for _ in range(passes):
        improved = False
        for i in range(a):
            cancel.check()
            for j in range(a):
                if i == j:
                    continue
                swapped = o.copy()
                swapped[i], swapped[j] = o[j], o[i]
                for cand in (np.insert(np.delete(o, i), j, o[i]), _reversed(o, min(i, j), max(i, j)), swapped):
                    cc, ee = evaluate(cand, f)
                    if cc < c - 1e-12:
                        o, e, c, improved = cand, ee, cc, True
        if not improved:
            break
    return o, e, f, c


def _reversed(o: np.ndarray, i: int, j: int) -> np.ndarray:
    out = o.copy()
    out[i : j + 1] = out[i : j + 1][::-1]
    return out


def exact_order(cost: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """The exact optimum by enumerating every order (entries by DP); a <= 8.

    Returns
    -------
    order : (a,) int64
    entry : (a,) int64
    total : float
    """
    a = len(cost)
    best = (None, None, math.inf)
    for perm in itertools.permutations(range(a)):
        o = np.array(perm, dtype=np.int64)
        c, e = _dp_entries(o, cost, allowed)
        if c < best[2]:
            best = (o, e, c)
    entry = np.zeros(a, dtype=np.int64)
    entry[best[0]] = best[1]
    return best[0], entry, float(best[2])


# ------------------------------------------------------------------ main


def _directions(ms: MergeSets, steps_by_area: list[list[tuple[list[int], list[int]]]]):
    """Two-colour the areas so every seam's tunnels share one chain direction.

    Returns (group per area, base sign per area, conflicts).
    """
    a = len(steps_by_area)
    # per area, per boundary: parity of the chain direction when traversed from the apex
    par: dict[int, dict[int, int]] = {}
    conflicts = 0
    for ai, steps in enumerate(steps_by_area):
        for back, fwd in steps:
            for pts, side in ((back, -1), (fwd, 1)):
                for p in pts:
                    b = int(ms.point_boundary[p])
                    if b < 0:
                        continue
                    v = side * int(ms.point_chain_dir[p])
                    old = par.setdefault(b, {}).setdefault(ai, v)
                    if old != v:
                        conflicts += 1
    adj: list[list[tuple[int, int]]] = [[] for _ in range(a)]
    for per in par.values():
        items = list(per.items())
        for (x, px), (y, py) in zip(items[:-1], items[1:], strict=True):
            rel = px * py  # d_x * px == d_y * py  ->  d_y = d_x * px * py
            adj[x].append((y, rel))
            adj[y].append((x, rel))
    group = np.full(a, -1, dtype=np.int64)
    sign = np.ones(a, dtype=np.int64)
    g = 0
    for s in range(a):
        if group[s] >= 0:
            continue
        group[s] = g
        stack = [s]
        while stack:
            x = stack.pop()
            for y, rel in adj[x]:
                want = sign[x] * rel
                if group[y] < 0:
                    group[y] = g
                    sign[y] = want
                    stack.append(y)
                elif sign[y] != want:
                    conflicts += 1
        g += 1
    return group, sign, conflicts // 2 if conflicts else 0


def lacing_areas(
    merge_sets: MergeSets,
    layout,
    params: Params,
    seed: int = 0,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
    crossing_cost_mm: float = 0.0,
) -> LacingAreas:
    """Group the merge points into lacing areas and order them.

    Parameters
    ----------
    merge_sets : MergeSets
    layout : Layout
        Only used for its contour (kept for the pictures and checks).
    params : Params
        ``params.areas`` gives the annealing schedule.
    seed : int
        Seed of the annealing.
    progress, cancel
        Progress callback (stage ``"areas"``) and cancel token.
    crossing_cost_mm : float
        Price of each area's rung that a connection crosses, in mm of its
        length (:func:`_rungs_crossed`; 0 = the length alone).

    Returns
    -------
    LacingAreas
    """
    ms = merge_sets
    progress("areas", 0.05, "zipping the contour")
    word, chains, links = _zip(ms, cancel)
    # k = 1: merge one-set areas into the area whose trace continued through them
    sizes = [len(c) for c in chains]
    host: dict[int, tuple[int, int]] = {}
    for area, step, owner in links:
        if sizes[owner] == 1 and owner != area:
            cur = host.get(owner)
            if cur is None or sizes[area] < sizes[cur[0]]:
                host[owner] = (area, step)
    steps_by_area: list[list[tuple[list[int], list[int]]]] = [[list(map(list, s)) for s in c] for c in chains]
    for small, (area, step) in sorted(host.items(), reverse=True):
        if small in host.values():
            continue
        back, fwd = steps_by_area[small][0]
        steps_by_area[area][step] = (steps_by_area[area][step][0] + back, steps_by_area[area][step][1] + fwd)
        steps_by_area[small] = []
    kept = [i for i, s in enumerate(steps_by_area) if any(b or f for b, f in s)]
    merged_single = len(chains) - len(kept)
    steps_by_area = [[(b, f) for b, f in steps_by_area[i] if b or f] for i in kept]
    k_max = 1 if merged_single else 0

    group, base, conflicts = _directions(ms, steps_by_area)
    a = len(steps_by_area)
    va, vs, vp, vd = [], [], [], []
    for ai, steps in enumerate(steps_by_area):
        for si, (back, fwd) in enumerate(steps):
            for p in back:
                va.append(ai), vs.append(si), vp.append(p), vd.append(-1)
            for p in fwd:
                va.append(ai), vs.append(si), vp.append(p), vd.append(1)
    visits = (np.array(va, np.int64), np.array(vs, np.int64), np.array(vp, np.int64), np.array(vd, np.int64))

    draft = LacingAreas(
        visit_area=visits[0], visit_step=visits[1], visit_point=visits[2], visit_side=visits[3],
        area_sets=np.array([len(s) for s in steps_by_area], np.int64), area_group=group,
        area_flip=np.zeros(a, np.int64), area_direction=base, area_endpoints=np.zeros((a, 4, 2)),
        order=np.arange(a), entry=np.zeros(a, np.int64), connect_length_mm=0.0, anneal_iterations=0,
        direction_conflicts=0, merged_single=0, k_max=0, unassigned=np.zeros(0, np.int64),
        unassigned_xy=np.zeros((0, 2)),
    )
    progress("areas", 0.3, f"{a} areas; cost matrix")
    ends = np.zeros((a, 4, 2, 2))  # entry option -> (first point xy, last point xy)
    endpoints = np.zeros((a, 4, 2))
    for ai in range(a):
        for k in range(4):
            seq = draft.sequence(ai, k)
            ends[ai, k, 0] = ms.point_xy[seq[0][0]]
            ends[ai, k, 1] = ms.point_xy[seq[-1][0]]
            endpoints[ai, k] = ends[ai, k, 0]
    cost = np.linalg.norm(ends[:, None, :, None, 1, :] - ends[None, :, None, :, 0, :], axis=-1)
    if crossing_cost_mm:
        cost += crossing_cost_mm * _rungs_crossed(draft, ms, ends)
    for i in range(a):
        cost[i, i] = np.inf
    allowed = np.zeros((a, 4), dtype=bool)
    allowed[base > 0, 0:2] = True
    allowed[base < 0, 2:4] = True
    ap = params.areas
    order, entry, flips, total, iters = anneal_order(cost, allowed, group, ap.anneal_t0, ap.anneal_cooling, ap.anneal_max_iter, seed, cancel)
    flip_area = flips[group].astype(np.int64) if a else np.zeros(0, np.int64)
    direction = np.where(flip_area > 0, -base, base)
    progress("areas", 0.95, "done")
    left = [i for i in range(len(word.alive)) if word.alive[i] and word.fresh[i]]
    un_sets = sorted({int(ms.point_set[i]) for i in left})
    un_xy = [ms.point_xy[ms.members(s)[0]] for s in un_sets]
    return LacingAreas(
        visit_area=freeze(visits[0]), visit_step=freeze(visits[1]), visit_point=freeze(visits[2]),
        visit_side=freeze(visits[3]), area_sets=freeze(draft.area_sets), area_group=freeze(group),
        area_flip=freeze(flip_area), area_direction=freeze(direction), area_endpoints=freeze(endpoints),
        order=freeze(order), entry=freeze(entry), connect_length_mm=float(total), anneal_iterations=int(iters),
        direction_conflicts=int(conflicts), merged_single=int(merged_single), k_max=int(k_max),
        unassigned=freeze(np.array(un_sets, np.int64)),
        unassigned_xy=freeze(np.array(un_xy, np.float64).reshape(-1, 2)),
    )


def _rungs_crossed(draft: LacingAreas, ms: MergeSets, ends: np.ndarray) -> np.ndarray:
    """(a, a, 4, 4) float64: rungs of all areas that each straight connection between two areas crosses.

    A rung is the straight segment between two consecutive tunnels of an
    area's zig-zag (entered at its first step); ``ends[i, k]`` holds the
    first and last point of area ``i`` entered at ``k``.
    """
    a = len(ends)
    rungs = []
    for ai in range(a):
        xy = ms.point_xy[[p for p, _ in draft.sequence(ai, 0)]]
        rungs.append(np.stack([xy[:-1], xy[1:]], axis=1))
    seg = np.concatenate(rungs) if rungs else np.zeros((0, 2, 2))
    out = np.zeros((a, a, 4, 4))
    starts = ends[:, :, 0].reshape(-1, 1, 2)  # (a * 4, 1, 2): every entry of every area
    for i in range(a):  # one leaving area at a time, so memory grows with the areas, not their square
        for k in range(4):
            hit = segments_cross(ends[i, k, 1], starts, seg[None, :, 0], seg[None, :, 1])
            out[i, :, k, :] = hit.sum(axis=1).reshape(a, 4)
    return out


def draw_areas(areas: LacingAreas, merge_sets: MergeSets, layout, title: str = "") -> Canvas:
    """The contour with the lacing areas coloured and their order (paper Figure 8c)."""
    ms = merge_sets
    c = Canvas(title=title or f"{areas.n_areas} lacing areas")
    c.polygon(layout.contour_mm, fill="#f4f1ea", stroke="#333333", width=1.0)
    rank = {int(a): i for i, a in enumerate(areas.order)}
    for ai in range(areas.n_areas):
        sel = np.flatnonzero(areas.visit_area == ai)
        col = colour(ai)
        for st in sorted(set(areas.visit_step[sel].tolist())):
            here = sel[areas.visit_step[sel] == st]
            pts = ms.point_xy[areas.visit_point[here]]
            if len(pts) >= 2:
                c.polyline(pts, stroke=col, width=2.5)
        for v in sel:
            c.dot(ms.point_xy[areas.visit_point[v]], radius_px=3.0, fill=col)
        if len(sel):
            centre = ms.point_xy[areas.visit_point[sel]].mean(axis=0)
            c.label(centre, f"A{rank.get(ai, ai) + 1}", size_px=10)
    for xy in areas.unassigned_xy:
        c.dot(xy, radius_px=5.0, fill=TUNNEL)
    return c
