"""Outline figures of flattened patches: turning per millimetre and spikes."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.flatten import FlatPatch, outline_figures, windowed_turning
from embroform.segment.topology import build_topology, corner_vertices

from .helpers import primitive


def _patch(xy: np.ndarray) -> FlatPatch:
    n = len(xy)
    return FlatPatch(
        index=0, faces=np.zeros(0, np.int64), vertices=np.arange(n), triangles=np.zeros((0, 3), np.int64), uv=xy,
        boundary=np.arange(n), rms_edge_error=0.0, max_edge_error=0.0, area_ratio=1.0, flipped=0,
    )


def _circle(radius: float, n: int = 1000) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return radius * np.stack([np.cos(t), np.sin(t)], axis=1)


def _square_with(feature: str) -> np.ndarray:
    """A 40 mm square, resampled every 1 mm, with a 1.5 mm wide, 12 mm long spike out of or slit into its bottom side."""
    bottom = [(x, 0.0) for x in np.arange(0.0, 40.0, 1.0)]
    tip = (20.75, -12.0) if feature == "spike" else (20.75, 12.0)
    cut = [p for p in bottom if p[0] <= 20.0] + [tip] + [p for p in bottom if p[0] >= 21.5]
    rest = [(40.0, y) for y in np.arange(0.0, 40.0, 1.0)] + [(x, 40.0) for x in np.arange(40.0, 0.0, -1.0)] + [(0.0, y) for y in np.arange(40.0, 0.0, -1.0)]
    return np.asarray(cut + rest, dtype=np.float64)


def test_circle_turns_by_one_over_radius_and_has_no_spike():
    fig = outline_figures(_patch(_circle(20.0)), np.zeros(1000, bool), 1.0, 3.0, 60.0)
    assert fig.turning_mean == pytest.approx(1 / 20.0, rel=0.02)
    assert (fig.spikes, fig.corners) == (0, 0)


def test_scale_converts_mesh_units_to_millimetres():
    # 0.2 mesh units at 100 mm per unit is the 20 mm circle
    fig = outline_figures(_patch(_circle(0.2)), np.zeros(1000, bool), 100.0, 3.0, 60.0)
    assert fig.turning_mean == pytest.approx(1 / 20.0, rel=0.02)


@pytest.mark.parametrize("feature", ["spike", "slit"])
def test_a_spike_or_slit_is_one_sharp_point(feature):
    xy = _square_with(feature)
    square = outline_figures(_patch(np.asarray([(0, 0), (40, 0), (40, 40), (0, 40)], float)), np.zeros(4, bool), 1.0, 3.0, 60.0)
    fig = outline_figures(_patch(xy), np.zeros(len(xy), bool), 1.0, 3.0, 60.0)
    assert (square.spikes, fig.spikes) == (0, 1)
    assert fig.turning_mean > square.turning_mean


def test_a_sharp_point_at_a_3d_corner_is_counted_apart():
    xy = _square_with("spike")
    tip = int(np.argmin(xy[:, 1]))
    corners = np.zeros(len(xy), bool)
    corners[tip] = True
    fig = outline_figures(_patch(xy), corners, 1.0, 3.0, 60.0)
    assert (fig.spikes, fig.corners) == (0, 1)


def test_windowed_turning_of_a_convex_polygon_sums_to_a_full_turn():
    xy = _circle(5.0, 60)
    step = np.linalg.norm(xy[1] - xy[0])
    # windows that tile the outline exactly add up to 2 pi
    k = 6
    at = (np.arange(60 // k) * k + 0.5 * k - 0.5) * step
    assert windowed_turning(xy, k * step, at).sum() == pytest.approx(2 * np.pi)


def test_cube_corners_are_3d_corners_and_a_sphere_has_none():
    box = primitive("box")
    corners = corner_vertices(build_topology(box.vertices, box.faces), 60.0)
    assert corners.sum() == 8
    sphere = primitive("icosphere")
    assert not corner_vertices(build_topology(sphere.vertices, sphere.faces), 60.0).any()
