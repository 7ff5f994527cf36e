"""The lacing check: every target against its figure, and what to blame where one is missed."""

from __future__ import annotations

import pytest

from embroform.errors import ParamsError
from embroform.export.lacing_check import check_lacing, missed_lines
from embroform.lacing.route import BETWEEN_AREAS
from embroform.lacing.strings import TAIL_CROSSING
from embroform.params import LacingTargets, Params
from tui.cli.pipeline_cmds import _summary

GOOD = {
    "tunnels": 50,
    "lacing_over_sheet_fraction": 0.02,
    "lacing_crossings": 5,
    "lacing_crossings_in_areas": 0,
    "string_per_tunnel_mm": 40.0,
    "lacing_penetrations_in_sheet": 0,
}


def by_figure(m, targets: LacingTargets | None = None):
    return {c["figure"]: c for c in check_lacing(m, targets or LacingTargets())}


def test_a_lacing_within_every_target_is_all_met_and_blames_nothing() -> None:
    checks = check_lacing(GOOD, LacingTargets())
    assert [c["figure"] for c in checks] == list(GOOD)[1:]
    assert all(c["met"] and c["blame"] == "" for c in checks)
    assert by_figure(GOOD)["lacing_crossings"]["limit"] == 5.0  # a tenth of the tunnels
    assert missed_lines(checks) == []


def test_crossings_over_the_limit_name_their_causes_most_first() -> None:
    listed = [{"x_mm": 0.0, "y_mm": 0.0, "reason": "fan"}] * 2 + [{"x_mm": 1.0, "y_mm": 1.0, "reason": "detour failed"}] * 4
    m = {**GOOD, "lacing_crossings": 6, "lacing_crossings_in_areas": 2, "lacing_crossing_list": listed}
    c = by_figure(m)
    assert not c["lacing_crossings"]["met"] and not c["lacing_crossings_in_areas"]["met"]
    assert c["lacing_crossings"]["blame"].startswith("causes: 4 detour failed; 2 fan")
    assert missed_lines(check_lacing(m, LacingTargets()))[0].startswith("lacing_crossings 6 > 5.0: causes: 4 detour failed")
    # the crossings inside areas leave out the causes that only cross between areas
    listed += [{"x_mm": 2.0, "y_mm": 2.0, "reason": BETWEEN_AREAS}] * 9 + [{"x_mm": 3.0, "y_mm": 3.0, "reason": TAIL_CROSSING}] * 8
    m = {**m, "lacing_crossings": 23, "lacing_crossing_list": listed}
    assert by_figure(m)["lacing_crossings"]["blame"].startswith(f"causes: 9 {BETWEEN_AREAS}; 8 {TAIL_CROSSING}; 4 detour failed")
    assert by_figure(m)["lacing_crossings_in_areas"]["blame"].startswith("causes: 4 detour failed; 2 fan (")


def test_a_long_string_per_tunnel_blames_the_seams_without_a_v() -> None:
    seams = [{"boundary": b, "patches": [b, b + 1], "gap_mean_mm": 100.0 - b} for b in range(5)]
    m = {**GOOD, "string_per_tunnel_mm": 113.9, "layout_seams_without_v": seams, "layout_lacing_share_without_v": 0.32}
    blame = by_figure(m)["string_per_tunnel_mm"]["blame"]
    assert "5 open seams no spanning tree can open as a V (patches 0-1, 1-2, 2-3 and 2 more)" in blame
    assert "32% of the layout's lacing cost" in blame
    far = [{"boundary": 3, "patches": [2, 7], "gap_mean_mm": 180.4}]
    m = {**GOOD, "string_per_tunnel_mm": 60.0, "layout_farthest_seams": far}
    assert by_figure(m)["string_per_tunnel_mm"]["blame"] == "the open seams farthest apart join patches 2-7 (180 mm apart)"
    # all three, the mean gap first: a rung is never shorter than the gap it crosses
    m = {**m, "layout_seam_gap_mean_mm": 104.02, "layout_seams_without_v": seams[:1], "layout_lacing_share_without_v": 0.13}
    assert by_figure(m)["string_per_tunnel_mm"]["blame"] == (
        "the open seams' two copies lie 104 mm apart on average (layout_seam_gap_mean_mm), and every rung crosses that gap; "
        "the open seams farthest apart join patches 2-7 (180 mm apart); "
        "1 open seams no spanning tree can open as a V (patches 0-1) carry 13% of the layout's lacing cost: "
        "the segmentation has no corner where they are"
    )
    # every seam glued or a V (one patch cut open, say): the V's themselves are wide
    m = {**GOOD, "string_per_tunnel_mm": 221.0, "layout_lacing_cost": 244.1}
    assert "V's two sides lie 244 mm apart on average" in by_figure(m)["string_per_tunnel_mm"]["blame"]


def test_a_long_string_per_tunnel_says_whether_any_route_could_reach_the_limit() -> None:
    m = {**GOOD, "string_per_tunnel_mm": 78.5, "string_per_tunnel_straight_mm": 55.2, "layout_seam_gap_mean_mm": 104.0}
    blame = by_figure(m)["string_per_tunnel_mm"]["blame"]
    assert blame.startswith("straight from tunnel to tunnel the string would be 55 mm a tunnel "
                            "(string_per_tunnel_straight_mm): no route reaches the limit on this layout; "
                            "the open seams' two copies lie 104 mm apart")
    m = {**m, "string_per_tunnel_straight_mm": 38.0}
    assert by_figure(m)["string_per_tunnel_mm"]["blame"].startswith(
        "straight from tunnel to tunnel the string would be 38 mm a tunnel (string_per_tunnel_straight_mm): "
        "the route's ways round skirts and crossings add the rest; ")


def test_string_on_the_sheet_and_penetrations_are_placed() -> None:
    m = {**GOOD, "lacing_over_sheet_fraction": 0.2, "lacing_over_sheet_by_area": {"0": 5.0, "3": 210.8},
         "transit_over_sheet_mm": 40.0, "transit_over_sheet_list": [{"x_mm": 26.1, "y_mm": -139.9, "over_sheet_mm": 40.0}],
         "lacing_penetrations_in_sheet": 1, "lacing_penetrations_in_sheet_list": [{"x_mm": 3.4, "y_mm": 7.6}]}
    c = by_figure(m)
    assert c["lacing_over_sheet_fraction"]["blame"] == "string on the sheet: area 3 211 mm, area 0 5 mm, transits 40 mm at (26, -140)"
    assert c["lacing_penetrations_in_sheet"]["blame"] == "at (3, 8)"


def test_the_limits_are_parameters_and_the_run_summary_names_what_is_missed(capsys, tmp_path) -> None:
    m = {**GOOD, "string_per_tunnel_mm": 60.0}
    assert not by_figure(m)["string_per_tunnel_mm"]["met"]
    loose = Params().replace(targets={"string_per_tunnel_max_mm": 80.0}).targets
    assert by_figure(m, loose)["string_per_tunnel_mm"]["met"]
    with pytest.raises(ParamsError):
        Params().replace(targets={"nosuch": 1})

    class Result:
        metrics = {**m, "timings_s": {"total": 1.0}, "lacing_targets": check_lacing(m, LacingTargets())}
        stages_done = ("export",)
        out_dir = tmp_path

    _summary(Result())
    assert "  lacing target missed: string_per_tunnel_mm 60.0 > 45.0" in capsys.readouterr().out
