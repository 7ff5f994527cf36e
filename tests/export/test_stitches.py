"""The stitch plan: block order, sparse lacing, tunnel geometry, travel, time estimate."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from embroform.params import Params
from embroform.results import load_result, save_result
from embroform.stitches import (
    LACING_COLOUR,
    TUNNEL_COLOUR,
    StitchKind,
    StitchPlan,
    StitchPlanError,
    TunnelSpec,
    build_stitch_plan,
    estimate_minutes,
    in_skirt_boxes,
    lacing_stitch_points,
    plan_from_route,
    tunnel_local_points,
    tunnels_from_arrays,
)

from .designs import circle_tunnels, long_float_plan, small_plan, zigzag_lacing

P = Params()


def test_two_blocks_lacing_first_then_tunnels_with_one_colour_stop():
    plan, _ = small_plan()
    k = plan.kinds
    assert (k == StitchKind.COLOR_CHANGE).sum() == 1
    cc = plan.colour_change_index
    assert plan.block_starts.tolist() == [0, cc + 1]
    assert plan.colours == (LACING_COLOUR, TUNNEL_COLOUR)
    assert plan.colour_names == ("lacing", "tunnels")
    # No trim anywhere in the lacing block, only stitches after the first jump.
    assert set(k[:cc].tolist()) == {StitchKind.JUMP, StitchKind.STITCH}
    assert (k[1:cc] == StitchKind.STITCH).all()
    # Every tunnel stitch comes after the colour change.
    assert (plan.tunnel_ranges[:, 0] > cc).all()
    assert k[-1] == StitchKind.END
    text = plan.colour_stop_instruction.lower()
    assert "top thread" in text and "bobbin" in text and "water-soluble" in text


def test_lacing_penetrates_only_at_stitch_points_on_straight_runs():
    xy = np.array([[0.0, 0.0], [10.0, 0.0], [30.0, 0.0], [60.0, 0.0], [60.0, 40.0]])
    mask = np.array([True, False, False, True, True])  # collinear shape vertices: no extra stitch
    pts = lacing_stitch_points(xy, mask, 6.0)
    assert np.allclose(pts, [[0, 0], [60, 0], [60, 40]])


def test_long_float_is_one_stitch_record():
    plan, _ = long_float_plan(60.0)
    lace = plan.block_penetrations(0)
    steps = np.hypot(*np.diff(lace, axis=0).T)
    assert steps.max() == pytest.approx(60.0, abs=0.01)
    assert plan.figures["longest_float_mm"] == pytest.approx(60.0, abs=0.01)


def test_curved_run_gets_just_enough_holding_stitches():
    xy, mask = zigzag_lacing(arc_deg=40.0)
    spacing = P.stitch.curve_stitch_spacing_mm
    pts = lacing_stitch_points(xy, mask, spacing)
    n_zig = int(mask.sum()) - 1
    arc_pts = pts[n_zig - 1 :]  # from the arc's first stitch point to its last
    r = np.hypot(*arc_pts.T)
    assert np.allclose(r, r[0], atol=0.05)  # on the curve
    gaps = np.hypot(*np.diff(arc_pts, axis=0).T)
    assert gaps.max() <= spacing + 1e-9
    arc_len = np.radians(40.0) * r[0]
    assert len(gaps) == int(np.ceil(arc_len / spacing))  # not more than needed


def test_corner_in_a_run_is_held():
    xy = np.array([[0.0, 0.0], [20.0, 0.0], [20.0, 20.0]])
    pts = lacing_stitch_points(xy, np.array([True, False, True]), 6.0)
    assert any(np.allclose(p, [20.0, 0.0]) for p in pts)


def test_tunnel_geometry_matches_the_paper():
    tp = P.tunnel
    local = tunnel_local_points(tp)
    s, c = local.T
    assert len(local) == 15
    assert s.min() == pytest.approx(-tp.length_mm / 2) and s.max() == pytest.approx(
        tp.length_mm / 2
    )
    assert c.min() == pytest.approx(-tp.d_in_mm) and c.max() == pytest.approx(tp.d_out_mm)
    # Tie-in and tie-off: 0.8 mm stitches on the inner line.
    for seg in (local[:3], local[-3:]):
        assert np.allclose(seg[:, 1], -tp.d_in_mm)
        assert np.allclose(np.abs(np.diff(seg[:, 0])), tp.stitch_gap_mm)
    # Each line across the string has a penetration every 0.8 mm over 3.2 mm.
    for line in (-tp.d_in_mm, tp.d_out_mm):
        stations = np.unique(np.round(s[np.isclose(c, line)], 6))
        assert np.allclose(np.diff(stations), tp.stitch_gap_mm)
        assert len(stations) == 5
    # The zig-zag legs cross the boundary (c = 0) twice four times, plus the two closing legs.
    crossings = np.sum(np.sign(c[1:]) != np.sign(c[:-1]))
    assert crossings == 10


def test_plain_tunnel_uses_the_width():
    local = tunnel_local_points(P.tunnel, edge=False)
    assert np.ptp(local[:, 1]) == pytest.approx(P.tunnel.width_mm)


def test_tunnels_in_hoop_frame_and_tie_ins_inside():
    plan, _ = small_plan()
    ties = plan.tie_in_points()
    assert ties.shape == (6, 3, 2)
    r = np.hypot(*ties.reshape(-1, 2).T)
    # The tie-ins lie d_in inside the 30 mm circle (the 1.6 mm offset along adds < 0.05 mm).
    assert np.all(r < 30.0 - P.tunnel.d_in_mm + 0.05) and np.all(r > 30.0 - P.tunnel.d_in_mm - 0.01)
    assert sorted(plan.tunnel_merge_sets.tolist()) == [0, 0, 1, 1, 2, 2]


def test_travel_is_jumps_with_trims_only_over_the_gap():
    for gap in (5.0, 100.0):
        params = P.replace(stitch={"trim_gap_mm": gap})
        plan, _ = small_plan(params)
        cc = plan.colour_change_index
        k = plan.kinds
        trims_between = int((k[cc:-2] == StitchKind.TRIM).sum())
        # 6 tunnels 30 mm apart on the circle: 5 travels, all longer than 5 mm, none over 100 mm.
        assert trims_between == (5 if gap == 5.0 else 0)
        for a, b in plan.tunnel_ranges:
            assert k[a - 1] == StitchKind.JUMP and np.allclose(plan.xy[a - 1], plan.xy[a])
            assert (k[a:b] == StitchKind.STITCH).all()


def test_time_estimate_formula_and_speed():
    sp = P.stitch
    t = estimate_minutes(400, 100, 10, 1, sp)
    expected = (
        400 * 60 / sp.machine_speed_spm + 100 * sp.jump_s + 10 * sp.trim_s + sp.colour_change_s
    ) / 60
    assert t == pytest.approx(expected)
    slow = P.replace(stitch={"machine_speed_spm": sp.machine_speed_spm / 2})
    assert (
        small_plan(slow)[0].figures["embroidery_minutes"]
        > small_plan()[0].figures["embroidery_minutes"]
    )


def test_figures_count_the_records():
    plan, _ = long_float_plan(60.0)
    f = plan.figures
    assert f["stitches"] == int((plan.kinds == StitchKind.STITCH).sum())
    assert f["lacing_stitches"] + f["tunnel_stitches"] == f["stitches"]
    assert f["tunnels"] == 6 and f["colour_changes"] == 1
    assert f["jumps"] > 0  # floats over 12.7 mm need jump records in EXP


@pytest.mark.parametrize(
    "xy, mask, tunnels",
    [
        (np.zeros((1, 2)), np.ones(1, bool), circle_tunnels()),
        (np.array([[0.0, 0], [5, 0], [9, 9]]), np.array([True, True, False]), circle_tunnels()),
        (np.array([[0.0, 0], [5, 0]]), np.ones(2, bool), []),
    ],
)
def test_malformed_inputs_raise(xy, mask, tunnels):
    with pytest.raises(StitchPlanError) as e:
        build_stitch_plan(xy, mask, tunnels, P)
    assert e.value.message


def test_tunnel_spec_validates_vectors():
    with pytest.raises(StitchPlanError):
        TunnelSpec([0, 0], [2, 0], [0, 1], 0)
    with pytest.raises(StitchPlanError):
        TunnelSpec([0, 0], [1, 0], [1, 0], 0)


def test_plan_saves_and_loads(tmp_path):
    plan, _ = small_plan()
    save_result(plan, tmp_path, "stitches")
    back = load_result(StitchPlan, tmp_path, "stitches")
    assert np.array_equal(back.xy, plan.xy) and np.array_equal(back.kinds, plan.kinds)
    assert back.figures == plan.figures and back.colours == plan.colours


def test_no_holding_stitch_inside_a_tunnel_skirt_box():
    # The route passes a tunnel as entry stitch, tunnel centre (no stitch), exit stitch,
    # bent at the centre: the bend is not held there (the tunnel holds the string).
    t = TunnelSpec([0.0, 0.0], [0.0, 1.0], [1.0, 0.0], 0)
    xy = np.array([[-6.0, 1.0], [0.0, 0.0], [6.0, 1.0]])
    mask = np.array([True, False, True])
    free = lacing_stitch_points(xy, mask, 6.0)
    assert len(free) > 2  # without the tunnel the bend would be held
    held = lacing_stitch_points(xy, mask, 6.0, keep_out=[t], tunnel_params=P.tunnel)
    assert np.allclose(held, xy[[0, 2]])
    assert not in_skirt_boxes(held, [t], P.tunnel).any()
    assert in_skirt_boxes(
        np.array([[0.0, 0.0], [0.0, -3.4], [0.0, -3.6]]), [t], P.tunnel
    ).tolist() == [True, True, False]


def test_plan_from_route_arrays():
    tunnels = circle_tunnels()
    xy, mask = zigzag_lacing()
    along = np.array([t.along for t in tunnels]) * 3.0 + 0.01 * np.array(
        [t.across for t in tunnels]
    )
    route = SimpleNamespace(
        lacing_xy=xy,
        lacing_stitch=mask,
        tunnel_xy=np.array([t.position for t in tunnels]),
        tunnel_across=np.array([t.across for t in tunnels]),
        tunnel_along=along,  # not unit, slightly skewed: made orthonormal
        tunnel_set=np.array([t.merge_set for t in tunnels]),
    )
    plan = plan_from_route(route, P)
    direct = build_stitch_plan(xy, mask, tunnels, P)
    assert np.allclose(plan.xy, direct.xy, atol=1e-9)
    assert plan.figures["lacing_stitches_in_skirts"] == 0
    with pytest.raises(StitchPlanError):
        tunnels_from_arrays(np.zeros((1, 2)), [[1.0, 0.0]], [[1.0, 0.0]], [0])
