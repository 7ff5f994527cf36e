"""Several pull-up strings (``--strings one|areas|N``): the split, the tails, the files and the figures.

Unit tests pin the grouping of areas into strings and the encoding of
several strings in the embroidery file (read back by the project's decoder);
the pipeline tests run the pebble (short layout schedule) with
``--strings areas`` and ``--strings 3`` and check, from ``design.exp`` and
``cut.gcode``, the number of strings, that every tail lies off the sheet (but
for a hop out of a walled-in end) and is long enough to grip, and each string's pull distance.
"""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest
import shapely

from embroform.errors import ParamsError
from embroform.export import centre_design
from embroform.export.decode import decode_exp
from embroform.export.embroidery import FORMATS, _encode, encode_verified, to_pattern, verify
from embroform.export.errors import VerificationError
from embroform.export.lacing_figures import lacing_figures, strings_from_exp
from embroform.export.laser import contour_rings
from embroform.fabrication import TAIL_MM, StepContext, step, string_lines
from embroform.lacing.opening import SIMPLIFY_MM, OpeningPaths
from embroform.lacing.passes import OPENING_MARGIN_MM
from embroform.lacing.route import VERTEX_TAIL, Route, string_parts
from embroform.lacing.strings import (
    EDGE_TOUCH_MM,
    TAIL_SHEET_MARGIN_MM,
    Strings,
    StringsError,
    _area_groups,
    _balanced_groups,
    _Room,
)
from embroform.layout import Layout
from embroform.params import Params, StringsParams, params_from_recipe, strings_mode
from embroform.progress import NEVER
from embroform.results import load_result
from embroform.stitches import StitchKind, build_stitch_plan
from tests.export.designs import circle_contour, circle_tunnels, zigzag_lacing

# ------------------------------------------------------------------ the option


@pytest.mark.parametrize("value, mode", [("one", "one"), ("AREAS", "areas"), ("3", 3), (1, 1), ("12", 12)])
def test_strings_option_takes_one_areas_or_a_number(value, mode) -> None:
    assert strings_mode(value) == mode
    assert params_from_recipe({"strings": value}).strings.mode == mode


@pytest.mark.parametrize("value", ["0", 0, "-2", "x", "1.5", "", True, None])
def test_a_bad_strings_value_is_refused_with_what_to_use(value) -> None:
    with pytest.raises(ParamsError) as err:
        Params(strings=StringsParams(mode=value))
    assert "--strings must be one, areas or a whole number" in err.value.message
    assert "--strings areas" in err.value.hint


def test_one_string_is_the_default() -> None:
    assert Params().strings.mode == "one"
    assert params_from_recipe({}).strings.mode == "one"


@pytest.mark.parametrize("value", ["0", "x"])
def test_the_command_line_refuses_a_bad_strings_value(tmp_path, capsys, value) -> None:
    from tui.cli import main

    with pytest.raises(SystemExit) as ex:
        main(["run", "example:egg", "--out", str(tmp_path / "o"), "--strings", value])
    assert ex.value.code == 2
    assert f"--strings must be one, areas or a whole number of strings (1 or more); got '{value}'" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ grouping


def _additive(pulls: np.ndarray):
    cum = np.concatenate([[0.0], np.cumsum(pulls)])
    return lambda i, j: float(cum[j + 1] - cum[i])


def test_n_strings_split_the_areas_at_the_smallest_longest_pull() -> None:
    rng = np.random.default_rng(3)
    for _ in range(40):
        a = int(rng.integers(2, 8))
        pulls = rng.uniform(10.0, 500.0, a)
        costs = _additive(pulls)
        for n in range(1, a + 1):
            groups = _balanced_groups(costs, a, n)
            assert [i for g in groups for i in g] == list(range(a)) and len(groups) == n
            got = max(costs(g[0], g[-1]) for g in groups)
            best = min(
                max(costs(i, j - 1) for i, j in zip((0, *cuts), (*cuts, a), strict=True))
                for cuts in itertools.combinations(range(1, a), n - 1)
            )
            assert got == pytest.approx(best)


def test_areas_mode_joins_small_areas_to_the_neighbour_that_pulls_less() -> None:
    tunnels = np.array([10, 2, 12, 8, 4])
    costs = _additive(np.array([100.0, 5.0, 300.0, 50.0, 20.0]))
    groups = _area_groups("areas", tunnels, costs, 6)
    assert groups == [[0, 1], [2], [3, 4]]
    assert _area_groups("areas", tunnels, costs, 1) == [[0], [1], [2], [3], [4]]
    assert _area_groups("one", tunnels, costs, 6) == [[0, 1, 2, 3, 4]]


def test_more_strings_than_areas_is_refused() -> None:
    with pytest.raises(StringsError) as err:
        _area_groups(6, np.array([4, 4, 4]), _additive(np.ones(3)), 1)
    assert "more strings than the lacing has areas (3)" in err.value.message
    assert "--strings 3" in err.value.hint


def test_a_tail_from_a_walled_in_end_hops_over_the_sheet_and_touches_no_skirt_box() -> None:
    # the string ends at the bottom of a slit whose mouth a tunnel's skirt box closes
    sheet = shapely.box(0, 0, 100, 100).difference(shapely.box(48, 40, 52, 101))
    skirt = shapely.box(46, 90, 54, 96)
    corners = np.asarray(skirt.exterior.coords)[:4][None]
    field = shapely.box(-150, -150, 250, 250)
    opening = OpeningPaths(sheet, OPENING_MARGIN_MM + SIMPLIFY_MM, [skirt], corners,
                           lambda q: bool(skirt.contains(shapely.Point(q))), field)
    room = _Room(sheet, [skirt], field, opening, [np.array([[-100.0, -100.0], [-100.0, -90.0]])])
    end = np.array([50.0, 45.0])
    assert room.tail(end, TAIL_MM, NEVER) is None
    points, _, hull = room.tail(end, TAIL_MM, NEVER, hop=True)
    way = shapely.LineString(np.vstack([end, points]))
    assert way.intersection(sheet).length > 10.0
    assert way.intersection(skirt).length < EDGE_TOUCH_MM
    assert not hull.intersects(sheet.buffer(TAIL_SHEET_MARGIN_MM))
    assert way.length >= TAIL_MM


# ------------------------------------------------------------------ the files


def two_string_plan():
    """The small design's zig-zag cut into two strings after its sixth vertex."""
    xy, mask = zigzag_lacing()
    which = np.zeros(len(xy), np.int64)
    which[6:] = 1
    mask = mask.copy()
    mask[5] = mask[6] = True
    plan = build_stitch_plan(xy, mask, circle_tunnels(), Params(), lacing_string=which)
    return centre_design(plan, contour_rings(circle_contour()))[0], xy, mask, which


def test_each_string_is_its_own_run_of_stitches_with_one_trim_between_them() -> None:
    plan, xy, mask, which = two_string_plan()
    lacing = plan.kinds[: plan.block_starts[1]]
    assert int((lacing == StitchKind.TRIM).sum()) == 1
    assert int((plan.kinds == StitchKind.COLOR_CHANGE).sum()) == 1
    # the move from one string to the next is no float
    assert plan.figures["strings"] == 2
    floats = sum(float(np.hypot(*np.diff(xy[which == s], axis=0).T).sum()) for s in (0, 1))
    assert plan.figures["lacing_length_mm"] == pytest.approx(floats, abs=0.5)  # the arc is held by chords
    assert float(np.hypot(*(xy[6] - xy[5]))) > 5.0


def test_the_exp_reader_gives_back_each_string() -> None:
    plan, _, _, _ = two_string_plan()
    data, figures = encode_verified(plan, "exp", Params().hoop)
    parts = strings_from_exp(data)
    assert len(parts) == 2
    b1 = plan.block_starts[1]
    trim = int(np.flatnonzero(plan.kinds[:b1] == StitchKind.TRIM)[0])
    want = [plan.xy[:trim][plan.kinds[:trim] == StitchKind.STITCH], plan.xy[trim:b1][plan.kinds[trim:b1] == StitchKind.STITCH]]
    for got, w in zip(parts, want, strict=True):
        assert got.shape == w.shape and np.abs(got - w).max() <= 0.051
    dec = decode_exp(data)
    stop = int(np.flatnonzero(dec.kinds == StitchKind.COLOR_CHANGE)[0])
    assert int((dec.kinds[:stop] == StitchKind.TRIM).sum()) == 1 and figures["colour_changes"] == 1


def test_a_trim_inside_a_string_or_none_between_strings_is_refused() -> None:
    plan, xy, mask, which = two_string_plan()
    spec, hoop = FORMATS["exp"], Params().hoop
    one = build_stitch_plan(xy, mask, circle_tunnels(), Params())  # the same stitches as one string
    one = centre_design(one, contour_rings(circle_contour()))[0]
    with pytest.raises(VerificationError, match="no trim between two strings"):
        verify(decode_exp(_encode(spec.writer, to_pattern(one))), plan, spec, hoop)
    with pytest.raises(VerificationError, match="trims inside a lacing string"):
        verify(decode_exp(_encode(spec.writer, to_pattern(plan))), one, spec, hoop)


def test_the_step_between_two_strings_is_no_thread_in_the_figures() -> None:
    from shapely.geometry import box

    first = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    second = np.array([[5.0, -5.0], [5.0, -15.0]])  # the step to it from (10, 10) would cross the first float
    pen = np.vstack([first, second])
    far = box(100, 100, 110, 110)
    alone = lacing_figures(pen, far, 2, None, np.array([3]))
    assert alone["lacing_string_mm"] == pytest.approx(30.0)
    assert alone["lacing_crossings"] == 0
    assert lacing_figures(pen, far, 2)["lacing_crossings"] == 1


def test_the_guide_lists_the_strings_in_pull_order_with_their_tails() -> None:
    rows = [
        {"string": 1, "areas": [2], "tunnels": 8, "pull_distance_mm": 109.0,
         "tails": [{"end": "start", "where": "top left, near patch 4"}, {"end": "end", "where": "left, near patch 2"}]},
        {"string": 2, "areas": [3, 5], "tunnels": 20, "pull_distance_mm": 2314.0,
         "tails": [{"end": "start", "where": "top right, near patch 3"}, {"end": "end", "where": "bottom, near patch 1"}]},
    ]
    lines = string_lines(rows)
    assert lines[0].startswith("string 1 (lacing area 2, 8 tunnels") and "top left, near patch 4" in lines[0]
    assert "lacing areas 3, 5" in lines[1] and "bottom, near patch 1" in lines[1]
    assert string_lines(rows[:1]) == ()
    wash = step("wash").texts(StepContext(Params().material_preset, Params().hoop, strings=lines)).checklist
    first = next(i for i, line in enumerate(wash) if line.startswith("String 1"))
    assert wash[first + 1].startswith("String 2") and f"{TAIL_MM / 10:g} cm tail" in wash[first - 1]
    embroider = step("embroider").texts(StepContext(Params().material_preset, Params().hoop, strings=lines)).checklist
    assert any("2 pull-up strings" in line for line in embroider)


# ------------------------------------------------------------------ whole runs


def run_strings(mode: str, tmp):
    from embroform.examples import write_example
    from embroform.pipeline import run_pipeline

    mesh = tmp / "pebble.obj"
    write_example("pebble", mesh)
    params = Params().replace(layout={"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1}, strings={"mode": mode})
    return run_pipeline(mesh, tmp / "out", params).out_dir


@pytest.fixture(scope="module", params=["areas", "3"])
def run(request, tmp_path_factory):
    out = run_strings(request.param, tmp_path_factory.mktemp(f"strings-{request.param}"))
    return request.param, out, json.loads((out / "metrics.json").read_text())


@pytest.mark.timeout(900)
def test_the_run_has_the_strings_asked_for_in_the_file(run) -> None:
    mode, out, m = run
    strings = load_result(Strings, out, "strings")
    if mode == "3":  # unless a cut had no room for its tails (then said so)
        assert m["strings"] == 3 or (m["strings"] < 3 and m["strings_joined_at_areas"])
    else:  # one per area, small areas joined to a neighbour
        assert 1 < m["strings"] <= m["lacing_areas"]
        assert all(t >= Params().strings.min_area_tunnels for t in strings.tunnels)
    # a string boundary is an area boundary, and one was left out only where a tail had no room
    starts = {s["areas"][0] for s in m["string_list"]}
    assert not starts & set(m["strings_joined_at_areas"])
    assert m["strings"] == len(m["string_list"]) == m["strings_in_file"] == len(m["string_figures"])
    assert sorted(a for s in m["string_list"] for a in s["areas"]) == list(range(m["lacing_areas"]))
    assert sum(s["tunnels"] for s in m["string_list"]) == m["tunnels"]
    assert m["colour_changes"] == 1
    parts = strings_from_exp((out / "design.exp").read_bytes())
    assert len(parts) == m["strings"]
    rt = load_result(Route, out, "route")
    assert len(string_parts(rt)) == m["strings"]


@pytest.mark.timeout(900)
def test_every_tail_lies_off_the_sheet_but_for_a_hop_and_is_long_enough_to_grip(run) -> None:
    _, out, m = run
    for f in m["string_figures"]:
        assert f["tail_outside_mm"] > 0.5, f
    assert m["lacing_penetrations_in_sheet"] == 0
    # a tail reaches the sheet only in the float from the string's end stitch (a hop out of a walled-in end)
    rt = load_result(Route, out, "route")
    sheet = shapely.make_valid(shapely.Polygon(np.asarray(load_result(Layout, out, "layout").contour_mm)))
    xy, tail, string = np.asarray(rt.lacing_xy), np.asarray(rt.lacing_kind) == VERTEX_TAIL, np.asarray(rt.lacing_string)
    # floats between two vertices of one tail: all of it but its first float
    later = tail[:-1] & tail[1:] & (string[:-1] == string[1:])
    floats = shapely.linestrings(np.stack([xy[:-1], xy[1:]], axis=1))[later]
    assert shapely.length(shapely.intersection(floats, sheet)).max(initial=0.0) < EDGE_TOUCH_MM
    tails = [t for s in m["string_list"] for t in s["tails"]]
    assert len(tails) == 2 * m["strings"]
    # only the design's first or last lacing stitch may leave its tail to the operator's hands
    by_hand = [t for t in tails if t["by_hand"]]
    assert all(t in (tails[0], tails[-1]) for t in by_hand)
    read = [f[k] for f in m["string_figures"] for k in ("tail_start_mm", "tail_end_mm")]
    for r, t in zip(read, tails, strict=True):
        assert t["by_hand"] or r >= TAIL_MM, (r, t)


@pytest.mark.timeout(900)
def test_each_strings_pull_is_read_from_the_file_and_they_add_up_to_the_one_string_pull(run) -> None:
    _, _, m = run
    planned = m["string_pull_distance_mm"]
    read = [f["pull_distance_mm"] for f in m["string_figures"]]
    assert read == pytest.approx(planned, abs=2.0)
    assert m["pull_distance_max_mm"] == max(planned)
    # the strings leave out the transits between them, which the one-string pull counts
    assert sum(planned) == pytest.approx(m["pull_distance_mm"], rel=0.1)
    assert m["lacing_string_mm"] == pytest.approx(m["lacing_length_mm"], rel=0.01)


@pytest.mark.timeout(900)
def test_the_straight_string_is_a_floor_that_leaves_out_the_steps_between_strings(run) -> None:
    _, out, m = run
    rt = load_result(Route, out, "route")
    centres = rt.tunnel_xy[rt.tunnel_order]
    steps = np.linalg.norm(np.diff(centres, axis=0), axis=1)
    assert dataclasses.replace(rt, lacing_string=None).straight_length_mm == pytest.approx(steps.sum())
    between = np.cumsum([s["tunnels"] for s in m["string_list"]])[:-1] - 1
    assert rt.straight_length_mm == pytest.approx(steps.sum() - steps[between].sum())
    assert m["string_per_tunnel_straight_mm"] == pytest.approx(rt.straight_length_mm / m["tunnels"], abs=1e-3)
    assert m["string_per_tunnel_straight_mm"] < m["string_per_tunnel_mm"]
