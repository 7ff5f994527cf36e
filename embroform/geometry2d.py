"""Plane geometry shared by the route and the lacing figures: proper segment crossings."""

from __future__ import annotations

import numpy as np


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


def legs_cross_any(p: np.ndarray, q: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m,) bool: which segments p[i]-q[i] properly cross any of the segments a[j]-b[j]."""
    if not len(p) or not len(a):
        return np.zeros(len(p), dtype=bool)
    return segments_cross(p[:, None], q[:, None], a[None], b[None]).any(axis=1)


def polyline_crossings(xy: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    """All proper crossings between non-adjacent segments of a polyline."""
    a, b = xy[:-1], xy[1:]
    out = []
    lo = np.minimum(a, b)
    hi = np.maximum(a, b)
    for i in range(len(a)):
        cand = np.flatnonzero(
            (np.arange(len(a)) > i + 1) & (lo[:, 0] <= hi[i, 0]) & (hi[:, 0] >= lo[i, 0]) & (lo[:, 1] <= hi[i, 1]) & (hi[:, 1] >= lo[i, 1])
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
