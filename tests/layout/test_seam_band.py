"""The seam band: glued seam copies that cross within it are closed by the cut, not overlap."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from embroform.layout import UnpackableError, layout, prepare
from embroform.layout.geometry import polygon_area, seam_overlap_area
from embroform.params import Params

from .layout_shapes import polygon_patches

SCALE = 10.0
"""mm per mesh unit of the crafted pairs (fixed through ``size_mm``), so the 0.5 mm band is 0.05 units."""


def _params(mesh, band_mm: float = 0.5) -> Params:
    size = SCALE * float(np.ptp(mesh.vertices, axis=0).max())
    return Params().replace(
        layout={"anneal_max_iter": 100, "spanning_trees": 1, "workers": 1, "size_mm": size, "glue_band_mm": band_mm}
    )


def _pair(bump: float, arm: bool = False):
    """Patch 0 above a 6-edge straight seam, patch 1 below; patch 1's copy of the middle seam vertex is
    raised by ``bump`` (into patch 0). With ``arm``, patch 1 also reaches round patch 0's right side and
    into it, far from the seam."""
    top = np.array([[x, 0.0] for x in range(7)] + [[6, 3], [0, 3]], float)
    seam = [[6, 0], [5, 0], [4, 0], [3, bump], [2, 0], [1, 0], [0, 0]]
    if arm:
        bottom = np.array([[0, -3], [7, -3], [7, 2], [5, 2], [5, 1.5], [6.5, 1.5], [6.5, 0], *seam], float)
        ids = [9, 10, 11, 12, 13, 14, 15, 6, 5, 4, 3, 2, 1, 0]
    else:
        bottom = np.array([[0, -3], [6, -3], *seam], float)
        ids = [9, 10, 6, 5, 4, 3, 2, 1, 0]
    return polygon_patches([top, bottom], [list(range(9)), ids])


def test_copies_crossing_within_the_band_glue_and_pack():
    mesh, flat, graph = _pair(bump=0.01)  # 0.1 mm: the copies cross by a fifth of the band
    assert len(graph.boundaries) == 1
    with pytest.raises(UnpackableError):  # counted as overlap without the band
        layout(flat, graph, mesh, _params(mesh, band_mm=0.0))
    prep = prepare(flat, graph, mesh, _params(mesh))
    assert prep.band == pytest.approx(0.05) and prep.pruned == ()
    lay = layout(flat, graph, mesh, _params(mesh))
    assert lay.overlap_area_mm2 == 0.0 and lay.notes == ()
    assert lay.scale_mm_per_unit == pytest.approx(SCALE)
    assert lay.touch_span.tolist() == [[0, 5]]  # the whole seam is glued
    ring = shapely.Polygon(lay.contour_mm)
    assert ring.is_valid and polygon_area(lay.contour_mm) > 0
    assert ring.area == pytest.approx(36 * SCALE**2, rel=1e-3)  # one 6 x 6 piece
    # the glued inner seam vertices are not on the cut line; the rest map to patch vertices
    assert not set(lay.contour_vertex.tolist()) & {1, 2, 3, 4, 5}
    for i, (p, k) in enumerate(zip(lay.contour_patch, lay.contour_local, strict=True)):
        fp = flat.patches[int(p)]
        assert fp.vertices[k] == lay.contour_vertex[i]
        assert np.allclose(lay.place(int(p), fp.uv[[k]])[0], lay.contour_mm[i])


def test_copies_apart_by_more_than_the_band_are_still_refused():
    mesh, flat, graph = _pair(bump=0.3)  # 3 mm, six times the band
    with pytest.raises(UnpackableError) as err:
        layout(flat, graph, mesh, _params(mesh))
    assert "0-1 (boundary 0)" in err.value.message


def test_overlap_of_the_same_pair_away_from_the_seam_still_counts():
    mesh, flat, graph = _pair(bump=0.0, arm=True)  # seam copies coincide; the arm overlaps 0.5 units^2
    with pytest.raises(UnpackableError) as err:
        layout(flat, graph, mesh, _params(mesh, band_mm=5.0))
    assert "0-1 (boundary 0)" in err.value.message


def test_seam_overlap_area_removes_only_the_band():
    square = shapely.Polygon([(0, 0), (4, 0), (4, 4), (0, 4)])
    seam = np.array([[0.0, 0.0], [4.0, 0.0]])
    assert seam_overlap_area(square, seam, seam, 0.5) == pytest.approx(16 - 4 * 0.5)
    assert seam_overlap_area(square, seam, seam + [0, 4], 0.5) == pytest.approx(16 - 2 * 4 * 0.5)
