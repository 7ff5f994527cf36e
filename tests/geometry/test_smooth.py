"""Segmentation clean-up (spikes, slits) and best-first merging on small meshes."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.params import SegmentParams
from embroform.progress import NEVER, no_progress
from embroform.segment.charts import Segmenter
from embroform.segment.grow import DualGraph
from embroform.segment.smooth import corner_angles, sharp_corners, sharpness
from embroform.segment.topology import build_topology, chart_shape

from .helpers import assert_all_disks, perturbed, primitive

LIMIT = np.radians(60.0)  # the hemispheres' own seam has corners down to 72 degrees


def _hemispheres():
    mesh = primitive("icosphere", subdivisions=3)
    topo = build_topology(mesh.vertices, mesh.faces)
    labels = (topo.centroids[:, 2] < 0).astype(np.int64)
    return mesh, topo, labels


def _tooth(topo, labels):
    """A face of chart 1 on the seam whose far corner, given to chart 0, is a one-triangle spike."""
    angles = corner_angles(topo)
    for f in np.flatnonzero(labels == 1):
        across = labels[topo.neighbors[f]]
        if (across == 0).sum() == 1:
            k = int(np.flatnonzero(across == 0)[0])
            tip = int(topo.faces[f][(k + 2) % 3])  # the corner opposite the seam edge
            if angles[f][(k + 2) % 3] < LIMIT:
                return f, tip
    raise AssertionError("no tooth face found")


def test_a_one_triangle_spike_goes_back_to_the_chart_it_sticks_into():
    _, topo, labels = _hemispheres()
    f, _tip = _tooth(topo, labels)
    spiky = labels.copy()
    spiky[f] = 0
    out = sharp_corners(topo, spiky, corner_angles(topo), LIMIT, np.zeros(len(topo.vertices), bool), 0.0)
    assert out[f] == 1
    assert np.array_equal(out, labels), "only the spike moves"


def test_a_smooth_seam_has_no_sharp_corner_and_stays():
    _, topo, labels = _hemispheres()
    out = sharp_corners(topo, labels, corner_angles(topo), LIMIT, np.zeros(len(topo.vertices), bool), 0.05)
    assert np.array_equal(out, labels)


def test_a_spike_at_a_3d_corner_stays():
    _, topo, labels = _hemispheres()
    f, tip = _tooth(topo, labels)
    spiky = labels.copy()
    spiky[f] = 0
    exempt = np.zeros(len(topo.vertices), bool)
    exempt[tip] = True
    out = sharp_corners(topo, spiky, corner_angles(topo), LIMIT, exempt, 0.0)
    assert np.array_equal(out, spiky)


def _segmenter(mesh, copy: bool = False, **kw) -> Segmenter:
    topo = build_topology(mesh.vertices, mesh.faces)
    params = SegmentParams(max_patches=12, max_rms_edge_error=0.03, **kw)
    seg = Segmenter(topo, DualGraph(topo), params, 0, no_progress, NEVER, copy=copy)
    seg._initial()
    seg._make_disks()
    for r in seg._live():
        seg._flatten(r)
    seg._split_to_target()
    return seg


def test_merging_never_passes_the_error_bound_and_keeps_disks():
    mesh = perturbed(primitive("capsule", count=(12, 12)), 0.2, seed=3)
    seg = _segmenter(mesh, max_edge_ratio=0.0)
    before = len(seg._live())
    seg._merge()
    assert len(seg._live()) <= before
    assert seg._pooled_rms() <= 0.98 * seg.params.max_rms_edge_error + 1e-12
    assert_all_disks(mesh, seg._compact())
    for r, flat in seg.flats.items():
        assert np.array_equal(np.sort(flat.faces), np.flatnonzero(seg.labels == r)), "kept flattenings match the charts"


def test_merging_joins_charts_that_flatten_together():
    # split at a tight target, then merged under a loose one: charts join
    mesh = primitive("icosphere", subdivisions=3)
    seg = _segmenter(mesh)
    n = len(seg._live())
    seg.params = SegmentParams(max_patches=12, max_rms_edge_error=0.2)
    seg._merge()
    assert len(seg._live()) < n


def test_adopting_a_relabelling_that_pinches_a_chart_is_refused():
    mesh, topo, labels = _hemispheres()
    seg = Segmenter(topo, DualGraph(topo), SegmentParams(), 0, no_progress, NEVER)
    seg.labels = labels.copy()
    for r in (0, 1):
        seg._flatten(r)
    # give chart 0 a face of chart 1 that touches the seam at a vertex only: chart 0 then touches itself there
    on_seam = np.zeros(len(topo.vertices), bool)
    on_seam[topo.faces[labels == 0].reshape(-1)] = True
    corner_only = [f for f in np.flatnonzero(labels == 1) if on_seam[topo.faces[f]].sum() == 1 and not (labels[topo.neighbors[f]] == 0).any()]
    new = labels.copy()
    new[corner_only[0]] = 0
    assert not chart_shape(topo, new == 0).is_disk
    assert not seg._adopt(new, budget=np.inf)
    assert np.array_equal(seg.labels, labels)


def test_clean_up_leaves_disks_within_the_bound():
    mesh = perturbed(primitive("capsule", count=(12, 12)), 0.3, seed=5)
    seg = _segmenter(mesh)
    budget = max(seg.params.max_rms_edge_error, seg._pooled_rms()) ** 2 * seg.total_area * (1 + seg.params.fair_tolerance)
    seg._clean()
    assert_all_disks(mesh, seg._compact())
    assert sum(seg._score(f) for f in seg.flats.values()) <= budget * (1 + 1e-9)


def _flat_with_spike(topo, labels, chart: int):
    """Chart ``chart`` flattened, with one boundary vertex pushed far out: a spike only on the flattened outline."""
    import dataclasses

    from embroform.flatten import flatten_faces

    flat = flatten_faces(topo, np.flatnonzero(labels == chart), chart, 10, 5)
    loop = flat.boundary
    k = len(loop) // 2
    a, b = flat.uv[loop[k - 1]], flat.uv[loop[k + 1]]
    t = (b - a) / np.linalg.norm(b - a)
    uv = flat.uv.copy()
    uv[loop[k]] += 5.0 * np.linalg.norm(b - a) * np.array([t[1], -t[0]])  # outward of a counter-clockwise loop
    return dataclasses.replace(flat, uv=uv), int(flat.vertices[loop[k]])


def test_a_corner_sharp_only_on_the_flattened_outline_is_found():
    _, topo, labels = _hemispheres()
    angles = corner_angles(topo)
    none = np.zeros(len(topo.vertices), bool)
    spiky, tip = _flat_with_spike(topo, labels, 0)
    assert np.array_equal(sharp_corners(topo, labels, angles, LIMIT, none, 0.0), labels), "not sharp in 3D"
    out = sharp_corners(topo, labels, angles, LIMIT, none, 0.0, {0: spiky})
    at_tip = (topo.faces == tip).any(axis=1)
    assert (out[at_tip] == 1).sum() > (labels[at_tip] == 1).sum(), "faces at the tip go to the other chart"
    assert np.array_equal(out[~at_tip], labels[~at_tip])
    stale = {0: spiky}
    other = labels.copy()
    other[np.flatnonzero(labels == 0)[0]] = 1  # chart 0 no longer has the flattened faces
    assert np.array_equal(sharp_corners(topo, other, angles, LIMIT, none, 0.0, stale), sharp_corners(topo, other, angles, LIMIT, none, 0.0))


def test_sharpness_counts_the_sharp_corners_of_the_given_charts():
    _, topo, labels = _hemispheres()
    angles = corner_angles(topo)
    none = np.zeros(len(topo.vertices), bool)
    assert sharpness(topo, labels, angles, LIMIT, none, 0.0, {}, {0, 1}) == (0, 0.0)
    spiky, tip = _flat_with_spike(topo, labels, 0)
    count, excess = sharpness(topo, labels, angles, LIMIT, none, 0.0, {0: spiky}, {0})
    assert count == 1 and excess > 0
    assert sharpness(topo, labels, angles, LIMIT, none, 0.0, {0: spiky}, {1}) == (0, 0.0)
    exempt = none.copy()
    exempt[tip] = True
    assert sharpness(topo, labels, angles, LIMIT, exempt, 0.0, {0: spiky}, {0}) == (0, 0.0)


@pytest.mark.parametrize("copy", [False, True], ids=["cut outlines", "simplified copy"])
def test_mending_outlines_leaves_fewer_sharp_corners_and_disks_within_the_bound(copy):
    """Fewer corners sharper than the limit, every chart a disk, the error within the bound; on a simplified copy too."""
    mesh = perturbed(primitive("capsule", count=(12, 12)), 0.3, seed=5)
    seg = _segmenter(mesh, copy=copy)
    p = seg.params
    judge = seg._corner_judge()
    before = sharpness(seg.topo, seg.labels, *judge, seg.flats, seg._live())
    start = sum(seg._score(f) for f in seg.flats.values())
    budget = max(start, p.max_rms_edge_error**2 * seg.total_area * start / seg._final_score())
    assert before[0] > 0, "the case has sharp corners to mend"
    seg._mend_outlines()
    assert sharpness(seg.topo, seg.labels, *judge, seg.flats, seg._live())[0] < before[0]
    assert_all_disks(mesh, seg._compact())
    assert sum(seg._score(f) for f in seg.flats.values()) <= budget * (1 + 1e-9)


def _notched_cube():
    """A unit cube (an 8 x 8 grid on each side) whose top is chart 0 but for a tongue of chart 1: two cells wide, one deep, from one edge.

    Chart 0's outline dents around the tongue: two corners of -90 degrees
    one cell apart, a slit only over a window that holds both.
    """
    import trimesh

    box = trimesh.creation.box((1.0, 1.0, 1.0))
    v, f = box.vertices, box.faces
    for _ in range(3):
        v, f = trimesh.remesh.subdivide(v, f)
    topo = build_topology(v, f)
    c = topo.centroids
    top = c[:, 2] > 0.5 - 1e-9
    tongue = top & (c[:, 1] < -0.375) & (np.abs(c[:, 0]) < 0.125)
    labels = np.where(top & ~tongue, 0, 1).astype(np.int64)
    return topo, labels, tongue


def test_a_slit_wider_than_a_vertex_is_filled_at_its_whole_bottom():
    topo, labels, tongue = _notched_cube()
    assert tongue.sum() == 4
    none = np.zeros(len(topo.vertices), bool)
    at_tip = sharp_corners(topo, labels, corner_angles(topo), LIMIT, none, 0.3)
    assert 0 < np.sum(at_tip[tongue] == 0) < 4, "filled at its tip, the tongue keeps a side"
    out = sharp_corners(topo, labels, corner_angles(topo), LIMIT, none, 0.3, whole_bottom=True)
    assert np.all(out[tongue] == 0), "the whole tongue goes to the chart it dents"
    assert np.array_equal(out[~tongue], labels[~tongue])


def test_only_the_part_of_a_move_that_breaks_a_chart_is_undone():
    topo, _, _ = _notched_cube()
    c = topo.centroids
    labels = (c[:, 2] < 0.5 - 1e-9).astype(np.int64)  # the top is chart 0
    seg = Segmenter(topo, DualGraph(topo), SegmentParams(), 0, no_progress, NEVER)
    strip = (labels == 0) & (np.abs(c[:, 0] - 0.0625) < 0.0625)  # across the top: chart 0 falls in two
    new = labels.copy()
    new[strip] = 1
    tooth = np.flatnonzero((labels == 0) & ~strip & (labels[topo.neighbors] == 1).any(axis=1) & (c[:, 0] < -0.375))[0]
    new[tooth] = 1
    assert not chart_shape(topo, new == 0).is_disk
    whole = new.copy()
    seg._undo_breaking(labels, whole, 0)
    assert np.array_equal(whole, labels), "by default all that left the chart goes back"
    seg._undo_breaking(labels, new, 0, by_parts=True)
    assert np.array_equal(new[strip], labels[strip]), "the strip that cut chart 0 in two goes back"
    assert new[tooth] == 1, "the face that left chart 0 elsewhere stays moved"
    assert chart_shape(topo, new == 0).is_disk


def test_corners_are_counted_at_their_own_limit_and_their_excess_at_the_judges():
    topo, _, _ = _notched_cube()
    labels = (topo.centroids[:, 2] < 0.5 - 1e-9).astype(np.int64)  # the top is a square: four right-angled corners
    angles = corner_angles(topo)
    none = np.zeros(len(topo.vertices), bool)
    limit = np.radians(100.0)
    count, excess = sharpness(topo, labels, angles, limit, none, 0.0, {}, {0})
    assert count == 4 and excess == pytest.approx(4 * np.radians(10.0))
    assert sharpness(topo, labels, angles, limit, none, 0.0, {}, {0}, np.radians(60.0)) == (0, pytest.approx(excess))
