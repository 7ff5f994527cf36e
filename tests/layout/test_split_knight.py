"""Splitting unpackable patches on the coarse knight: chord cuts, region-aware choice, kept flattening."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from embroform.flatten import flatten
from embroform.graph import build_graph
from embroform.layout import UnpackableError, layout, layout_with_splits
from embroform.layout.geometry import polygon_area
from embroform.layout.split import (
    MIN_PART_FACES,
    _Dual,
    best_cut,
    boundary_loop,
    chords,
    hinge_collision,
    hinge_collisions,
    pick_collision,
    split_patch,
)
from embroform.mesh import load_mesh
from embroform.params import Params
from embroform.segment import segment
from tests.conftest import shared_mesh

QUICK = {"anneal_max_iter": 200, "spanning_trees": 4, "workers": 1}


@pytest.fixture(scope="module")
def knight():
    """The knight as published (not subdivided) at the default segmentation: mesh, flat patches, patch graph."""
    params = Params().replace(mesh={"subdivide": 0})
    mesh = load_mesh(shared_mesh("decimated-knight.off"), params.mesh)
    seg = segment(mesh, params.segment, seed=params.seed)
    flat = flatten(mesh, seg, params.flatten)
    return mesh, flat, build_graph(mesh, seg)


@pytest.fixture(scope="module")
def isolated(knight):
    """The pruned boundary that cuts a patch off at the default segmentation."""
    mesh, flat, graph = knight
    with pytest.raises(UnpackableError) as err:
        layout(flat, graph, mesh, Params().replace(layout=QUICK))
    assert err.value.hinge is not None and err.value.part
    return err.value


def test_every_chord_cuts_a_knight_patch_into_two_disks(knight):
    _mesh, flat, _graph = knight
    p = max(flat.patches, key=lambda q: len(q.faces))
    paths = chords(p)
    assert paths
    on_loop = set(p.boundary.tolist())
    for path, length in paths[:: max(1, len(paths) // 40)]:
        assert path[0] in on_loop and path[-1] in on_loop and path[0] != path[-1]
        assert not on_loop & set(path[1:-1])  # inside, so the cut crosses the patch once
        assert length == pytest.approx(np.linalg.norm(np.diff(p.uv[path], axis=0), axis=1).sum())
        side = _Dual(p.triangles).side(path, 0)
        assert 0 < side.sum() < len(side)
        for part in (side, ~side):
            assert boundary_loop(p.triangles[part]) is not None


def test_the_split_cuts_the_overlap_off_the_touching_edge(knight, isolated):
    mesh, flat, _graph = knight
    h = isolated.hinge
    col = pick_collision(flat, hinge_collisions(flat, h, h.a) + hinge_collisions(flat, h, h.b))
    assert col is not None and col.region is not None and col.region.area > 0
    cost, far = best_cut(flat.patches[col.patch], col)
    assert cost < 10  # a chord leaves (almost) none of the overlap on the touching side
    flat2, graph2, seg, report = split_patch(mesh, flat, col)
    new = len(flat.patches)
    assert f"patch {col.patch} split into patches {col.patch}, {new}" in report
    old = flat.patches[col.patch]
    parts = [flat2.patches[col.patch], flat2.patches[new]]
    assert sorted(np.concatenate([q.faces for q in parts]).tolist()) == sorted(old.faces.tolist())
    for q in parts:
        assert len(q.faces) >= MIN_PART_FACES
        assert polygon_area(q.uv[q.boundary]) > 0  # one counter-clockwise disk
        assert np.allclose(q.uv, old.uv[[int(np.flatnonzero(old.vertices == g)[0]) for g in q.vertices]])
    # the part that keeps the touching edge no longer reaches into the other patch there
    near = parts[0] if len(parts[0].faces) == int((~far).sum()) else parts[1]
    placed = shapely.Polygon(near.uv[near.boundary])
    assert shapely.intersection(placed, col.region).area <= 0.01 * col.region.area
    assert seg.n_patches == len(flat2.patches) == new + 1
    assert {frozenset(b.patches) for b in graph2.boundaries} >= {frozenset((col.patch, new))}


def test_a_split_keeps_the_flattening_error(knight, isolated):
    mesh, flat, _graph = knight
    h = isolated.hinge
    flat2, _g, _s, _r = split_patch(mesh, flat, hinge_collision(flat, h, h.a))
    assert flat2.rms_edge_error == pytest.approx(flat.rms_edge_error, rel=1e-9)
    for q in flat2.patches:
        assert q.area > 0 and q.rms_edge_error <= q.max_edge_error + 1e-12


def test_splitting_joins_the_isolated_patch_to_the_rest(knight):
    mesh, flat, graph = knight
    try:
        lay, flat2, _g, seg = layout_with_splits(flat, graph, mesh, Params().replace(layout=QUICK), max_splits=2)
    except UnpackableError as err:
        # two cuts are enough to join the isolated patch; what is left is a collision in the annealing
        assert err.collisions and not err.part
        assert "after 2 splits" in err.message
    else:
        assert lay.overlap_area_mm2 == 0 and seg is not None and len(lay.splits) <= 2
        assert len(flat2.patches) == len(flat.patches) + len(lay.splits)
