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
boxes' own corners (just outside them) take their place.
"""

from __future__ import annotations

import heapq

import numpy as np
import shapely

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


def _side(a: np.ndarray, b: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Signed area of (a, b, q) per row: > 0 when q lies left of a->b."""
    return (b[..., 0] - a[..., 0]) * (q[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (q[..., 0] - a[..., 0])


def _convex_corners(ring) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Convex corners of an oriented ring (material on the left) and their two neighbours."""
    c = np.asarray(ring.coords)[:-1]
    p, n = np.roll(c, 1, axis=0), np.roll(c, -1, axis=0)
    k = _side(p, c, n) > 1e-9
    return c[k], p[k], n[k]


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
    """

    def __init__(self, sheet, margin_mm: float, footprints, skirt_corners: np.ndarray, in_skirt, field) -> None:
        grown = sheet.buffer(margin_mm, join_style="mitre").simplify(SIMPLIFY_MM)
        feet = [f.buffer(FOOT_GROW_MM, join_style="mitre") for f in footprints]
        beyond = field.envelope.buffer(10.0 * (1.0 + margin_mm), join_style="mitre").difference(field)
        obstacle = shapely.union_all([grown, *feet, beyond])
        self._test = obstacle.buffer(-TEST_IN_MM, join_style="mitre")
        shapely.prepare(self._test)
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
        self.nodes, self._prev, self._next = v[keep], prev[keep], nxt[keep]
        self._adj = self._visibility()

    def _tangent(self, a: np.ndarray, b: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Whether legs a->b leave node k (the b end) with both its neighbours on one side."""
        return _side(a, b, self._prev[k]) * _side(a, b, self._next[k]) >= -1e-12

    def _free(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(m,) bool: which legs a[i]->b[i] stay in the opening."""
        if not len(a):
            return np.zeros(0, dtype=bool)
        return ~shapely.intersects(self._test, shapely.linestrings(np.stack([a, b], axis=1)))

    def _visibility(self) -> list[list[tuple[int, float]]]:
        n = len(self.nodes)
        adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
        if n < 2:
            return adj
        i, j = np.triu_indices(n, 1)
        a, b = self.nodes[i], self.nodes[j]
        ok = self._tangent(a, b, j) & self._tangent(b, a, i)
        i, j = i[ok], j[ok]
        ok = self._free(self.nodes[i], self.nodes[j])
        for x, y in zip(i[ok].tolist(), j[ok].tolist(), strict=True):
            d = float(np.hypot(*(self.nodes[x] - self.nodes[y])))
            adj[x].append((y, d))
            adj[y].append((x, d))
        return adj

    def _seen_from(self, q: np.ndarray) -> np.ndarray:
        """Nodes a leg from ``q`` reaches tangentially, within the opening."""
        k = np.arange(len(self.nodes))
        k = k[self._tangent(np.broadcast_to(q, self.nodes.shape), self.nodes, k)]
        return k[self._free(np.broadcast_to(q, (len(k), 2)), self.nodes[k])]

    def path(self, a: np.ndarray, b: np.ndarray, cancel: CancelToken = NEVER) -> list[np.ndarray] | None:
        """Where the shortest path a -> b in the opening bends (empty: straight), None if there is none.

        A path whose ends lie outside the opening (on the grown sheet or in
        a footprint) has none.
        """
        a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        if shapely.contains_xy(self._test, [a[0], b[0]], [a[1], b[1]]).any():
            return None
        if self._free(a[None], b[None])[0]:
            return []
        n = len(self.nodes)
        goal = np.zeros(n, dtype=bool)
        goal[self._seen_from(b)] = True
        to_goal = np.hypot(*(self.nodes - b).T)
        dist = np.full(n, np.inf)
        prev = np.full(n, -1)
        heap = []
        for k in self._seen_from(a).tolist():
            dist[k] = float(np.hypot(*(self.nodes[k] - a)))
            heapq.heappush(heap, (dist[k] + to_goal[k], k))
        best, best_end = np.inf, -1
        while heap:
            f, k = heapq.heappop(heap)
            if f >= best:
                break
            if f > dist[k] + to_goal[k] + 1e-9:
                continue
            cancel.check()
            if goal[k] and dist[k] + to_goal[k] < best:
                best, best_end = dist[k] + to_goal[k], k
            for m, d in self._adj[k]:
                nd = dist[k] + d
                if nd < dist[m]:
                    dist[m], prev[m] = nd, k
                    heapq.heappush(heap, (nd + to_goal[m], m))
        if best_end < 0:
            return None
        out = []
        k = best_end
        while k >= 0:
            out.append(self.nodes[k].copy())
            k = int(prev[k])
        return out[::-1]
