"""The lacing term of the layout: matched seam samples, the compiled term, the objective and the fan trees."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely

from embroform.errors import ParamsError
from embroform.examples import example_mesh
from embroform.flatten import flatten
from embroform.graph import build_graph
from embroform.layout import kernel, layout, prepare
from embroform.layout.anneal import Annealer
from embroform.layout.lacing import (
    SHEET_DEPTH,
    SHEET_PROBES,
    SHEET_WEIGHT,
    fan_tree,
    lacing_figures,
    seam_gaps,
    seams_without_v,
    v_blockers,
)
from embroform.params import Params, params_from_recipe
from embroform.segment import segment

from .layout_shapes import box, random_rigid

SHORT = {"anneal_max_iter": 600, "spanning_trees": 4, "workers": 1}


@pytest.fixture(scope="module")
def box_prep():
    mesh, _labels, flat, graph = box((1.0, 1.5, 2.0), cells=3)
    params = Params().replace(layout={**SHORT, "objective": "lacing"})
    return mesh, flat, graph, prepare(flat, graph, mesh, params)


@pytest.fixture(scope="module")
def pebble():
    mesh = example_mesh("pebble")
    params = Params()
    seg = segment(mesh, params.segment, seed=params.seed)
    return mesh, flatten(mesh, seg, params.flatten), build_graph(mesh, seg)


def _plain_rungs(seams, t, flat, cells) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per sample with plain loops and exact polygons: gap, rung, and whether a probe lies near an outline.

    A probe counts as over the sheet when it lies inside one of the seam's two patches; the
    distance fields decide that ``SHEET_DEPTH`` cells from the outline, so probes within
    ``SHEET_DEPTH + 1`` cells of an outline are flagged and not compared.
    """
    gap, rung, near = np.zeros(len(seams)), np.zeros(len(seams)), np.zeros(len(seams), dtype=bool)
    for i in range(len(seams)):
        a, b = seams.patches[i]
        pa = t[a, :2, :2] @ seams.uv[i, :2] + t[a, :2, 2]
        pb = t[b, :2, :2] @ seams.uv[i, 2:] + t[b, :2, 2]
        covered = 0
        for q in SHEET_PROBES:
            x = shapely.Point(pa + q * (pb - pa))
            inside = False
            for p in (a, b):
                fp = flat.patches[p]
                poly = shapely.Polygon(fp.uv[fp.boundary] @ t[p, :2, :2].T + t[p, :2, 2])
                near[i] |= poly.exterior.distance(x) < (SHEET_DEPTH + 1.0) * cells[p]
                inside |= poly.contains(x)
            covered += inside
        gap[i] = np.linalg.norm(pb - pa)
        rung[i] = gap[i] * (1 + SHEET_WEIGHT * covered / len(SHEET_PROBES))
    return gap, rung, near


def test_matched_samples_are_one_point_of_the_seam_on_both_patches(box_prep):
    mesh, flat, _graph, prep = box_prep
    seams = prep.problem.seams
    # the box's patches are its sides in box coordinates: both copies of a sample map to one 3D point
    for i in range(len(seams)):
        a, b = seams.patches[i]
        xyz = []
        for p, uv in ((a, seams.uv[i, :2]), (b, seams.uv[i, 2:])):
            fp = flat.patches[p]
            k = int(np.argmin(np.linalg.norm(fp.uv - uv, axis=1)))
            # barycentric on the nearest boundary edge of the patch: interpolate the 3D vertices
            loop = fp.boundary
            pos = int(np.flatnonzero(loop == k)[0])
            best = None
            for j in (pos - 1, pos):
                u0, u1 = fp.uv[loop[j % len(loop)]], fp.uv[loop[(j + 1) % len(loop)]]
                f = float(np.clip(np.dot(uv - u0, u1 - u0) / np.dot(u1 - u0, u1 - u0), 0, 1))
                err = np.linalg.norm(u0 + f * (u1 - u0) - uv)
                if best is None or err < best[0]:
                    v0, v1 = fp.vertices[loop[j % len(loop)]], fp.vertices[loop[(j + 1) % len(loop)]]
                    best = (err, (1 - f) * mesh.vertices[v0] + f * mesh.vertices[v1])
            assert best[0] < 1e-9
            xyz.append(best[1])
        assert np.allclose(xyz[0], xyz[1], atol=1e-9)
    assert seams.weight.sum() == pytest.approx(sum(b.length for b in _graph.boundaries), rel=1e-9)
    assert set(np.unique(seams.boundary)) == {b.index for b in _graph.boundaries}


def test_glued_samples_have_no_gap(box_prep):
    _mesh, _flat, _graph, prep = box_prep
    ann = Annealer(prep.problem, prep.trees[0], "lacing")
    t = ann.place(ann.initial())
    gap, cover = seam_gaps(prep.problem.seams, t, prep.problem.fields)
    kept = np.isin(prep.problem.seams.boundary, [b for b, _u, _v in prep.trees[0].edges])
    # a box side's straight edge glues whole: every sample of a kept boundary coincides
    assert np.allclose(gap[kept], 0.0, atol=1e-9)
    assert (gap[~kept] > 1e-3).any() and not cover[kept].any()


def test_rungs_match_a_plain_reference_and_see_the_sheet(box_prep):
    _mesh, flat, _graph, prep = box_prep
    ann = Annealer(prep.problem, prep.trees[0], "lacing")
    rng = np.random.default_rng(11)
    compared = covered = 0
    for _ in range(12):
        t = np.stack([random_rigid(rng, 1.5) for _ in range(ann.n)])
        gap, rung, near = _plain_rungs(prep.problem.seams, t, flat, prep.problem.fields.cell)
        got = ann.rungs(t)
        assert np.allclose(seam_gaps(prep.problem.seams, t, prep.problem.fields)[0], gap, rtol=1e-12, atol=1e-12)
        assert np.allclose(got[~near], rung[~near], rtol=1e-9, atol=1e-12)
        compared += int((~near).sum())
        covered += int((rung[~near] > gap[~near] + 1e-12).sum())
    # the comparison covered most samples, and rungs over the sheet among them
    assert compared > 0.5 * 12 * len(prep.problem.seams) and covered >= 10


def test_lacing_kernel_matches_the_numpy_reference_on_random_moves(box_prep):
    _mesh, _flat, _graph, prep = box_prep
    ann = Annealer(prep.problem, prep.trees[0], "lacing")
    assert ann.lacing_factor > 0
    rng = np.random.default_rng(5)
    side = float(np.sqrt(prep.problem.area / ann.n))
    covered = floored = 0
    for _ in range(40):
        choice = np.asarray([rng.integers(len(al)) for al in ann.allowed], dtype=np.int64)
        t = ann.place(choice)
        rungs = ann.rungs(t)
        e = int(rng.integers(len(ann.tree.edges)))
        t_n = t.copy()
        s = ann.sub[e]
        t_n[s] = np.einsum("ij,sjk->sik", random_rigid(rng, side), t[s])
        out = np.empty_like(rungs)
        size = float(rng.uniform(0.5, 2.0)) * prep.problem.size_lb
        ex = ann.exempt(choice)
        got = kernel.lacing(
            t_n, ann.in_sub[e], rungs, ann.k_seam_pat, ann.k_seam_uv, ann.k_seam_w, ann.k_probes, ann.k_fpar,
            ann.k_values, ann.k_scal, size, ann.adj, ex, out,
        )
        ref = ann.rungs(t_n)
        assert np.allclose(out, ref, rtol=1e-12, atol=1e-12)
        assert got == pytest.approx(ann.lacing_term(t_n, size, ann.adj, ex), rel=1e-12)
        floored += int((ref < ann.clearance_units(size)).any())
        covered += int((ref > seam_gaps(prep.problem.seams, t_n, prep.problem.fields)[0] + 1e-12).any())
    # some moves did lay a rung over the sheet, or one shorter than the clearance: both were compared
    assert covered >= 3 and floored >= 3


def test_the_box_objective_has_no_lacing_term(box_prep):
    _mesh, _flat, _graph, prep = box_prep
    ann = Annealer(prep.problem, prep.trees[0], "bbox")
    assert ann.lacing_factor == 0 and ann.k_scal[kernel.S_LACING] == 0
    assert ann.lacing_term(ann.place(ann.initial()), prep.problem.size_lb) == 0.0


def test_lacing_objective_leaves_a_shorter_lacing_than_the_box_alone(pebble):
    mesh, flat, graph = pebble
    lays = {
        obj: layout(flat, graph, mesh, Params().replace(layout={**SHORT, "objective": obj}))
        for obj in ("bbox", "lacing")
    }
    assert lays["lacing"].objective == "lacing" and lays["bbox"].objective == "bbox"
    assert lays["lacing"].lacing_cost_mm < 0.95 * lays["bbox"].lacing_cost_mm
    for lay in lays.values():
        assert lay.overlap_area_mm2 == 0
        assert lay.min_clearance_mm >= lay.clearance_mm * (1 - 1e-6)
        assert 0 < lay.seam_gap_mean_mm <= lay.seam_gap_max_mm
    # the lacing costs some box, within the limit the default objective promises
    assert lays["lacing"].object_max_dim_mm >= 0.85 * lays["bbox"].object_max_dim_mm


def test_layout_lacing_cost_is_the_term_of_the_chosen_layout(pebble):
    mesh, flat, graph = pebble
    params = Params().replace(layout={**SHORT, "objective": "lacing"})
    prep = prepare(flat, graph, mesh, params)
    lay = layout(flat, graph, mesh, params)
    t = np.zeros((lay.n_patches, 3, 3))
    for i in range(lay.n_patches):
        t[i, :2] = lay.matrix(i) / lay.scale_mm_per_unit  # mesh units, up to the hoop frame's rigid motion
        t[i, 2, 2] = 1.0
    seams = prep.problem.seams
    gap, cover = seam_gaps(seams, t, prep.problem.fields)
    cost = float(np.sum(seams.weight * gap * (1 + SHEET_WEIGHT * cover)) / seams.weight.sum())
    assert lay.lacing_cost_mm == pytest.approx(cost * lay.scale_mm_per_unit, rel=1e-6)


def test_fan_trees_span_and_grow_around_corners():
    mesh, _labels, flat, graph = box((1.0, 1.0, 1.0), cells=2)
    prep = prepare(flat, graph, mesh, Params().replace(layout=SHORT))
    lengths = {b.index: float(b.length) for b in graph.boundaries}
    usable = list(range(len(prep.hinges)))

    def fans(bias: float, seed: int) -> int:
        kept = fan_tree(6, prep.hinges, lengths, usable, np.random.default_rng(seed), bias)
        assert len(kept) == 5 and len({p for _b, u, v in kept for p in (u, v)}) == 6
        # corners of the cube at which two kept boundaries end: three faces folded around them
        ends = [int(v) for b, _u, _v in kept for v in (prep.hinges[b].chain[0], prep.hinges[b].chain[-1])]
        return sum(ends.count(c) >= 2 for c in set(ends))

    a = fan_tree(6, prep.hinges, lengths, usable, np.random.default_rng(3))
    assert a == fan_tree(6, prep.hinges, lengths, usable, np.random.default_rng(3))  # seeded
    # with an overwhelming bias the second boundary always continues the first one's fan
    for seed in range(20):
        first, second = fan_tree(6, prep.hinges, lengths, usable, np.random.default_rng(seed), 1e9)[:2]
        corners = [{int(prep.hinges[b].chain[0]), int(prep.hinges[b].chain[-1])} for b in (first[0], second[0])]
        assert corners[0] & corners[1]
    # and more corners end up with all faces but one folded around them (V openings)
    assert np.mean([fans(1e9, s) for s in range(60)]) > np.mean([fans(0.0, s) for s in range(60)])


def test_a_seam_cannot_open_as_a_v_when_each_corner_has_a_pruned_boundary(box_prep):
    _mesh, _flat, _graph, prep = box_prep
    hinges = prep.hinges
    assert seams_without_v(hinges, ()) == frozenset()  # a box: every corner can be an apex
    kept = np.asarray([b for b, _u, _v in prep.trees[0].edges])
    seam = next(h for h in hinges if h.boundary not in kept)  # an open seam of the first tree
    c0, c1 = int(seam.chain[0]), int(seam.chain[-1])

    def other_at(corner: int, not_at: int) -> int:
        """A boundary ending at ``corner`` but not at ``not_at``, other than the seam."""
        return next(
            h.boundary for h in hinges
            if h.boundary != seam.boundary and corner in (h.chain[0], h.chain[-1]) and not_at not in (h.chain[0], h.chain[-1])
        )

    p0, p1 = other_at(c0, c1), other_at(c1, c0)
    assert seam.boundary not in seams_without_v(hinges, (p0,))  # its other corner is still free
    blocked = seams_without_v(hinges, (p0, p1))
    assert seam.boundary in blocked and p0 not in blocked and p1 not in blocked
    # the figures list the open ones among them with their share of the lacing cost
    ann = Annealer(prep.problem, prep.trees[0], "lacing")
    t = ann.place(ann.initial())
    everything = frozenset(h.boundary for h in hinges)
    assert lacing_figures(prep.problem.seams, t, prep.problem.fields, kept, everything).without_v_share == pytest.approx(1.0)
    figs = lacing_figures(prep.problem.seams, t, prep.problem.fields, kept, blocked)
    assert figs.without_v[:, 0].astype(int).tolist() == [seam.boundary]
    assert figs.without_v[0, 3] > 0 and 0.0 < figs.without_v_share < 1.0


def test_pruned_boundaries_are_charged_the_lacing_of_the_seams_they_block(box_prep):
    _mesh, _flat, _graph, prep = box_prep
    hinges = prep.hinges
    seam = hinges[0]
    c0, c1 = int(seam.chain[0]), int(seam.chain[-1])
    at_c0 = [h.boundary for h in hinges if h.boundary != seam.boundary and c0 in (h.chain[0], h.chain[-1])]
    at_c1 = [h.boundary for h in hinges if h.boundary != seam.boundary and c1 in (h.chain[0], h.chain[-1])]
    p0, other = at_c0  # a box corner: three boundaries
    p1 = at_c1[0]
    far = next(h.boundary for h in hinges if not {c0, c1} & {int(h.chain[0]), int(h.chain[-1])})
    lengths = {h.boundary: 1.0 + h.boundary for h in hinges}
    rows = np.asarray([[seam.boundary, seam.a, seam.b, 10.0]])
    one = 10.0 * lengths[seam.boundary]
    # both blockers carry the seam's lacing; a pruned boundary at neither corner carries nothing
    assert v_blockers(hinges, (p0, p1, far), rows, lengths) == sorted([(p0, one), (p1, one)])
    # a second seam blocked by p0 at the same corner adds to it, and p0 comes first
    rows2 = np.vstack([rows, [[other, hinges[other].a, hinges[other].b, 5.0]]])
    ranked = v_blockers(hinges, (p0, p1), rows2, lengths)
    assert ranked == [(p0, one + 5.0 * lengths[other]), (p1, one)]
    assert v_blockers(hinges, (), rows2, lengths) == []


def test_objective_is_chosen_by_name_and_checked():
    assert Params().layout.objective == "lacing"
    assert Params().replace(layout={"objective": "bbox"}).layout.objective == "bbox"
    with pytest.raises(ParamsError, match="layout.objective"):
        Params().replace(layout={"objective": "size"})
    with pytest.raises(ParamsError, match="lacing_weight"):
        Params().replace(layout={"lacing_weight": -1.0})


def test_set_option_selects_the_objective():
    from tui.cli import build_parser
    from tui.cli.pipeline_cmds import recipe_from_args

    args = build_parser().parse_args(["run", "m.obj", "--out", "o", "--set", "layout.objective=bbox",
                                      "--set", "layout.lacing_weight=2.5"])
    p = params_from_recipe(recipe_from_args(args))
    assert p.layout.objective == "bbox" and p.layout.lacing_weight == 2.5


def test_problem_without_seams_has_no_lacing_term(box_prep):
    _mesh, _flat, _graph, prep = box_prep
    empty = replace(prep.problem.seams, patches=prep.problem.seams.patches[:0], uv=prep.problem.seams.uv[:0],
                    weight=prep.problem.seams.weight[:0], boundary=prep.problem.seams.boundary[:0])
    ann = Annealer(replace(prep.problem, seams=empty), prep.trees[0], "lacing")
    assert ann.lacing_factor == 0.0
