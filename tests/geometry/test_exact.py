"""Exactly developable shapes segment into their obvious pieces and flatten exactly."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.flatten import flatten
from embroform.graph import build_graph
from embroform.params import FlattenParams, SegmentParams
from embroform.segment import segment

from .helpers import assert_all_disks, polygon_area, primitive, signed_area


def _run(mesh):
    seg = segment(mesh, SegmentParams(), seed=0)
    flat = flatten(mesh, seg, FlattenParams())
    return seg, flat


def _planar(mesh, seg, r):
    from embroform.segment.topology import build_topology

    n = build_topology(mesh.vertices, mesh.faces).normals[seg.labels == r]
    return bool(np.all(n @ n[0] > 1 - 1e-9))


def test_box_is_six_flat_faces():
    mesh = primitive("box")
    seg, flat = _run(mesh)
    assert seg.n_patches == 6
    assert all(_planar(mesh, seg, r) for r in range(6))
    assert flat.max_edge_error < 1e-6
    assert flat.flipped == 0
    graph = build_graph(mesh, seg)
    assert len(graph.boundaries) == 12
    assert len(graph.corners) == 8


@pytest.mark.parametrize("sections", [16, 40])
def test_cylinder_is_two_caps_and_a_cut_side(sections):
    mesh = primitive("cylinder", sections=sections)
    seg, flat = _run(mesh)
    caps = [r for r in range(seg.n_patches) if _planar(mesh, seg, r)]
    assert len(caps) == 2
    assert 2 <= seg.n_patches - 2 <= 3, "the side (a ring) is cut into a few strips"
    assert_all_disks(mesh, seg.labels)
    assert flat.max_edge_error < 1e-6
    assert flat.flipped == 0
    for p in flat.patches:
        assert abs(p.area_ratio - 1) < 1e-6


def test_cone_is_cap_and_side_cut_through_apex():
    mesh = primitive("cone", radius=0.5, height=1.5, sections=32)
    seg, flat = _run(mesh)
    caps = [r for r in range(seg.n_patches) if _planar(mesh, seg, r)]
    assert len(caps) == 1
    assert 1 <= seg.n_patches - 1 <= 3
    apex = int(np.argmax(mesh.vertices[:, 2]))
    for p in flat.patches:
        if p.index not in caps:
            assert apex in p.vertices[p.boundary], "the apex (a cone point) lies on the side pieces' boundary"
    assert flat.max_edge_error < 1e-6
    assert flat.flipped == 0


@pytest.mark.parametrize("kind", ["box", "cylinder", "cone"])
def test_flat_patches_are_counter_clockwise_and_true_scale(kind):
    mesh = primitive(kind)
    seg, flat = _run(mesh)
    for p in flat.patches:
        assert np.all(signed_area(p.uv, p.triangles) > 0)
        assert polygon_area(p.uv[p.boundary]) > 0
        assert p.boundary_simple
        l3 = np.linalg.norm(mesh.vertices[p.vertices[p.triangles[:, 1]]] - mesh.vertices[p.vertices[p.triangles[:, 0]]], axis=1)
        l2 = np.linalg.norm(p.uv[p.triangles[:, 1]] - p.uv[p.triangles[:, 0]], axis=1)
        np.testing.assert_allclose(l2, l3, rtol=1e-6)


def test_box_sides_are_seen_from_outside():
    """uv is the side seen from outside: a rotation of (x, y) on top, a reflection underneath."""
    mesh = primitive("box")
    seg, flat = _run(mesh)
    from embroform.segment.topology import build_topology

    normals = build_topology(mesh.vertices, mesh.faces).normals
    checked = 0
    for p in flat.patches:
        nz = normals[p.faces[0], 2]
        if abs(nz) < 0.5:
            continue
        xy = mesh.vertices[p.vertices][:, :2]
        a = np.c_[xy, np.ones(len(xy))]
        coef, *_ = np.linalg.lstsq(a, p.uv, rcond=None)
        det = np.linalg.det(coef[:2, :2])
        assert abs(abs(det) - 1) < 1e-6
        assert np.sign(det) == np.sign(nz)
        checked += 1
    assert checked == 2
