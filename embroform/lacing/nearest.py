"""Distances from points to the cut contour's segments, exact, through an index.

The seating and the pass ends ask, thousands of times, how far points lie
from the cut: inside it (the tie-in's depth) and outside it (how far out in
the opening an end stitch or a float lies). :class:`SegmentIndex` answers
with a k-d tree of points sampled along the contour's segments and then the
exact distance to every segment that can be nearest, so that its answers are
the brute-force minimum over all segments, bit for bit
(:func:`segment_distances` is the one formula both use).
"""

from __future__ import annotations

import numpy as np

__all__ = ["SegmentIndex", "segment_distances"]

INDEX_SLACK_MM = 1e-6
"""Radius added to every index search: far beyond the rounding of sample positions and tree distances (coordinates in mm)."""

FIRST_NEIGHBOURS = 16
"""Samples fetched per point at first; a point with more within its search radius is asked again with four times as many."""


def segment_distances(points: np.ndarray, a: np.ndarray, d: np.ndarray, ll: np.ndarray) -> np.ndarray:
    """Distance from ``points`` to segments from ``a`` along ``d`` (``ll`` their squared lengths, at least 1e-24).

    Any shapes that broadcast, last axis 2 (``ll`` without it): (k, 1, 2)
    points against (1, s, 2) segments give (k, s); (m, 2) against (m, 2)
    give the m pairs' distances, equal to the same pairs' in the first form.
    """
    rx, ry = points[..., 0] - a[..., 0], points[..., 1] - a[..., 1]
    u = np.clip((rx * d[..., 0] + ry * d[..., 1]) / ll, 0.0, 1.0)
    ex = points[..., 0] - (a[..., 0] + u * d[..., 0])
    ey = points[..., 1] - (a[..., 1] + u * d[..., 1])
    return np.sqrt(ex * ex + ey * ey)


class SegmentIndex:
    """Segments ``a[j]``-``b[j]`` ((s, 2) float each) indexed for nearest-segment queries.

    Each segment is sampled at ``n`` points spaced at most ``gap`` apart (the
    median segment length), a half spacing from its ends, so every point of
    a segment lies within ``gap / 2`` of one of its samples.
    """

    def __init__(self, a: np.ndarray, b: np.ndarray) -> None:
        from scipy.spatial import cKDTree

        self.a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
        b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
        self.d = b - self.a
        self.ll = np.maximum(self.d[:, 0] * self.d[:, 0] + self.d[:, 1] * self.d[:, 1], 1e-24)
        self.lo, self.hi = np.minimum(self.a, b), np.maximum(self.a, b)
        length = np.sqrt(self.ll)
        gap = max(float(np.median(length)) if len(length) else 0.0, 1e-3)
        count = np.maximum(np.ceil(length / gap), 1).astype(np.int64)
        self.sample_segment = np.repeat(np.arange(len(count)), count)
        first = np.cumsum(count) - count
        t = (np.arange(len(self.sample_segment)) - first[self.sample_segment] + 0.5) / count[self.sample_segment]
        samples = self.a[self.sample_segment] + t[:, None] * self.d[self.sample_segment]
        self.half_gap = 0.5 * float((length / count).max()) if len(count) else 0.0
        self.tree = cKDTree(samples) if len(samples) else None

    def __len__(self) -> int:
        return len(self.a)

    def distances(self, points: np.ndarray, segments: np.ndarray) -> np.ndarray:
        """(m,) float64: distance from each point (m, 2) to its segment ``segments`` (m,) int."""
        return segment_distances(points, self.a[segments], self.d[segments], self.ll[segments])

    def meeting(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """(j,) int64: the segments whose bounding boxes meet the box ``lo``-``hi`` ((2,) each)."""
        return np.flatnonzero(~((self.hi[:, 0] < lo[0]) | (self.lo[:, 0] > hi[0]) | (self.hi[:, 1] < lo[1]) | (self.lo[:, 1] > hi[1])))

    def nearest(self, points: np.ndarray, reach) -> np.ndarray:
        """(k,) float64: each point's distance to the nearest segment where it is at most ``reach``, else inf.

        ``reach``: a float or (k,) floats. Where finite, the value equals
        the minimum of :func:`segment_distances` over all the segments.
        """
        q = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        reach = np.broadcast_to(np.asarray(reach, dtype=np.float64), (len(q),))
        out = np.full(len(q), np.inf)
        if self.tree is None or not len(q):
            return out
        n_samples = len(self.sample_segment)
        todo, k = np.arange(len(q)), FIRST_NEIGHBOURS
        while len(todo):
            k = min(k, n_samples)
            bound = reach[todo] + self.half_gap + INDEX_SLACK_MM
            dd, ii = self.tree.query(q[todo], k=k, distance_upper_bound=float(bound.max()))
            dd, ii = dd.reshape(len(todo), k), ii.reshape(len(todo), k)
            # the nearest sample's segment bounds the distance from above; a segment no farther than
            # that (and than reach) has a sample within the radius, as its points lie within half_gap of one
            near = np.isfinite(dd[:, 0])
            upper = np.full(len(todo), np.inf)
            upper[near] = self.distances(q[todo[near]], self.sample_segment[ii[near, 0]])
            radius = np.minimum(upper, reach[todo]) + self.half_gap + INDEX_SLACK_MM
            within = dd <= radius[:, None]
            within[:, 0] = False
            full = (dd[:, -1] <= radius) & (k < n_samples)
            rows, cols = np.nonzero(within & ~full[:, None])
            best = upper.copy()
            np.minimum.at(best, rows, self.distances(q[todo[rows]], self.sample_segment[ii[rows, cols]]))
            done = ~full
            out[todo[done]] = np.where(best[done] <= reach[todo[done]], best[done], np.inf)
            todo, k = todo[full], 4 * k
        return out
