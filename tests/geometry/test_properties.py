"""Invariants of segmentation, flattening and the patch graph on generated closed meshes."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from embroform.flatten import flatten
from embroform.graph import build_graph
from embroform.params import FlattenParams, SegmentParams
from embroform.segment import segment

from .helpers import assert_all_disks, perturbed, polygon_area, primitive, signed_area

SHAPES = [
    ("icosphere", {"subdivisions": 2}),
    ("capsule", {"count": (10, 10)}),
    ("cylinder", {"sections": 20}),
    ("cone", {"sections": 20}),
    ("box", {}),
    ("torus", {}),
]

PARAMS = SegmentParams(max_patches=10, max_rms_edge_error=0.03)


def _check_all(mesh, seed):
    seg = segment(mesh, PARAMS, seed=seed)
    labels = seg.labels
    # labels cover every face, numbered 0 .. n-1 without gaps
    assert labels.shape == (len(mesh.faces),)
    assert np.array_equal(np.unique(labels), np.arange(seg.n_patches))
    assert_all_disks(mesh, labels)
    flat = flatten(mesh, seg, FlattenParams())
    assert flat.flipped == 0
    assert flat.self_crossing == 0
    covered = np.concatenate([p.faces for p in flat.patches])
    assert np.array_equal(np.sort(covered), np.arange(len(mesh.faces)))
    for p in flat.patches:
        # never mirrored: the mesh's outward counter-clockwise faces stay counter-clockwise
        assert np.all(signed_area(p.uv, p.triangles) > 0)
        assert np.array_equal(mesh.faces[p.faces], p.vertices[p.triangles])
        assert polygon_area(p.uv[p.boundary]) > 0
        assert p.boundary_simple
        assert 0.5 < p.area_ratio < 1.5
    graph = build_graph(mesh, seg)
    _check_graph(mesh, seg, flat, graph)
    return seg, flat


def _check_graph(mesh, seg, flat, graph):
    verts_of = [set(p.vertices.tolist()) for p in flat.patches]
    for b in graph.boundaries:
        a, c = b.patches
        assert a < c
        for v in b.vertices.tolist():
            assert v in verts_of[a] and v in verts_of[c]
        assert b.length > 0
    total = 0.0
    for p in flat.patches:
        loop = mesh.vertices[p.vertices[p.boundary]]
        total += float(np.linalg.norm(loop - np.roll(loop, -1, axis=0), axis=1).sum())
    assert abs(sum(b.length for b in graph.boundaries) - total / 2) < 1e-9 * total
    # corners: vertices where at least three patches meet
    for v in graph.corners.tolist():
        assert sum(v in s for s in verts_of) >= 3


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(shape=st.sampled_from(SHAPES), amount=st.floats(0.0, 0.3), seed=st.integers(0, 1000))
def test_invariants_on_perturbed_primitives(shape, amount, seed):
    kind, kw = shape
    mesh = perturbed(primitive(kind, **kw), amount, seed)
    _check_all(mesh, seed)


def test_same_seed_same_segmentation():
    mesh = perturbed(primitive("icosphere", subdivisions=2), 0.1, 3)
    a = segment(mesh, PARAMS, seed=5)
    b = segment(mesh, PARAMS, seed=5)
    assert np.array_equal(a.labels, b.labels)


def test_trade_off_knob_gives_fewer_patches_when_looser():
    mesh = primitive("capsule", count=(12, 12))
    tight = segment(mesh, SegmentParams(max_rms_edge_error=0.01, max_patches=30), seed=0)
    loose = segment(mesh, SegmentParams(max_rms_edge_error=0.05, max_patches=30), seed=0)
    assert loose.n_patches < tight.n_patches
    f_tight = flatten(mesh, tight, FlattenParams())
    f_loose = flatten(mesh, loose, FlattenParams())
    assert f_tight.rms_edge_error <= 0.01 + 1e-9
    assert f_tight.rms_edge_error < f_loose.rms_edge_error <= 0.05


def test_cancel_token_stops_segmentation():
    import pytest

    from embroform.errors import Cancelled
    from embroform.progress import CancelToken

    token = CancelToken()
    token.cancel("test")
    with pytest.raises(Cancelled):
        segment(primitive("icosphere"), PARAMS, cancel=token)
