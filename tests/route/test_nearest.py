"""The contour's segment index answers exactly what measuring every segment answers, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from embroform.lacing.nearest import SegmentIndex, segment_distances
from embroform.lacing.passes import (
    CLEARANCE_REACH_MM,
    capped_depth,
    clearance_outside,
)


def signed_depth(points: np.ndarray, seg_a: np.ndarray, seg_b: np.ndarray, polygon) -> np.ndarray:
    """The brute force: distance of each point to every given segment, the nearest, positive inside ``polygon``."""
    d = seg_b - seg_a
    ll = np.maximum(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1], 1e-24)
    dist = segment_distances(points[:, None, :], seg_a[None], d[None], ll[None]).min(axis=1)
    inside = shapely.contains_xy(polygon, points[:, 0], points[:, 1])
    return np.where(inside, dist, -dist)


def _comb() -> np.ndarray:
    """A concave contour, counter-clockwise: a comb of thin teeth and slits, one side a fine arc, one long edge.

    Segment lengths range from 0.02 mm (the arc) to 60 mm (the bottom
    edge), so that some points have many samples within their reach.
    """
    top = []
    for k in range(6):
        x = 50.0 - 8.0 * k
        top += [[x, 10.0], [x, 30.0], [x - 1.5, 30.0], [x - 1.5, 10.0]]
    arc = np.linspace(np.pi / 2, 3 * np.pi / 2, 800)
    side = np.stack([-10.0 + 10.0 * np.cos(arc), 10.0 + 10.0 * np.sin(arc)], axis=1)
    return np.vstack([[[-10.0, 0.0], [50.0, 0.0], [50.0, 10.0]], top[1:], side[1:-1]])


def _points(xy: np.ndarray, n: int, seed: int) -> np.ndarray:
    """Random points over and around the contour, some on its corners and far off it."""
    rng = np.random.default_rng(seed)
    lo, hi = xy.min(axis=0) - 15.0, xy.max(axis=0) + 15.0
    spread = rng.uniform(lo, hi, size=(n, 2))
    near = xy[rng.integers(0, len(xy), n // 4)] + rng.normal(scale=0.3, size=(n // 4, 2))
    return np.vstack([spread, near, xy[::37], [[200.0, 200.0], [20.0, 5.0]]])


def _brute(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = b - a
    ll = np.maximum((d * d).sum(axis=1), 1e-24)
    return segment_distances(points[:, None, :], a[None], d[None], ll[None]).min(axis=1)


@pytest.mark.parametrize("reach", [0.05, 0.7, 2.0, 4.6, 10.0, 40.0, "mixed"])
def test_the_index_finds_the_nearest_segment_where_it_lies_within_reach(reach):
    xy = _comb()
    a, b = xy, np.roll(xy, -1, axis=0)
    q = _points(xy, 3000, seed=1)
    if reach == "mixed":
        reach = np.random.default_rng(2).uniform(0.0, 12.0, len(q))
    found = SegmentIndex(a, b).nearest(q, reach)
    every = _brute(q, a, b)
    assert np.isfinite(found).sum() > 50
    assert np.array_equal(found, np.where(every <= reach, every, np.inf))


def test_the_capped_depth_is_the_depth_to_the_segments_near_the_box_capped():
    """Inside capped at 2 mm, outside uncapped (and the other way round); the box is the points' own, 4.6 mm out."""
    xy = _comb()
    a, b = xy, np.roll(xy, -1, axis=0)
    poly = shapely.Polygon(xy)
    shapely.prepare(poly)
    index = SegmentIndex(a, b)
    reach = 4.6
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-25.0, 65.0, size=2) + rng.uniform(0.0, 12.0, size=(60, 2))
        box = (q.min(axis=0) - reach, q.max(axis=0) + reach)
        near = index.meeting(*box)
        if not len(near):
            continue
        depth = signed_depth(q, a[near], b[near], poly)
        got_in = capped_depth(index, poly, q, box, reach, inside_cap=2.0)[0]
        assert np.array_equal(got_in, np.minimum(depth, 2.0))
        got_out = capped_depth(index, poly, q, box, reach, outside_cap=2.0)[0]
        assert np.array_equal(got_out, np.maximum(depth, -2.0))


def _clearance_every_segment(q: np.ndarray, a: np.ndarray, b: np.ndarray, poly) -> np.ndarray:
    """The clearance measured against every segment near the points' box, as the seating defines it."""
    lo, hi = q.min(axis=0) - CLEARANCE_REACH_MM, q.max(axis=0) + CLEARANCE_REACH_MM
    near = ~(
        (np.maximum(a[:, 0], b[:, 0]) < lo[0]) | (np.minimum(a[:, 0], b[:, 0]) > hi[0])
        | (np.maximum(a[:, 1], b[:, 1]) < lo[1]) | (np.minimum(a[:, 1], b[:, 1]) > hi[1])
    )
    if not near.any():
        return np.full(len(q), CLEARANCE_REACH_MM)
    return np.minimum(-signed_depth(q, a[near], b[near], poly), CLEARANCE_REACH_MM)


def test_the_clearance_outside_equals_measuring_every_segment_near_the_points():
    """Batches of pass ends near the comb, deep inside a large sheet, and far off it; asked twice."""
    xy = _comb()
    big = np.array([[-200.0, -200.0], [200.0, -200.0], [200.0, 200.0], [-200.0, 200.0]])
    rng = np.random.default_rng(4)
    for contour in (xy, big):
        a, b = contour, np.roll(contour, -1, axis=0)
        poly = shapely.Polygon(contour)
        shapely.prepare(poly)
        clearance = clearance_outside(a, b, poly)
        batches = [rng.uniform(-20.0, 60.0, size=2) + rng.uniform(0.0, 15.0, size=(80, 2)) for _ in range(30)]
        batches += [rng.uniform(-5.0, 5.0, size=(20, 2)), rng.uniform(300.0, 310.0, size=(20, 2))]
        for q in batches:
            expected = _clearance_every_segment(q, a, b, poly)
            first = clearance(q)
            assert np.array_equal(first, expected)
            first[:] = -1.0  # the caller's copy: the answer kept for the next call stays as it was
            assert np.array_equal(clearance(q), expected)


def _dome(centre_x: float, depth: float) -> np.ndarray:
    """A counter-clockwise dome: an arc of 2000 segments, radius 10 round (``centre_x``, 0), over a 60 mm floor ``depth`` below."""
    ang = np.radians(np.linspace(20.0, 160.0, 2001))
    arc = np.stack([centre_x + 10.0 * np.cos(ang), 10.0 * np.sin(ang)], axis=1)
    return np.vstack([arc, [[-30.0, -depth], [30.0, -depth]]])


def test_the_index_finds_a_long_segment_behind_many_nearer_samples():
    """The floor lies nearer the dome's centre than the arc, but its samples lie farther than all of the arc's.

    The floor's samples straddle the point beneath the centre, so the
    nearest of them lies half a sample spacing off the floor's nearest
    point; the index must look past the first ``FIRST_NEIGHBOURS`` samples.
    """
    from embroform.lacing.nearest import FIRST_NEIGHBOURS

    depth = 9.999997
    floor = 2001  # the segment from (-30, -depth) to (30, -depth)
    first = SegmentIndex(_dome(0.0, depth), np.roll(_dome(0.0, depth), -1, axis=0))
    along = np.sort(first.tree.data[first.sample_segment == floor][:, 0])
    middle = len(along) // 2
    centre_x = 0.5 * (along[middle - 1] + along[middle])  # halfway between two of the floor's samples
    xy = _dome(centre_x, depth)
    a, b = xy, np.roll(xy, -1, axis=0)
    index = SegmentIndex(a, b)
    p = np.array([[centre_x, 0.0]])
    every = segment_distances(p[:, None, :], a[None], (b - a)[None], np.maximum(((b - a) ** 2).sum(axis=1), 1e-24)[None])[0]
    assert int(np.argmin(every)) == floor
    sample_dist = np.hypot(*(index.tree.data - p).T)
    nearer = sample_dist < sample_dist[index.sample_segment == floor].min()
    assert nearer.sum() > 4 * FIRST_NEIGHBOURS
    assert np.array_equal(index.nearest(p, 10.5), [every.min()])
