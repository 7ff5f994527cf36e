"""The issue's figures on the shared spot.obj mesh at default settings."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.flatten import flatten, outline_totals, outlines
from embroform.graph import build_graph
from embroform.mesh import load_mesh
from embroform.params import Params
from embroform.segment import segment

from .helpers import assert_all_disks


@pytest.mark.slow
def test_spot_at_default_settings(mesh_path):
    params = Params()
    mesh = load_mesh(mesh_path("spot.obj"))
    seg = segment(mesh, params.segment, seed=params.seed)
    assert seg.n_patches <= 12, "merging best first keeps spot at 12 patches or fewer"
    assert_all_disks(mesh, seg.labels)
    counts = np.bincount(seg.labels)
    assert counts.min() >= params.segment.min_patch_faces
    flat = flatten(mesh, seg, params.flatten)
    assert flat.flipped == 0
    assert flat.self_crossing == 0
    assert flat.rms_edge_error <= 0.02
    assert flat.max_edge_error < 0.35, "seams run through the tips (horns, ears, muzzle)"
    graph = build_graph(mesh, seg)
    assert len(graph.boundaries) >= seg.n_patches - 1
    # at the 121.7 mm the layout gave spot before its outlines were mended (5 spikes then)
    scale = 121.7 / float(np.ptp(mesh.vertices, axis=0).max())
    _, spikes, _ = outline_totals(outlines(mesh, flat, scale, params.flatten, params.segment.sharp_angle_deg), flat)
    assert spikes <= 3, "the corners still sharp on the flattened outlines are mended"
