"""Plane geometry shared by the route, the strings, the stitch plan and the lacing figures: proper segment crossings, polyline lengths."""

from __future__ import annotations

import numpy as np


def polyline_length(xy: np.ndarray) -> float:
    """Length of the polyline through the points ``xy`` (k, 2); 0 for fewer than two."""
    return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0


def outward(t: np.ndarray) -> np.ndarray:
    """(k, 2): the normal ``(t_y, -t_x)`` of each unit tangent ``t`` (k, 2), pointing out of a counter-clockwise contour."""
    return np.stack([t[:, 1], -t[:, 0]], axis=1)


def segments_cross(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Proper crossings between segment p-q and segments a[i]-b[i] (any shapes that broadcast, last axis 2)."""
    def orient(x, y, z):
        return (y[..., 0] - x[..., 0]) * (z[..., 1] - x[..., 1]) - (y[..., 1] - x[..., 1]) * (z[..., 0] - x[..., 0])

    d1 = orient(a, b, p)
    d2 = orient(a, b, q)
    d3 = orient(p, q, a)
    d4 = orient(p, q, b)
    tol = 1e-9
    return (d1 * d2 < -tol) & (d3 * d4 < -tol)


BOX_SLACK_MM = 1e-3
"""Bounding boxes farther apart than this hold no crossing that :func:`segments_cross` finds (coordinates in mm)."""


class Segments:
    """Segments a[j]-b[j] (each (w, 2)) with their bounding boxes, to test many legs against.

    Only pairs whose bounding boxes come within ``BOX_SLACK_MM`` of each
    other are tested with :func:`segments_cross`: segments farther apart
    cannot cross, and the slack is far beyond the rounding of the
    orientation test.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray) -> None:
        self.a, self.b = a, b
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        self._x0, self._y0, self._x1, self._y1 = lo[:, 0].copy(), lo[:, 1].copy(), hi[:, 0].copy(), hi[:, 1].copy()

    def __len__(self) -> int:
        return len(self.a)

    def _pairs(self, p: np.ndarray, q: np.ndarray, slack: float) -> tuple[np.ndarray, np.ndarray]:
        """(i, j): the legs p[i]-q[i] and segments j whose bounding boxes come within ``slack`` of each other."""
        lo, hi = np.minimum(p, q) - slack, np.maximum(p, q) + slack
        (x0, y0), (x1, y1) = lo.min(axis=0), hi.max(axis=0)
        near = np.flatnonzero((self._x1 >= x0) & (self._y1 >= y0) & (self._x0 <= x1) & (self._y0 <= y1))
        i, j = np.nonzero(
            (lo[:, None, 0] <= self._x1[near]) & (hi[:, None, 0] >= self._x0[near])
            & (lo[:, None, 1] <= self._y1[near]) & (hi[:, None, 1] >= self._y0[near])
        )
        return i, near[j]

    def crossed_by(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """(m,) bool: which legs p[i]-q[i] (q (m, 2), p (m, 2) or one (2,) start for all) properly cross any of the segments."""
        out = np.zeros(len(q), dtype=bool)
        if not len(q) or not len(self.a):
            return out
        i, j = self._pairs(p, q, BOX_SLACK_MM)
        out[i[segments_cross(p if p.ndim == 1 else p[i], q[i], self.a[j], self.b[j])]] = True
        return out

    def near(self, p: np.ndarray, q: np.ndarray, dist: float) -> np.ndarray:
        """(m,) bool: which legs p[i]-q[i] (``p`` as in :meth:`crossed_by`) cross or come within ``dist`` of any of the segments."""
        out = np.zeros(len(q), dtype=bool)
        if not len(q) or not len(self.a):
            return out
        p = np.broadcast_to(p, q.shape)
        i, j = self._pairs(p, q, max(dist, BOX_SLACK_MM))
        a, b, c, d = p[i], q[i], self.a[j], self.b[j]
        gap = np.minimum.reduce([_point_segment(a, c, d), _point_segment(b, c, d), _point_segment(c, a, b), _point_segment(d, a, b)])
        out[i[segments_cross(a, b, c, d) | (gap < dist)]] = True
        return out


def _point_segment(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from each point x[k] to segment a[k]-b[k]."""
    d = b - a
    t = np.clip(((x - a) * d).sum(axis=1) / np.maximum((d * d).sum(axis=1), 1e-18), 0.0, 1.0)
    return np.hypot(*(a + t[:, None] * d - x).T)


def legs_cross_any(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m,) bool: which segments p[i]-q[i] properly cross any of the segments a[j]-b[j]."""
    return Segments(a, b).crossed_by(p, q)


def polyline_crossings(xy: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    """All proper crossings between non-adjacent segments of a polyline."""
    return segment_crossings(xy[:-1], xy[1:], skip=2)


def segment_crossings(a: np.ndarray, b: np.ndarray, skip: int = 1) -> list[tuple[int, int, np.ndarray]]:
    """Proper crossings (i, j, point) with i + skip <= j between the segments a[k]-b[k] ((n, 2) each)."""
    out = []
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    for i in range(len(a)):
        cand = np.flatnonzero(
            (np.arange(len(a)) >= i + skip) & (lo[:, 0] <= hi[i, 0]) & (hi[:, 0] >= lo[i, 0]) & (lo[:, 1] <= hi[i, 1]) & (hi[:, 1] >= lo[i, 1])
        )
        if not len(cand):
            continue
        hit = cand[segments_cross(a[i], b[i], a[cand], b[cand])]
        for j in hit:
            d1, d2 = b[i] - a[i], b[j] - a[j]
            den = d1[0] * d2[1] - d1[1] * d2[0]
            t = ((a[j][0] - a[i][0]) * d2[1] - (a[j][1] - a[i][1]) * d2[0]) / den if den else 0.5
            out.append((i, int(j), a[i] + t * d1))
    return out
