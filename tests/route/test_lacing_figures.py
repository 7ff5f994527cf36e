"""The lacing figures read from the machine files, and the route's invariants measured by them.

Unit tests pin each figure of ../shared/docs/lacing.md on hand-made strings;
the pipeline tests run the built-in shapes and fandisk (short layout
schedule), read ``design.exp`` and ``cut.gcode`` back, and check that the
figures in ``metrics.json`` are those of the files, that they agree with the
stitch plan and the layout's contour, and the invariants the route keeps:
no lacing penetration through the sheet, every entry and exit stitch beside
a tunnel in the opening, every area's string off the sheet.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from embroform.export import centre_design
from embroform.export.embroidery import encode_verified
from embroform.export.errors import DecodeError
from embroform.export.lacing_figures import (
    INSIDE_MM,
    cut_from_gcode,
    float_areas,
    lacing_figures,
    lacing_from_exp,
)
from embroform.export.laser import contour_rings, cut_program
from embroform.lacing.route import OPENING_MARGIN_MM, TRANSIT, VERTEX_PASS_END, Route
from embroform.layout import Layout
from embroform.params import Params
from embroform.results import load_result
from embroform.stitches import StitchPlan
from tests.conftest import run_short
from tests.export.designs import circle_contour, small_plan

SQUARE = box(0.0, 0.0, 10.0, 10.0)


def test_string_on_the_sheet_is_its_share_inside_the_cut() -> None:
    # 5 mm outside, 10 mm across the square, 5 mm outside, then 20 mm outside along the top
    pen = np.array([[-5.0, 5.0], [15.0, 5.0], [15.0, 25.0]])
    f = lacing_figures(pen, SQUARE, n_tunnels=2)
    assert f["lacing_string_mm"] == pytest.approx(40.0)
    assert f["lacing_over_sheet_fraction"] == pytest.approx(10.0 / 40.0)
    assert f["string_per_tunnel_mm"] == pytest.approx(20.0)
    # without area labels every float is a transit
    assert f["transit_over_sheet_mm"] == pytest.approx(10.0)
    assert f["transit_over_sheet_list"] == [{"x_mm": 5.0, "y_mm": 5.0, "over_sheet_mm": 10.0}]


def test_string_on_the_sheet_is_split_by_area() -> None:
    pen = np.array([[-5.0, 5.0], [15.0, 5.0], [15.0, 8.0], [-5.0, 8.0]])
    f = lacing_figures(pen, SQUARE, 3, float_area=np.array([0, 0, TRANSIT]))
    assert f["lacing_over_sheet_by_area"] == {"0": 10.0}
    assert f["transit_over_sheet_mm"] == pytest.approx(10.0)


def test_crossings_are_proper_and_split_by_area() -> None:
    # a bow tie: float 0 crosses float 2; float 1 meets both only at shared ends
    pen = np.array([[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]])
    same = lacing_figures(pen, SQUARE, 2, float_area=np.array([3, 3, 3]))
    assert (same["lacing_crossings"], same["lacing_crossings_in_areas"], same["lacing_crossings_transit"]) == (1, 1, 0)
    other = lacing_figures(pen, SQUARE, 2, float_area=np.array([3, 3, 4]))
    assert (other["lacing_crossings_in_areas"], other["lacing_crossings_transit"]) == (0, 1)
    # touching at a shared penetration is no crossing
    vee = np.array([[0.0, 0.0], [5.0, 5.0], [10.0, 0.0], [5.0, 5.0]])
    assert lacing_figures(vee, SQUARE, 2)["lacing_crossings"] == 0


def test_a_penetration_counts_in_the_sheet_only_past_half_a_millimetre() -> None:
    pen = np.array([[INSIDE_MM - 0.1, 5.0], [INSIDE_MM + 0.1, 5.0], [-1.0, 5.0], [5.0, 5.0]])
    assert lacing_figures(pen, SQUARE, 1)["lacing_penetrations_in_sheet"] == 2


def test_float_areas_follow_the_route_stitch_points() -> None:
    stitch = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    runs = np.array([1, TRANSIT, TRANSIT])
    # the plan holds the first run with one extra stitch, and the grid moves points by < 0.1 mm
    pen = np.array([[0.05, 0.0], [5.0, 1.0], [9.95, 0.05], [20.0, 0.0]])
    assert float_areas(pen, stitch, runs).tolist() == [1, 1, TRANSIT]


def test_the_cut_reader_reads_back_what_the_laser_program_cuts() -> None:
    outline = np.asarray(circle_contour(30.0, 90))
    hole = np.asarray(circle_contour(8.0, 40, centre=(5.0, 0.0)))[::-1]
    shape = Polygon(outline, [hole])
    material = Params().material_preset
    twice = dataclasses.replace(material, cut=dataclasses.replace(material.cut, passes=2))
    back = cut_from_gcode(cut_program(shape, twice))
    assert len(back.interiors) == 1
    assert shapely.hausdorff_distance(back, shape) < 1e-3
    assert back.symmetric_difference(shape).area < 1e-3 * shape.length  # G-code keeps 0.001 mm
    with pytest.raises(DecodeError):
        cut_from_gcode("G21 G90\nG0 X1 Y1\nM5\n")


def test_the_lacing_is_read_from_the_exp_file_up_to_the_colour_change() -> None:
    plan, contour = small_plan()
    plan, _, _ = centre_design(plan, contour_rings(contour))
    data, _ = encode_verified(plan, "exp", Params().hoop)
    got = lacing_from_exp(data)
    assert np.allclose(got, plan.block_penetrations(0), atol=0.051)
    with pytest.raises(DecodeError):
        lacing_from_exp(data.replace(b"\x80\x01", b"\x80\x02"))


# ------------------------------------------------------------------ whole runs

MESHES = ["example:pebble", "example:egg", "example:cone", "fandisk.obj"]

FIGURES = (
    "lacing_string_mm",
    "lacing_over_sheet_fraction",
    "lacing_crossings",
    "lacing_crossings_in_areas",
    "lacing_crossings_transit",
    "transit_over_sheet_mm",
    "string_per_tunnel_mm",
    "lacing_penetrations_in_sheet",
)

SLIT_END_TUNNELS = {"fandisk.obj": 3}
"""Tunnels at the closed end of a slit (two copies of a seam side by side, no opening beside
them) whose entry or exit stitch has no room off the sheet; the layout leaves them, the route
counts them."""


@pytest.fixture(scope="module", params=MESHES)
def run(request, tmp_path_factory):
    out = run_short(request.param, tmp_path_factory)
    return request.param, out, json.loads((out / "metrics.json").read_text())


@pytest.mark.timeout(600)
def test_metrics_are_the_figures_of_the_files_and_agree_with_the_plan(run) -> None:
    name, out, m = run
    shift = np.array(m["recentre_mm"])
    # the cut contour of cut.gcode is the layout's contour, moved with the design
    layout = load_result(Layout, out, "layout")
    cut = cut_from_gcode((out / "cut.gcode").read_text("ascii"))
    assert shapely.hausdorff_distance(cut, Polygon(np.asarray(layout.contour_mm) + shift)) < 0.01
    # the lacing of design.exp is the stitch plan's lacing, on the file's 0.1 mm grid
    plan = load_result(StitchPlan, out, "stitches").translated(shift)
    pen = lacing_from_exp((out / "design.exp").read_bytes())
    assert pen.shape == plan.block_penetrations(0).shape
    assert np.abs(pen - plan.block_penetrations(0)).max() <= 0.051
    # figures from the plan (on the files' grid: strands that share bends are collinear, and the
    # grid decides whether they cross) and the layout's contour are those in metrics.json
    rt = load_result(Route, out, "route")
    planned = np.round(plan.block_penetrations(0) * 10.0) / 10.0
    areas = float_areas(planned, rt.lacing_xy[rt.lacing_stitch] + shift, rt.lacing_area[rt.lacing_stitch])
    again = lacing_figures(planned, Polygon(np.asarray(layout.contour_mm) + shift), rt.n_tunnels, areas)
    for key in FIGURES:
        assert again[key] == pytest.approx(m[key], rel=2e-3, abs=0.05), key
    assert m["lacing_crossings_in_areas"] + m["lacing_crossings_transit"] == m["lacing_crossings"]
    # one string by default: no trim in the lacing, and its pull read from the files is the route's
    assert m["strings"] == m["strings_in_file"] == 1 and m["string_list"][0]["tails"] == []
    assert m["string_figures"][0]["pull_distance_mm"] == pytest.approx(m["pull_distance_mm"], abs=10.0)


@pytest.mark.timeout(600)
def test_the_order_kept_is_the_one_tried_whose_route_crosses_itself_least(run) -> None:
    _, out, m = run
    tried = m["areas_orders_tried"]
    assert [t["crossing_cost_mm"] for t in tried][:1] == [0.0]  # the paper's order is always tried
    assert len(tried) <= 2
    best = min(tried, key=lambda t: (t["crossings"], t["crossings_in_areas"], t["lacing_length_mm"]))
    rt = load_result(Route, out, "route")
    assert rt.lacing_crossings == best["crossings"]
    assert rt.lacing_length_mm == pytest.approx(best["lacing_length_mm"], abs=1e-3)


@pytest.mark.timeout(600)
def test_no_lacing_stitch_goes_through_the_sheet(run) -> None:
    name, out, m = run
    assert m["lacing_penetrations_in_sheet"] <= SLIT_END_TUNNELS.get(name, 0)
    # every entry and exit stitch beside a tunnel lies in the opening, curved and concave stretches too
    rt = load_result(Route, out, "route")
    layout = load_result(Layout, out, "layout")
    sheet = shapely.make_valid(Polygon(layout.contour_mm))
    ends = rt.lacing_xy[rt.lacing_kind == VERTEX_PASS_END]
    depth = shapely.distance(sheet.boundary, shapely.points(ends))
    depth = np.where(shapely.contains_xy(sheet, ends[:, 0], ends[:, 1]), -depth, depth)
    assert int((depth < OPENING_MARGIN_MM - 1e-6).sum()) <= 2 * SLIT_END_TUNNELS.get(name, 0)
    assert m["skirt_violations"] == 0 and m["extra_tunnel_passes"] == 0 and m["tunnel_overlaps"] == 0
    assert m["seams_laced_fraction"] == pytest.approx(1.0)
    assert m["colour_changes"] == 1 and m["trims"] >= 1


@pytest.mark.timeout(600)
def test_no_bend_of_the_route_is_repeated(run) -> None:
    # floats that share a bend (a bundle round one corner) bend there once each, not once per sharer
    rt = load_result(Route, run[1], "route")
    steps = np.linalg.norm(np.diff(rt.lacing_xy, axis=0), axis=1)
    assert steps.min() > 1e-9


@pytest.mark.timeout(600)
def test_the_string_stays_off_the_sheet(run) -> None:
    name, out, m = run
    # the route's own length figure is the string's length in the file (the export adds no float)
    assert m["lacing_string_mm"] == pytest.approx(m["lacing_length_mm"], rel=0.01)
    assert m["lacing_over_sheet_fraction"] <= Params().targets.over_sheet_fraction_max == 0.10


@pytest.mark.timeout(600)
def test_no_crossing_and_no_string_on_the_sheet_inside_an_area(run) -> None:
    _, _, m = run
    assert m["lacing_crossings_in_areas"] == 0
    assert m["lacing_over_sheet_by_area"] == {}


@pytest.mark.timeout(600)
def test_the_lacing_crosses_itself_at_most_a_tenth_as_often_as_it_has_tunnels(run) -> None:
    _, _, m = run
    limit = Params().targets.crossings_per_tunnel_max * m["tunnels"]
    assert m["lacing_crossings"] <= limit
