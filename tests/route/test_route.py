"""The route: property tests on generated layouts, seam closure on the unfolded cube, stitch-plan hand-off."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from shapely.geometry import LineString, Point, Polygon

from embroform.errors import Cancelled
from embroform.lacing.areas import lacing_areas
from embroform.lacing.passes import PASS_TILTS_DEG
from embroform.lacing.points import KIND_CORNER, KIND_SPACING, merge_points
from embroform.lacing.route import (
    VERTEX_DETOUR,
    VERTEX_TUNNEL,
    Route,
    draw_route,
    route,
)
from embroform.params import CRITERIA, Params
from embroform.progress import CancelToken
from embroform.results import load_result, save_result
from tests.route.layouts import cube_case, cylinder_case

TP = Params().tunnel


def run(case, params: Params | None = None, seed: int = 0):
    params = params or Params()
    ms = merge_points(case.layout, case.graph, case.mesh, params)
    la = lacing_areas(ms, case.layout, params, seed=seed)
    return ms, la, route(la, ms, case.layout, params)


def footprints(rt: Route, grow: float = 0.0) -> list[Polygon]:
    """Tunnel boxes built independently of the route module and the tunnel geometry."""
    h = TP.length_mm / 2 + grow
    out = []
    for p, a, n in zip(rt.tunnel_xy, rt.tunnel_along, rt.tunnel_across, strict=True):
        lo, hi = -TP.d_in_mm - grow, TP.d_out_mm + grow
        out.append(Polygon([p - h * a + lo * n, p + h * a + lo * n, p + h * a + hi * n, p - h * a + hi * n]))
    return out


def check_invariants(case, ms, la, rt: Route) -> None:
    xy, mask = rt.lacing_xy, rt.lacing_stitch
    # one connected polyline with two free ends that are stitch points
    assert xy.ndim == 2 and xy.shape[1] == 2 and len(xy) >= 2 and np.all(np.isfinite(xy))
    assert mask[0] and mask[-1]
    # every merge point has a tunnel, passed exactly once, in one direction
    assert rt.n_tunnels == ms.n_points
    assert sorted(rt.lacing_tunnel[rt.lacing_tunnel >= 0].tolist()) == list(range(rt.n_tunnels))
    assert sorted(rt.tunnel_order.tolist()) == list(range(rt.n_tunnels))
    assert np.all(np.abs(rt.tunnel_sign) == 1)
    assert rt.merge_sets_unlaced == 0
    # tunnels never overlap each other
    boxes = footprints(rt)
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert boxes[i].intersection(boxes[j]).area < 1e-9, f"tunnels {i} and {j} overlap"
    # no lacing stitch point inside any skirt box
    skirts = footprints(rt, TP.skirt_margin_mm)
    for q in xy[mask]:
        pt = Point(*q)
        assert not any(b.buffer(-1e-7).contains(pt) for b in skirts)
    assert rt.skirt_violations == 0
    # the string passes under each tunnel and the float crosses no other tunnel's footprint
    centres = np.flatnonzero(rt.lacing_tunnel >= 0)
    for k in range(len(xy) - 1):
        seg = LineString([xy[k], xy[k + 1]])
        near = {int(rt.lacing_tunnel[c]) for c in centres if abs(c - k) <= 1 or abs(c - (k + 1)) <= 1}
        for j, b in enumerate(boxes):
            if j in near:
                continue
            assert seg.intersection(b.buffer(-1e-6)).length < 1e-9, f"segment {k} crosses tunnel {j}"
    # entry-direction rule: on each boundary every tunnel is run in one direction of the 3D chain
    for b in np.unique(ms.point_boundary[ms.point_boundary >= 0]):
        sel = ms.point_boundary == b
        assert len(set((rt.tunnel_sign[sel] * ms.point_chain_dir[sel]).tolist())) == 1, f"boundary {b}"
    assert rt.direction_violations == 0
    # detouring never moves a point onto the patch
    patch = Polygon(case.layout.contour_mm)
    for q in xy[rt.lacing_kind == VERTEX_DETOUR]:
        assert not patch.contains(Point(*q))
    # the lacing passes each tunnel along the boundary, through its hollow part
    for c in centres:
        t = int(rt.lacing_tunnel[c])
        run_dir = xy[c + 1] - xy[c - 1]
        # straight through, tilted at most the documented 20 degrees where an end dodges a skirt box
        assert abs(run_dir @ rt.tunnel_across[t]) <= np.linalg.norm(run_dir) * np.sin(np.radians(max(PASS_TILTS_DEG))) + 1e-9
        off = xy[c] - xy[c - 1]
        assert abs(off[0] * run_dir[1] - off[1] * run_dir[0]) < 1e-6 * np.linalg.norm(run_dir) ** 2
        assert boxes[t].contains(Point(*xy[c]))
    assert rt.seams_laced_fraction == pytest.approx(1.0)
    assert len(rt.crossing_reason) == rt.lacing_crossings


def test_unfolded_cube_closes_every_seam() -> None:
    case = cube_case()
    ms, la, rt = run(case)
    # 12 cube edges: 5 glued in the cross, 7 open ones appear twice on the contour and are laced
    assert len(case.graph.boundaries) == 12 and len(case.layout.kept) == 5
    open_b = {int(b) for b in ms.point_boundary[ms.point_boundary >= 0]}
    assert len(open_b) == 7
    for b in open_b:
        assert len(set(ms.point_patch[ms.point_boundary == b].tolist())) == 2  # both copies laced
    assert rt.seams_laced_fraction == pytest.approx(1.0)
    assert rt.merge_sets_unlaced == 0
    check_invariants(case, ms, la, rt)


@settings(max_examples=2, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.sampled_from([16, 20, 24]),
    top=st.integers(1, 6),
    bottom=st.integers(1, 6),
    height=st.floats(1.0, 2.0),
    scale=st.floats(30.0, 50.0),
    criteria=st.sampled_from(sorted(CRITERIA)),
    seed=st.integers(0, 3),
)
# a detour routed around a tunnel once took the skirt box's inner corner, on the patch
@example(n=20, top=3, bottom=2, height=1.0, scale=30.0, criteria="top10-20mm", seed=0)
def test_route_invariants_on_generated_cylinders(n, top, bottom, height, scale, criteria, seed) -> None:
    case = cylinder_case(n=n, touch=(top, bottom), scale_mm=scale, height=height)
    ms, la, rt = run(case, Params().replace(points=CRITERIA[criteria]), seed)
    check_invariants(case, ms, la, rt)


def test_lacing_crossings_are_reported_with_place_and_reason() -> None:
    case = cylinder_case()
    _, _, rt = run(case)
    assert rt.crossing_xy.shape == (rt.lacing_crossings, 2)
    assert all(isinstance(r, str) and r for r in rt.crossing_reason)


def test_route_feeds_the_stitch_plan(tmp_path) -> None:
    from embroform.stitches import TunnelSpec, plan_from_route

    case = cylinder_case()
    _, _, rt = run(case)
    specs = rt.tunnel_specs()
    assert len(specs) == rt.n_tunnels and all(isinstance(s, TunnelSpec) for s in specs)
    plan = plan_from_route(rt, Params())
    assert len(plan.tie_in_points()) >= rt.n_tunnels
    save_result(rt, tmp_path, "route")
    back = load_result(Route, tmp_path, "route")
    assert np.array_equal(back.lacing_xy, rt.lacing_xy) and back.crossing_reason == rt.crossing_reason
    svg = draw_route(rt, case.layout, TP.geometry).to_svg()
    assert "#8e44ad" in svg and "#d62728" in svg


def test_pull_distance_is_route_minus_closed_length() -> None:
    case = cube_case()
    ms, _, rt = run(case)
    c = np.flatnonzero(rt.lacing_tunnel >= 0)
    inner = rt.lacing_xy[c[0] : c[-1] + 1]
    l2d = np.linalg.norm(np.diff(inner, axis=0), axis=1).sum()
    x3 = ms.point_xyz[rt.lacing_tunnel[c]] * case.layout.scale_mm_per_unit
    l3d = np.linalg.norm(np.diff(x3, axis=0), axis=1).sum()
    assert rt.pull_distance_mm == pytest.approx(l2d - l3d)
    assert 0 < rt.pull_distance_mm < rt.lacing_length_mm
    assert np.all(rt.lacing_kind[c] == VERTEX_TUNNEL)


def test_cancel() -> None:
    case = cylinder_case()
    ms = merge_points(case.layout, case.graph, case.mesh, Params())
    la = lacing_areas(ms, case.layout, Params())
    tok = CancelToken()
    tok.cancel()
    with pytest.raises(Cancelled):
        route(la, ms, case.layout, Params(), cancel=tok)


def _corner_ladder(corner_kind: int):
    """A C-shaped sheet open to the right; tunnels A and C on the lower arm, B between them on the upper arm.

    The lacing runs A, B, C leftward along the lower arm, but through B
    rightward: the rung from A's exit to B's entry and the one from B's exit
    to C's entry cross in the middle of the opening.
    """
    from types import SimpleNamespace

    from embroform.lacing.opening import OpeningPaths
    from embroform.lacing.route import pass_segments

    patch = Polygon([(0, -20), (60, -20), (60, 0), (10, 0), (10, 30), (60, 30), (60, 50), (0, 50)])
    passes = [
        (np.array([33.5, 1.0]), np.array([30.0, 1.0]), np.array([26.5, 1.0])),
        (np.array([22.5, 29.0]), np.array([26.0, 29.0]), np.array([29.5, 29.0])),
        (np.array([25.5, 1.0]), np.array([22.0, 1.0]), np.array([18.5, 1.0])),
    ]
    visits = [(0, -1, 0), (1, 1, 0), (2, -1, 0)]
    ends = [(passes[0][2], passes[1][0]), (passes[1][2], passes[2][0])]
    ms = SimpleNamespace(set_kind=np.array([KIND_SPACING, corner_kind, KIND_SPACING]), point_set=np.arange(3))
    field = Polygon([(-60, -60), (120, -60), (120, 110), (-60, 110)])
    opening = OpeningPaths(patch, 0.6, [], np.zeros((0, 4, 2)), lambda q: False, field, [np.array(p) for p in passes])
    return ends, [[], []], passes, visits, pass_segments(passes), ms, (opening,), patch


def test_a_corner_tunnel_whose_rungs_cross_is_run_the_other_way() -> None:
    from embroform.geometry2d import polyline_crossings
    from embroform.lacing.route import _turn_twisted_corners
    from embroform.progress import NEVER

    ends, pieces, passes, visits, fixed, ms, openings, patch = _corner_ladder(KIND_CORNER)
    before = np.array([*passes[0], *passes[1], *passes[2]])
    assert len(polyline_crossings(before)) == 1
    assert _turn_twisted_corners(ends, pieces, passes, visits, [0, 0], fixed, ms, openings, {}, patch, NEVER) == [1]
    # the rungs now run to the swapped ends of B's pass and the lacing crosses nowhere
    assert np.allclose(ends[0][1], passes[1][2]) and np.allclose(ends[1][0], passes[1][0])
    turned = passes[1][::-1]
    after = np.array([*passes[0], *pieces[0], *turned, *pieces[1], *passes[2]])
    assert polyline_crossings(after) == []


def test_a_tunnel_on_a_seam_keeps_its_direction_though_its_rungs_cross() -> None:
    """Only a corner tunnel may turn: on a seam every tunnel runs the seam chain's one way."""
    from embroform.lacing.route import _turn_twisted_corners
    from embroform.progress import NEVER

    ends, pieces, passes, visits, fixed, ms, openings, patch = _corner_ladder(KIND_SPACING)
    kept = list(ends)
    assert _turn_twisted_corners(ends, pieces, passes, visits, [0, 0], fixed, ms, openings, {}, patch, NEVER) == []
    assert ends == kept and pieces == [[], []]
