"""The connected 2D layout: rigid motions, overlap detection, determinism, fitting, errors."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import shapely

from embroform.errors import LayoutError
from embroform.graph import Boundary, PatchGraph
from embroform.layout import Layout, draw_layout, draw_trees, fit_scale, layout, prepare
from embroform.layout.geometry import (
    Hinge,
    build_hinges,
    pair_overlaps,
    polygon_area,
    segment_motions,
)
from embroform.params import Hoop, Params
from embroform.results import load_result

from .layout_shapes import box, polygon_patches

FAST = {"anneal_max_iter": 200, "spanning_trees": 3, "workers": 1}


def fast_params(**layout_changes) -> Params:
    return Params().replace(layout={**FAST, **layout_changes})


@pytest.fixture(scope="module")
def box_case():
    mesh, _labels, flat, graph = box((1.0, 1.5, 2.0), cells=3)
    return mesh, flat, graph, layout(flat, graph, mesh, fast_params())


# ------------------------------------------------------------------ rigid motions


def test_segment_motions_are_rotations_that_lay_one_segment_on_the_other():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    d = rng.normal(size=(50, 2))
    direction = d / np.linalg.norm(d, axis=1, keepdims=True)
    c = rng.normal(size=(50, 2))
    e = c + direction * np.linalg.norm(b - a, axis=1, keepdims=True)  # same length, any direction
    m = segment_motions(a, b, c, e)
    rot = m[:, :2, :2]
    assert np.allclose(np.einsum("kji,kjl->kil", rot, rot), np.eye(2))
    assert np.allclose(np.linalg.det(rot), 1.0)  # never a reflection
    moved_a = np.einsum("kij,kj->ki", rot, a) + m[:, :2, 2]
    moved_b = np.einsum("kij,kj->ki", rot, b) + m[:, :2, 2]
    assert np.allclose(moved_a, c) and np.allclose(moved_b, e)


def test_length_mismatch_is_split_evenly_between_the_two_ends():
    m = segment_motions(np.array([[0.0, 0.0]]), np.array([[2.0, 0.0]]), np.array([[0.0, 0.0]]), np.array([[0.0, 2.2]]))
    ends = np.array([[0.0, 0.0], [2.0, 0.0]]) @ m[0, :2, :2].T + m[0, :2, 2]
    assert np.allclose(ends, [[0.0, 0.1], [0.0, 2.1]])


def test_box_hinges_glue_the_whole_straight_side(box_case):
    mesh, flat, graph, _lay = box_case
    hinges = build_hinges(flat, graph, len(mesh.vertices), 1e-9, 1e-12)
    for h in hinges:
        assert not h.overlap.any()  # two box sides never overlap when they touch
        assert (h.span == [0, len(h.chain) - 2]).all()  # the straight side coincides entirely


# ------------------------------------------------------------------ the box layout


def test_box_layout_is_valid_rigid_and_glued(box_case):
    _mesh, flat, graph, lay = box_case
    assert isinstance(lay, Layout)
    assert lay.overlap_area_mm2 == 0.0
    assert lay.notes == ()
    assert len(lay.kept) == len(flat.patches) - 1 == 5
    s = lay.scale_mm_per_unit
    for i, p in enumerate(flat.patches):
        m = lay.matrix(i)
        assert np.linalg.det(m[:, :2]) > 0  # no reflection
        poly = lay.place(i, p.uv[p.boundary])
        ref = p.uv[p.boundary]
        lengths = np.linalg.norm(np.roll(poly, -1, 0) - poly, axis=1)
        assert np.allclose(lengths, s * np.linalg.norm(np.roll(ref, -1, 0) - ref, axis=1))
        assert polygon_area(poly) > 0  # still counter-clockwise: face side up
    for b, (parent, child), (g0, g1) in zip(lay.kept, lay.kept_patches, lay.touch_vertices, strict=True):
        assert set(graph.boundaries[b].patches) == {int(parent), int(child)}
        copies = []
        for patch in (parent, child):
            fp = flat.patches[patch]
            k = [int(np.flatnonzero(fp.vertices == g)[0]) for g in (g0, g1)]
            copies.append(lay.place(int(patch), fp.uv[k]))
        assert np.allclose(copies[0], copies[1], atol=1e-9)  # the two copies of the touching edge coincide


def test_box_contour_is_simple_and_maps_to_mesh_vertices(box_case):
    mesh, flat, _graph, lay = box_case
    ring = shapely.Polygon(lay.contour_mm)
    assert ring.is_valid and polygon_area(lay.contour_mm) > 0
    total = sum(polygon_area(lay.place(i, p.uv[p.boundary])) for i, p in enumerate(flat.patches))
    assert ring.area == pytest.approx(total, rel=1e-9)
    edges = {tuple(sorted((int(f[k]), int(f[(k + 1) % 3])))) for f in mesh.faces for k in range(3)}
    c = len(lay.contour_mm)
    for i in range(c):
        fp = flat.patches[lay.contour_patch[i]]
        assert fp.vertices[lay.contour_local[i]] == lay.contour_vertex[i]
        assert np.allclose(lay.place(int(lay.contour_patch[i]), fp.uv[[lay.contour_local[i]]])[0], lay.contour_mm[i])
        assert tuple(sorted((int(lay.contour_vertex[i]), int(lay.contour_vertex[(i + 1) % c])))) in edges


def test_box_fits_the_hoop_centred_with_margins(box_case):
    mesh, _flat, _graph, lay = box_case
    room = lay.margin_mm + lay.allowance_mm
    hw, hh = lay.hoop.width_mm / 2, lay.hoop.height_mm / 2
    x0, y0, x1, y1 = lay.bbox_mm
    assert x0 >= -hw + room - 1e-6 and x1 <= hw - room + 1e-6
    assert y0 >= -hh + room - 1e-6 and y1 <= hh - room + 1e-6
    assert np.isclose(x0, -x1) and np.isclose(y0, -y1)
    # tight: one of the two directions touches the usable field
    assert max((x1 - x0) / (2 * (hw - room)), (y1 - y0) / (2 * (hh - room))) == pytest.approx(1.0, rel=1e-6)
    assert lay.object_max_dim_mm == pytest.approx(2.0 * lay.scale_mm_per_unit)
    assert lay.min_clearance_mm >= lay.clearance_mm


def test_layout_round_trips_and_draws(box_case, tmp_path):
    _mesh, flat, _graph, lay = box_case
    from embroform.results import save_result

    save_result(lay, tmp_path, "layout")
    back = load_result(Layout, tmp_path, "layout")
    assert back.hoop == lay.hoop
    assert np.array_equal(back.contour_vertex, lay.contour_vertex)
    assert np.allclose(back.offsets_mm, lay.offsets_mm)
    assert back.objective == lay.objective and back.lacing_cost_mm == lay.lacing_cost_mm
    assert np.array_equal(back.farthest_seams, lay.farthest_seams)
    assert np.array_equal(back.seams_without_v, lay.seams_without_v)
    svg = draw_layout(back, flat).to_svg()
    assert svg.count("<polygon") >= len(flat.patches) + 1
    assert "#d62728" in svg  # touching edges marked


# ------------------------------------------------------------------ determinism


def test_same_seed_same_layout_whatever_the_worker_count():
    mesh, _labels, flat, graph = box((1.0, 1.2, 0.7), cells=2)
    a = layout(flat, graph, mesh, fast_params())
    b = layout(flat, graph, mesh, fast_params())
    c = layout(flat, graph, mesh, fast_params(workers=2))
    for other in (b, c):
        assert np.array_equal(a.kept, other.kept)
        assert np.array_equal(a.touch_edge, other.touch_edge)
        assert np.allclose(a.contour_mm, other.contour_mm)


# ------------------------------------------------------------------ overlap detection


def _square(x0, y0, s=1.0):
    return np.array([[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]])


def test_pair_overlaps_are_exact_on_crafted_squares():
    polys = [_square(0, 0), _square(0.5, 0.5), _square(3, 0), _square(1, 0)]
    got = pair_overlaps(polys)
    assert got[(0, 1)] == pytest.approx(0.25)
    assert got[(1, 3)] == pytest.approx(0.25)
    assert (0, 3) not in got  # sharing an edge is not an overlap
    assert all(2 not in k for k in got)


def _u_and_bar():
    """A U (notch 2 wide) and a 6-wide bar whose only shared boundary is the notch's floor."""
    u = np.array([[0, 0], [6, 0], [6, 6], [4, 6], [4, 2], [3.5, 2], [3, 2], [2.5, 2], [2, 2], [2, 6], [0, 6]], float)
    u_ids = list(range(11))
    # the bar: bottom side runs left to right; the middle part is the notch floor reversed
    bar = np.array([[-3, 0], [-1, 0], [-0.5, 0], [0, 0], [0.5, 0], [1, 0], [3, 0], [3, 1], [-3, 1]], float)
    bar_ids = [11, 8, 7, 6, 5, 4, 12, 13, 14]
    return polygon_patches([u, bar], [u_ids, bar_ids])


def test_hinges_flag_an_always_overlapping_pair():
    mesh, flat, graph = _u_and_bar()
    assert len(graph.boundaries) == 1 and len(graph.boundaries[0].vertices) == 5
    (h,) = build_hinges(flat, graph, len(mesh.vertices), 1e-9, 1e-12)
    assert h.overlap.all()


def test_unpackable_pair_is_reported_by_name():
    mesh, flat, graph = _u_and_bar()
    with pytest.raises(LayoutError) as err:
        layout(flat, graph, mesh, fast_params())
    assert "0-1" in err.value.message and "boundary 0" in err.value.message
    assert "--split auto" in err.value.hint


def test_a_bar_as_wide_as_the_notch_touches_without_overlap():
    mesh, flat, graph = _u_and_bar()
    u = flat.patches[0].uv
    bar = np.array([[-1, 0], [-0.5, 0], [0, 0], [0.5, 0], [1, 0], [1, 3], [-1, 3]], float)
    mesh, flat, graph = polygon_patches([u, bar], [list(range(11)), [8, 7, 6, 5, 4, 12, 13]])
    (h,) = build_hinges(flat, graph, len(mesh.vertices), 1e-9, 1e-12)
    assert not h.overlap.any()  # walls that coincide are touching, not overlapping
    assert (h.span == [0, 3]).all()  # the straight floor is glued whatever edge is chosen


# ------------------------------------------------------------------ trees


def test_spanning_trees_are_weighted_by_boundary_length():
    lengths = {0: 1.0, 1: 1.0, 2: 10.0}  # triangle 0-1, 1-2, 0-2; the 0-2 boundary is long
    pairs = {0: (0, 1), 1: (1, 2), 2: (0, 2)}
    graph = PatchGraph(3, tuple(Boundary(b, pairs[b], np.arange(2), lengths[b]) for b in range(3)), np.zeros(0, np.int64))
    empty = np.zeros((1, 3, 3))
    hinges = [Hinge(b, *pairs[b], empty, np.zeros((1, 2), np.int64), np.zeros((1, 2), np.int64), np.zeros(1, bool), False, np.arange(2)) for b in range(3)]
    rng = np.random.default_rng(0)
    without_long = 0
    draws = 300
    for _ in range(draws):
        (tree,) = draw_trees(3, hinges, graph, 1, rng)
        without_long += all(b != 2 for b, _u, _v in tree)
    # product weights: P(tree without the long boundary) = 1 / 21; uniform would give 1 / 3
    assert without_long / draws < 0.12


def test_wilson_draws_trees_in_proportion_to_their_weight_product():
    """The sampler's frequencies match the exact weighted distribution (enumerated by networkx)."""
    import networkx as nx

    from embroform.layout import weighted_spanning_tree

    g = nx.Graph()
    g.add_weighted_edges_from([(0, 1, 1.0), (1, 2, 4.0), (2, 3, 1.0), (3, 0, 2.0), (0, 2, 0.5), (1, 3, 3.0)])
    w = nx.to_numpy_array(g, nodelist=range(4), weight="weight")
    exact = {}
    for t in nx.SpanningTreeIterator(g):
        key = frozenset(tuple(sorted(e)) for e in t.edges())
        exact[key] = float(np.prod([g.edges[e]["weight"] for e in t.edges()]))
    total = sum(exact.values())
    rng = np.random.default_rng(1)
    draws = 16000
    seen = dict.fromkeys(exact, 0)
    for _ in range(draws):
        key = frozenset(tuple(sorted(e)) for e in weighted_spanning_tree(w, rng))
        seen[key] += 1  # a KeyError here would be a non-tree
    assert len(exact) == 16
    for key, weight in exact.items():
        p = weight / total
        sd = np.sqrt(p * (1 - p) / draws)
        assert abs(seen[key] / draws - p) < 5 * sd + 1e-3, (sorted(key), seen[key] / draws, p)


def test_distinct_trees_are_enumerated_when_there_are_few():
    _mesh, _labels, flat, graph = box((1, 1, 1), cells=1)
    hinges = build_hinges(flat, graph, 8, 1e-9, 1e-12)
    trees = draw_trees(6, hinges, graph, 20, np.random.default_rng(0))
    keys = {frozenset(b for b, _u, _v in t) for t in trees}
    assert len(keys) == len(trees) == 20  # a cube graph has 384 spanning trees: 20 distinct ones drawn


# ------------------------------------------------------------------ fitting


def test_fit_scale_rotates_a_long_layout_along_the_long_side():
    rect = np.array([[0, 0], [2, 0], [2, 1], [0, 1]], float)  # 2 x 1 units
    scale, angle, ext = fit_scale(rect, (100.0, 300.0))
    assert scale == pytest.approx(min(100 / 1, 300 / 2), rel=1e-6)
    assert abs(np.sin(angle)) == pytest.approx(1.0, abs=1e-6)  # turned by 90 degrees
    assert ext == pytest.approx([1, 2], rel=1e-6)


def test_requested_size_is_honoured_or_refused(box_case):
    mesh, flat, graph, lay = box_case
    small = layout(flat, graph, mesh, fast_params(size_mm=100.0))
    assert small.object_max_dim_mm == pytest.approx(100.0)
    assert small.scale_mm_per_unit == pytest.approx(50.0)
    with pytest.raises(LayoutError) as err:
        layout(flat, graph, mesh, fast_params(size_mm=lay.max_object_dim_mm * 1.2))
    assert "does not fit" in err.value.message


def test_a_hoop_too_small_for_its_margins_is_refused(box_case):
    mesh, flat, graph, _lay = box_case
    with pytest.raises(LayoutError):
        prepare(flat, graph, mesh, fast_params().replace(hoop=Hoop("custom", 20.0, 20.0)))


# ------------------------------------------------------------------ runner


def test_runner_writes_layout_files_and_metrics(box_case, tmp_path):
    from embroform._runners import RUNNERS, RunContext
    from embroform.progress import NEVER, no_progress

    mesh, flat, graph, _lay = box_case
    ctx = RunContext(tmp_path / "m.obj", tmp_path, fast_params(), None, False, no_progress, NEVER)
    ctx.results.update({"mesh": mesh, "flatten": flat, "graph": graph})
    files = RUNNERS["layout"](ctx)
    names = {f.name for f in files}
    assert {"layout.json", "layout.npz", "layout.svg", "layout.png"} <= names
    m = ctx.metrics
    assert m["overlap_area_mm2"] == 0
    assert m["hoop_mm"] == [260.0, 400.0]
    assert 0 < m["hoop_fill"] < 1 and m["spanning_trees"] == 3 and m["anneal_states_per_s"] > 0
    assert m["object_max_dim_mm"] == pytest.approx(2.0 * m["layout_scale_mm_per_unit"], rel=1e-3)
    assert m["layout_objective"] == "lacing" and m["layout_lacing_cost"] > 0
    assert 0 < m["layout_seam_gap_mean_mm"] <= m["layout_seam_gap_max_mm"]
    far = m["layout_farthest_seams"]
    assert 1 <= len(far) <= 3 and far[0]["gap_mean_mm"] >= far[-1]["gap_mean_mm"]
    assert far[0]["boundary"] not in _lay.kept.tolist() and len(far[0]["patches"]) == 2
    # nothing is pruned on a box, so every open seam can open as a V
    assert m["layout_seams_without_v"] == [] and m["layout_lacing_share_without_v"] == 0
    json.dumps(m)


# ------------------------------------------------------------------ splitting


def test_split_patch_cuts_a_patch_into_flat_disks_and_rebuilds_the_graph():
    from embroform.layout.split import Collision, split_patch

    mesh, _labels, flat, graph = box((1.0, 1.0, 1.0), cells=4)
    p = flat.patches[0]
    lo, hi = p.uv.min(axis=0), p.uv.max(axis=0)
    col = Collision(0, 2, -1, np.array([lo[0], (lo[1] + hi[1]) / 2]), np.array([hi[0], (lo[1] + hi[1]) / 2]))
    flat2, graph2, seg, report = split_patch(mesh, flat, col)
    assert len(flat2.patches) == 7 and seg.n_patches == 7
    new = flat2.patches[6]
    assert new.index == 6 and "patch 0 split into patches 0, 6" in report
    assert sorted(np.concatenate([flat2.patches[0].faces, new.faces]).tolist()) == sorted(p.faces.tolist())
    for q in (flat2.patches[0], new):
        assert polygon_area(q.uv[q.boundary]) > 0  # a counter-clockwise disk, uv kept
        assert np.allclose(q.uv, p.uv[[int(np.flatnonzero(p.vertices == g)[0]) for g in q.vertices]])
    assert any(set(b.patches) == {0, 6} for b in graph2.boundaries)
    lay = layout(flat2, graph2, mesh, fast_params())
    assert lay.overlap_area_mm2 == 0 and lay.n_patches == 7


def test_split_refuses_a_cut_that_leaves_nothing():
    from embroform.layout.split import Collision, split_patch

    mesh, _labels, flat, _graph = box((1.0, 1.0, 1.0), cells=1)  # two triangles per side: too small to cut
    with pytest.raises(LayoutError):
        split_patch(mesh, flat, Collision(0, 2, -1, np.zeros(2), np.ones(2)))


def test_cancel_stops_the_layout(box_case):
    from embroform.errors import Cancelled
    from embroform.progress import CancelToken

    mesh, flat, graph, _lay = box_case
    token = CancelToken()
    token.cancel("test")
    with pytest.raises(Cancelled):
        layout(flat, graph, mesh, fast_params(), cancel=token)


def test_annealing_distance_terms_see_gaps_and_penetration(box_case):
    from embroform.layout.anneal import Annealer

    mesh, flat, graph, _lay = box_case
    prep = prepare(flat, graph, mesh, fast_params())
    ann = Annealer(prep.problem, prep.trees[0])
    side = flat.patches[0].uv.max(axis=0) - flat.patches[0].uv.min(axis=0)
    t = np.stack([np.eye(3)] * 6)
    got = {}
    for gap in (-0.5, -0.1, 0.0, 0.05):
        t[1][:2, 2] = flat.patches[0].uv.min(axis=0) - flat.patches[1].uv.min(axis=0) + [side[0] + gap, 0.0]
        d, o = ann.pair_terms(t, np.array([0]), np.array([1]))
        got[gap] = (float(d[0]), float(o[0]))
    assert got[0.05][0] == pytest.approx(0.05, abs=1e-6) and got[0.05][1] == 0  # a gap is measured
    assert abs(got[0.0][0]) < 1e-9 and got[0.0][1] == 0  # side by side: touching, no overlap
    assert got[-0.1][0] == pytest.approx(-0.1, abs=1e-6) and got[-0.1][1] > 0  # penetration seen
    assert got[-0.5][1] > got[-0.1][1]  # deeper overlap costs more


def test_a_patch_whose_outline_crosses_itself_is_refused_by_name(box_case):
    mesh, flat, graph, _lay = box_case
    p = flat.patches[1]
    uv = p.uv.copy()
    a, b = p.boundary[0], p.boundary[1]
    uv[[a, b]] = uv[[b, a]]  # swap two neighbouring outline corners: the outline now crosses itself
    bad = replace(flat, patches=(flat.patches[0], replace(p, uv=uv), *flat.patches[2:]))
    with pytest.raises(LayoutError, match=r"patch\(es\) \[1\] crosses or touches itself"):
        prepare(bad, graph, mesh, fast_params())


def test_far_pairs_are_bounded_not_sampled_and_the_cost_is_unchanged(box_case):
    from embroform.layout.anneal import FAR_SLACK, Annealer

    mesh, flat, graph, _lay = box_case
    prep = prepare(flat, graph, mesh, fast_params())
    ann = Annealer(prep.problem, prep.trees[0])
    side = float(np.ptp(flat.patches[0].uv, axis=0).max())
    t = np.stack([np.eye(3)] * 6)
    for k in range(6):  # the six faces side by side in a row: neighbours touch, the others are a side apart
        t[k][:2, 2] = flat.patches[0].uv.min(axis=0) - flat.patches[k].uv.min(axis=0) + [k * side, 0.0]
    ext = ann.extents(t, np.arange(6))
    size = ann.size_of(ext)
    q, r = np.triu_indices(6, 1)
    d_all, o_all = ann.pair_terms(t, q, r)
    d, o = ann.near_pair_terms(t, ext, size, q, r)
    c_u = prep.problem.clearance_mm * size
    limit = FAR_SLACK * (c_u + ann.gsafe[q, r])
    far = d >= limit
    assert far.any() and (~far).any()
    assert np.allclose(d[~far], d_all[~far]) and np.array_equal(o[~far], o_all[~far])
    assert (d[far] <= d_all[far] + 1e-9).all()  # a lower bound of the sampled distance
    assert (o_all[far] == 0).all() and (d_all[far] >= c_u + ann.gsafe[q, r][far]).all()  # it costs nothing
