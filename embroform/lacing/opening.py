"""Shortest paths for the lacing through the opening, off the sheet (paper section 3.3.3).

The *opening* is the plane outside the cut sheet grown by a margin and
outside every tunnel's footprint: a float there lies on the stabiliser, not
on the sheet, and is caught by no tunnel but its own. :class:`OpeningPaths`
finds the shortest path between two points of the opening by a visibility
graph: a shortest path among polygonal obstacles bends only at convex
corners of the obstacles, and each of its legs touches the obstacles
tangentially at both ends (the corner's two neighbours lie on one side of
the leg), which rules out most pairs of corners before any geometric test.

Every bend is a lacing stitch point, so it must also lie outside every
tunnel's skirt box: corners inside a skirt box are not used, and the skirt
boxes' own corners (just outside them) take their place. Where the skirt
boxes themselves and the string's passes through the tunnels are walls
(``footprints`` = the skirt boxes, ``passes`` given), every corner is a
stitch point already and the paths are true shortest paths among the walls:
shortest paths in a disc whose ends do not interleave along its edge never
cross, which is what the route's ``cut`` (a segment no leg may cross) buys
in the ring round the sheet.
"""

from __future__ import annotations

import heapq

import numpy as np
import shapely

from ..geometry2d import Segments, segments_cross
from ..progress import NEVER, CancelToken

__all__ = ["OpeningPaths"]

SIMPLIFY_MM = 0.1
"""Tolerance to which the grown sheet is simplified before its corners are taken."""

NODE_OUT_MM = 0.02
"""Corners are taken this far outside the obstacles, so legs along an obstacle's edge are free."""

TEST_IN_MM = 0.15
"""Legs are tested against the obstacles shrunk by this much (the simplification may cut a corner)."""

FOOT_GROW_MM = TEST_IN_MM + 0.05
"""Tunnel footprints are grown by this much so a tested leg still clears the real footprint."""

PASS_HALF_MM = TEST_IN_MM + 0.1
"""Half-width of the obstacle a pass through a tunnel makes (it ends exactly at its stitches)."""


def _side(a: np.ndarray, b: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Signed area of (a, b, q) per row: > 0 when q lies left of a->b."""
    return (b[..., 0] - a[..., 0]) * (q[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (q[..., 0] - a[..., 0])


def _convex_corners(ring) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Convex corners of an oriented ring (material on the left) and their two neighbours."""
    c = np.asarray(ring.coords)[:-1]
    p, n = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
    k = _side(p, c, n) > 1e-9
    return c[k], p[k], n[k]


def _cut_key(cut) -> tuple | None:
    """A cut (a pair of (2,) points, or None) as a dictionary key."""
    return None if cut is None else tuple(np.asarray(cut, dtype=np.float64).ravel().tolist())


def _crosses(cut, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m,) bool: which segments a[i]->b[i] cross the segment ``cut`` (none when it is None)."""
    if cut is None or not len(a):
        return np.zeros(len(a), dtype=bool)
    return segments_cross(np.asarray(cut[0]), np.asarray(cut[1]), a, b)


class OpeningPaths:
    """Shortest paths between points of the opening, bending only at stitchable corners.

    Parameters
    ----------
    sheet : shapely Polygon or MultiPolygon
        Inside the cut contour, mm.
    margin_mm : float
        How far outside the cut a path stays.
    footprints : sequence of shapely Polygon
        Every tunnel's footprint.
    skirt_corners : (t, 4, 2) float
        Each skirt box's corners in ring order, grown a little (bend candidates).
    in_skirt : callable
        ``in_skirt(q)`` for (2,) float: whether a point lies in any skirt box.
    field : shapely Polygon
        Where the lacing may go at all (the hoop's field); paths stay inside it.
    passes : sequence of (k, 2) float, optional
        The string's runs through the tunnels, from entry stitch to exit
        stitch: no path crosses them; paths start and end at their ends.
    neck_mm : float, optional
        Where the sheet is narrower than this, legs may cross it (a hop over
        a neck, such as two patches touching at a corner); bends stay off the
        sheet all the same. 0 (the default): the sheet is a wall everywhere.
    """

    def __init__(self, sheet, margin_mm: float, footprints, skirt_corners: np.ndarray, in_skirt, field, passes=(), neck_mm: float = 0.0) -> None:
        whole = sheet.buffer(margin_mm, join_style="mitre").simplify(SIMPLIFY_MM)
        grown = whole if not neck_mm else sheet.buffer(-neck_mm / 2).buffer(neck_mm / 2 + margin_mm, join_style="mitre").simplify(SIMPLIFY_MM)
        feet = [f.buffer(FOOT_GROW_MM, join_style="mitre") for f in footprints]
        runs = [shapely.LineString(p).buffer(PASS_HALF_MM, cap_style="flat", join_style="mitre") for p in passes]
        beyond = field.envelope.buffer(10.0 * (1.0 + margin_mm), join_style="mitre").difference(field)
        obstacle = shapely.union_all([grown, *feet, *runs, beyond])
        self._test = obstacle.buffer(-TEST_IN_MM, join_style="mitre")
        shapely.prepare(self._test)
        self._out = obstacle.buffer(2.0 * NODE_OUT_MM, join_style="mitre").boundary
        shapely.prepare(self._out)
        outer = shapely.orient_polygons(obstacle.buffer(NODE_OUT_MM, join_style="mitre"))
        polys = list(outer.geoms) if hasattr(outer, "geoms") else [outer]
        parts = [_convex_corners(r) for poly in polys for r in (poly.exterior, *poly.interiors)]
        box = np.asarray(skirt_corners, dtype=np.float64).reshape(-1, 4, 2)
        parts.append((box.reshape(-1, 2), np.roll(box, 1, axis=1).reshape(-1, 2), np.roll(box, -1, axis=1).reshape(-1, 2)))
        v = np.vstack([c for c, _, _ in parts])
        prev = np.vstack([p for _, p, _ in parts])
        nxt = np.vstack([n for _, _, n in parts])
        keep = ~shapely.contains_xy(self._test, v[:, 0], v[:, 1])
        keep &= np.array([not in_skirt(q) for q in v], dtype=bool)
        if neck_mm:
            keep &= ~shapely.contains_xy(whole.buffer(-TEST_IN_MM), v[:, 0], v[:, 1])
        self.nodes, self._prev, self._next = v[keep], prev[keep], nxt[keep]
        self._adj = self._visibility()
        self._adj_len = [np.hypot(*(self.nodes[nbr] - self.nodes[k]).T) for k, nbr in enumerate(self._adj)]
        self._adj_cut: dict[tuple, tuple[list[np.ndarray], list[np.ndarray]]] = {}
        self._seen: dict[tuple | None, dict[tuple[float, float], np.ndarray]] = {}
        self._bend_id: dict[tuple[float, float], int] = {}
        self._bend_free = np.zeros((0, 0), dtype=np.int8)
        self._parts: np.ndarray | None = None

    def _tangent(self, a: np.ndarray, b: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Whether legs a->b leave node k (the b end) with both its neighbours on one side."""
        return _side(a, b, self._prev[k]) * _side(a, b, self._next[k]) >= -1e-12

    def _free(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(m,) bool: which legs a[i]->b[i] stay in the opening."""
        if not len(a):
            return np.zeros(0, dtype=bool)
        return ~shapely.intersects(self._test, shapely.linestrings(np.stack([a, b], axis=1)))

    def _visibility(self) -> list[np.ndarray]:
        """Each node's visible neighbours, as an int array."""
        n = len(self.nodes)
        if n < 2:
            return [np.zeros(0, dtype=np.int64) for _ in range(n)]
        i, j = np.triu_indices(n, 1)
        a, b = self.nodes[i], self.nodes[j]
        ok = self._tangent(a, b, j) & self._tangent(b, a, i)
        i, j = i[ok], j[ok]
        ok = self._free(self.nodes[i], self.nodes[j])
        i, j = i[ok], j[ok]
        src, dst = np.concatenate([i, j]), np.concatenate([j, i])
        order = np.argsort(src, kind="stable")
        src, dst = src[order], dst[order]
        cuts = np.searchsorted(src, np.arange(n + 1))
        return [dst[cuts[k] : cuts[k + 1]] for k in range(n)]

    def _seen_from(self, q: np.ndarray, cut) -> np.ndarray:
        """Nodes a leg from ``q`` reaches tangentially, within the opening and across no cut."""
        k = np.arange(len(self.nodes))
        k = k[self._tangent(np.broadcast_to(q, self.nodes.shape), self.nodes, k)]
        k = k[self._free(np.broadcast_to(q, (len(k), 2)), self.nodes[k])]
        return k[~_crosses(cut, np.broadcast_to(q, (len(k), 2)), self.nodes[k])]

    def reached(self, q: np.ndarray) -> np.ndarray:
        """(n,) bool: the corners that some path through the opening from ``q`` (2,) reaches."""
        if self._parts is None:
            from scipy.sparse import coo_matrix
            from scipy.sparse.csgraph import connected_components

            n = len(self.nodes)
            src = np.repeat(np.arange(n), [len(nbr) for nbr in self._adj])
            dst = np.concatenate(self._adj) if n else np.zeros(0, dtype=np.int64)
            graph = coo_matrix((np.ones(len(src)), (src, dst)), shape=(n, n))
            self._parts = connected_components(graph, directed=False)[1]
        if not self.in_opening(q):
            return np.zeros(len(self.nodes), dtype=bool)
        return np.isin(self._parts, self._parts[self._seen_from_each(np.asarray(q, dtype=np.float64)[None], None)[0]])

    def in_opening(self, q: np.ndarray) -> bool:
        """Whether a point (2,) lies in the opening (a path may start, end or bend there)."""
        return not bool(shapely.contains_xy(self._test, q[0], q[1]))

    def in_opening_all(self, points: np.ndarray) -> np.ndarray:
        """(k,) bool: :meth:`in_opening` of each point (k, 2)."""
        points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return ~shapely.contains_xy(self._test, points[:, 0], points[:, 1])

    def _adjacency(self, cut) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Each node's visible neighbours and the legs' lengths, less the legs that cross ``cut``."""
        if cut is None:
            return self._adj, self._adj_len
        key = _cut_key(cut)
        if key not in self._adj_cut:
            sizes = [len(nbr) for nbr in self._adj]
            src = np.repeat(np.arange(len(self._adj)), sizes)
            dst = np.concatenate(self._adj) if self._adj else np.zeros(0, dtype=np.int64)
            keep = np.split(~_crosses(cut, self.nodes[src], self.nodes[dst]), np.cumsum(sizes)[:-1])
            self._adj_cut[key] = (
                [nbr[k] for nbr, k in zip(self._adj, keep, strict=True)],
                [leg[k] for leg, k in zip(self._adj_len, keep, strict=True)],
            )
        return self._adj_cut[key]

    def _seen_from_each(self, points: np.ndarray, cut) -> list[np.ndarray]:
        """:meth:`_seen_from` of each point (k, 2), kept for the next path that starts, ends or bends there."""
        table = self._seen.setdefault(_cut_key(cut), {})
        out = []
        for key in map(tuple, points.tolist()):
            if key not in table:
                table[key] = self._seen_from(np.array(key), cut)
            out.append(table[key])
        return out

    def _bend_ids(self, points: np.ndarray) -> np.ndarray:
        """(m,) int64: each point's number among all the extra bend points and path ends seen so far."""
        ids = np.array([self._bend_id.setdefault(key, len(self._bend_id)) for key in map(tuple, points.tolist())], dtype=np.int64)
        size = len(self._bend_free)
        if len(self._bend_id) > size:
            grown = np.zeros((2 * len(self._bend_id),) * 2, dtype=np.int8)
            grown[:size, :size] = self._bend_free
            self._bend_free = grown
        return ids

    def _free_between_bends(self, src: np.ndarray, src_id: int, dst: np.ndarray, dst_ids: np.ndarray) -> np.ndarray:
        """:meth:`_free` of the legs from one numbered point (:meth:`_bend_ids`) to others, each leg tested once for all paths."""
        known = self._bend_free[src_id, dst_ids]
        todo = np.flatnonzero(known == 0)
        if len(todo):
            known[todo] = np.where(self._free(np.broadcast_to(src, (len(todo), 2)), dst[todo]), 1, -1)
            self._bend_free[src_id, dst_ids[todo]] = known[todo]
        return known == 1

    def escape(self, q: np.ndarray) -> np.ndarray:
        """(2,) float64: the point of the opening nearest to ``q`` (``q`` itself when it lies in the opening).

        The point lies just outside the walls, so a path can start there;
        it may still lie in a skirt box when the skirt boxes are no walls.
        """
        q = np.asarray(q, dtype=np.float64)
        if not shapely.contains_xy(self._test, q[0], q[1]):
            return q
        near = shapely.get_coordinates(shapely.shortest_line(self._out, shapely.points(q)))[0]
        return near

    def path(
        self, a: np.ndarray, b: np.ndarray, cancel: CancelToken = NEVER, cut=None, walls=None, extra=None, limit: float = np.inf
    ) -> list[np.ndarray] | None:
        """Where the shortest path a -> b in the opening bends (empty: straight), None if there is none.

        A path whose ends lie outside the opening (on the grown sheet or in
        a footprint) has none. ``cut``, a pair of (2,) points, is a segment
        no leg of the path may cross: a cut from the sheet out to the
        field's edge picks which way round the sheet the path goes.
        ``walls``, a pair of (w, 2) arrays, are further segments no leg may
        cross (the lacing already laid), and ``extra`` (m, 2) further points
        the path may bend at (their bends); both are optional. A path
        longer than ``limit`` mm is not looked for (None).
        """
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        if shapely.contains_xy(self._test, [a[0], b[0]], [a[1], b[1]]).any():
            return None
        wa, wb = (np.zeros((0, 2)), np.zeros((0, 2))) if walls is None else walls
        extra = np.zeros((0, 2)) if extra is None else np.asarray(extra, dtype=np.float64).reshape(-1, 2)
        if np.isfinite(limit):
            # a path no longer than the limit lies in an ellipse round a and b, within this box
            grow = 0.5 * float(np.sqrt(max(limit**2 - float(np.hypot(*(b - a))) ** 2, 0.0)))
            lo, hi = np.minimum(a, b) - grow, np.maximum(a, b) + grow
            near = (np.maximum(wa, wb) >= lo).all(axis=1) & (np.minimum(wa, wb) <= hi).all(axis=1)
            wa, wb = wa[near], wb[near]
            extra = extra[((extra >= lo) & (extra <= hi)).all(axis=1)]
        n, m = len(self.nodes), len(extra)
        pts = np.vstack([self.nodes, extra])
        laid = Segments(wa, wb)
        adj, adj_len = self._adjacency(cut)  # the corners' legs across the cut left out
        # the cut is one more segment no leg may cross (the crossing test is symmetric in its two segments)
        barred = laid if cut is None else Segments(np.vstack([wa, np.asarray(cut[0])[None]]), np.vstack([wb, np.asarray(cut[1])[None]]))

        def clear(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
            """(k,) bool: which legs src -> dst[i] cross neither the cut nor a wall."""
            return ~barred.crossed_by(src, dst)

        # which corners each extra point sees (the tangent test is at the corner, so it holds both ways)
        sees = np.zeros((m, n), dtype=bool)
        for e, k in enumerate(self._seen_from_each(extra, cut)):
            sees[e, k] = True
        seen_by = sees.T.copy()
        among: dict[int, np.ndarray] = {}
        ids = self._bend_ids(extra)

        def pals(e: int) -> np.ndarray:
            """The extra points a leg from extra point ``e`` reaches in the opening."""
            if e not in among:
                others = np.delete(np.arange(m), e)
                among[e] = others[self._free_between_bends(extra[e], int(ids[e]), extra[others], ids[others])]
            return among[e]

        def seen(q: np.ndarray) -> np.ndarray:
            """Nodes (tight corners, then extra points) a leg from the end ``q`` reaches."""
            k = self._seen_from_each(q[None], cut)[0]
            k = k[~laid.crossed_by(q, self.nodes[k])]
            if not m:
                return k
            e = np.arange(m)
            e = e[self._free_between_bends(q, int(self._bend_ids(q[None])[0]), extra, ids) & clear(q, extra)]
            return np.concatenate([k, n + e])

        def visible(k: int) -> tuple[np.ndarray, np.ndarray]:
            """Nodes a leg from node ``k`` reaches in the opening (walls and cut not yet tested), and the legs' lengths."""
            if k >= n:
                nbr = np.concatenate([np.flatnonzero(sees[k - n]), n + pals(k - n)])
                return nbr, np.hypot(*(pts[nbr] - pts[k]).T)
            if m:
                more = n + np.flatnonzero(seen_by[k])
                return np.concatenate([adj[k], more]), np.concatenate([adj_len[k], np.hypot(*(pts[more] - pts[k]).T)])
            return adj[k], adj_len[k]

        if self._free(a[None], b[None])[0] and clear(a, b[None])[0]:
            return []
        goal = np.zeros(n + m, dtype=bool)
        goal[seen(b)] = True
        to_goal = np.hypot(*(pts - b).T)
        dist = np.full(n + m, np.inf)
        prev = np.full(n + m, -1)
        heap = []
        for k in seen(a).tolist():
            dist[k] = float(np.hypot(*(pts[k] - a)))
            heapq.heappush(heap, (dist[k] + to_goal[k], k))
        best, best_end = np.inf, -1
        while heap:
            f, k = heapq.heappop(heap)
            if f >= min(best, limit):
                break
            if f > dist[k] + to_goal[k] + 1e-9:
                continue
            cancel.check()
            if goal[k] and dist[k] + to_goal[k] < best:
                best, best_end = dist[k] + to_goal[k], k
            nbr, leg = visible(k)
            nd = dist[k] + leg
            better = nd < dist[nbr]
            nbr, nd = nbr[better], nd[better]
            if len(laid) or m:
                # only the legs that would shorten a path are tested against the walls and the cut
                ok = clear(pts[k], pts[nbr])
                nbr, nd = nbr[ok], nd[ok]
            for j, d in zip(nbr.tolist(), nd.tolist(), strict=True):
                dist[j], prev[j] = d, k
                heapq.heappush(heap, (d + to_goal[j], j))
        if best_end < 0:
            return None
        out = []
        k = best_end
        while k >= 0:
            out.append(pts[k].copy())
            k = int(prev[k])
        return out[::-1]
