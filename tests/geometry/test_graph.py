"""The patch graph: shared boundaries as ordered chains, corners where three patches meet."""

from __future__ import annotations

import numpy as np

from embroform.graph import build_graph
from embroform.params import SegmentParams
from embroform.segment import Segmentation, segment, segmentation_from_labels

from .helpers import primitive


def test_box_graph_is_the_cube_graph():
    mesh = primitive("box", extents=(1.0, 2.0, 3.0))
    seg = segment(mesh, SegmentParams())
    graph = build_graph(mesh, seg)
    assert graph.n_patches == 6
    assert len(graph.boundaries) == 12
    assert sorted(round(b.length, 9) for b in graph.boundaries) == [1.0] * 4 + [2.0] * 4 + [3.0] * 4
    assert len(graph.corners) == 8
    corner_set = set(graph.corners.tolist())
    for i, b in enumerate(graph.boundaries):
        assert b.index == i
        assert len(b.vertices) == 2
        assert set(b.vertices.tolist()) <= corner_set
    # every pair of adjacent sides shares exactly one boundary
    pairs = [b.patches for b in graph.boundaries]
    assert len(set(pairs)) == 12


def test_chain_runs_counter_clockwise_around_first_patch():
    mesh = primitive("capsule", count=(12, 12))
    seg = segment(mesh, SegmentParams(max_patches=8))
    graph = build_graph(mesh, seg)
    f = mesh.faces
    half = {}
    for fi, tri in enumerate(f.tolist()):
        for k in range(3):
            half[(tri[k], tri[(k + 1) % 3])] = fi
    assert graph.boundaries
    for b in graph.boundaries:
        chain = b.vertices.tolist()
        assert len(chain) >= 2
        for u, v in zip(chain[:-1], chain[1:], strict=True):
            assert seg.labels[half[(u, v)]] == b.patches[0]
            assert seg.labels[half[(v, u)]] == b.patches[1]
        length = float(np.linalg.norm(np.diff(mesh.vertices[b.vertices], axis=0), axis=1).sum())
        assert abs(length - b.length) < 1e-12
        # chains end at corners unless closed
        if chain[0] != chain[-1]:
            assert chain[0] in set(graph.corners.tolist()) and chain[-1] in set(graph.corners.tolist())


def test_two_patches_sharing_a_closed_loop():
    mesh = primitive("icosphere", subdivisions=2)
    labels = (mesh.vertices[mesh.faces].mean(axis=1)[:, 2] > 0).astype(np.int64)
    seg = segmentation_from_labels(mesh, labels)
    graph = build_graph(mesh, seg)
    assert len(graph.boundaries) == 1
    b = graph.boundaries[0]
    assert b.vertices[0] == b.vertices[-1]
    assert len(graph.corners) == 0


def test_two_boundaries_between_the_same_pair():
    # a cylinder's side cut into two strips: the strips share two separate seams
    mesh = primitive("cylinder", sections=16)
    seg = segment(mesh, SegmentParams())
    graph = build_graph(mesh, seg)
    counts = {}
    for b in graph.boundaries:
        counts[b.patches] = counts.get(b.patches, 0) + 1
    assert 2 in counts.values()
    assert isinstance(seg, Segmentation)
