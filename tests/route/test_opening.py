"""Shortest paths through the opening: walls, passes and cuts (embroform.lacing.opening)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import LineString, box

from embroform.geometry2d import polyline_crossings
from embroform.lacing.opening import OpeningPaths
from embroform.progress import NEVER

SHEET = box(0.0, 0.0, 40.0, 20.0)
FIELD = box(-60.0, -60.0, 100.0, 80.0)


def _paths(passes=()) -> OpeningPaths:
    return OpeningPaths(SHEET, 0.6, [], np.zeros((0, 4, 2)), lambda q: False, FIELD, passes)


def _length(a, bends, b) -> float:
    pts = np.array([a, *bends, b])
    return float(np.hypot(*np.diff(pts, axis=0).T).sum())


def test_a_cut_sends_the_path_round_the_other_side_of_the_sheet() -> None:
    op = _paths()
    a, b = np.array([-2.0, 10.0]), np.array([42.0, 10.0])
    free = op.path(a, b)
    above = [q for q in free if q[1] > 10.0]
    cut = (np.array([20.0, 19.0]), np.array([20.0, 500.0])) if above else (np.array([20.0, 1.0]), np.array([20.0, -500.0]))
    cut_path = op.path(a, b, cut=cut)
    assert cut_path is not None and len(cut_path) >= 2
    # the cut path goes round the side the free path did not take, and never crosses the cut
    assert all((q[1] < 10.0) == bool(above) for q in cut_path)
    assert not LineString([a, *cut_path, b]).crosses(LineString(cut))
    assert _length(a, cut_path, b) >= _length(a, free, b) - 1e-9


def test_a_pass_is_a_wall_that_paths_start_at_and_go_round() -> None:
    # a pass along the bottom of the sheet, 1 mm out; a path from its exit to a point beyond its entry
    run = np.array([[10.0, -1.0], [20.0, -1.0], [30.0, -1.0]])
    op = _paths([run])
    exit_, target = run[-1], np.array([5.0, -1.2])
    bends = op.path(exit_, target)
    assert bends is not None
    line = LineString([exit_, *bends, target])
    # it leaves the pass's end and goes round the outside of it, never across it
    assert not line.crosses(LineString(run))
    assert min(q[1] for q in bends) < -1.0
    assert not shapely.intersects(line, SHEET)


def test_nested_shortest_paths_on_one_side_of_a_cut_never_cross() -> None:
    # a ladder round the left end of the sheet: rungs from the top to the bottom face, each nested in the last
    op = _paths()
    cut = (np.array([39.0, 10.0]), np.array([500.0, 10.0]))
    tops = [np.array([x, 21.5]) for x in (4.0, 9.0, 14.0, 19.0, 24.0)]
    bottoms = [np.array([x, -1.5]) for x in (6.0, 11.0, 16.0, 21.0, 26.0)]
    line = [tops[0]]
    for k in range(len(tops)):
        for a, b in ((tops[k], bottoms[k]), (bottoms[k], tops[k + 1]) if k + 1 < len(tops) else (None, None)):
            if a is None:
                continue
            bends = op.path(a, b, cut=cut)
            assert bends is not None
            line += [*bends, b]
    pts = np.array(line)
    assert not polyline_crossings(pts)
    assert shapely.intersection(LineString(pts), SHEET).length < 1e-9


def test_an_area_keeps_its_rungs_only_when_its_ladder_crosses_nowhere() -> None:
    from embroform.lacing.route import _clean_ladders

    # three tunnels of one area, passes running left to right; rungs between their ends
    passes = [
        (np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([2.0, 0.0])),
        (np.array([0.0, 10.0]), np.array([1.0, 10.0]), np.array([2.0, 10.0])),
        (np.array([4.0, 0.0]), np.array([5.0, 0.0]), np.array([6.0, 0.0])),
    ]
    ends = [(passes[0][2], passes[1][0]), (passes[1][2], passes[2][0])]
    assert _clean_ladders([7, 7], [[], []], ends, passes) == {7}
    # a rung that bends back across the first one makes the ladder cross itself
    assert _clean_ladders([7, 7], [[], [np.array([-3.0, 5.0])]], ends, passes) == set()
    # a rung without a path through the opening leaves the area to the choice
    assert _clean_ladders([7, 7], [[], None], ends, passes) == set()
    # connections between areas are no rungs
    assert _clean_ladders([-1, -1], [[], []], ends, passes) == set()


def test_a_connection_whose_ends_lie_on_the_sheet_steps_out_and_never_bends_on_it() -> None:
    # both pass ends 0.7 mm and 1.5 mm inside the cut, on opposite faces: no path through the opening reaches them
    import shapely as shp

    from embroform.lacing.passes import Boxes
    from embroform.lacing.route import _escaped

    op = _paths()
    a, b = np.array([10.0, 19.3]), np.array([30.0, 1.5])
    assert op.path(a, b) is None
    no_tunnels = Boxes(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 4)))
    bends = _escaped(a, b, (op,), no_tunnels, (), lambda q: False, NEVER)
    assert bends is not None and len(bends) >= 2
    grown = SHEET.buffer(0.5)
    # every bend (a lacing stitch) lies in the opening; the first and last step straight off the sheet
    assert not shp.contains_xy(grown, *np.array(bends).T).any()
    assert np.hypot(*(bends[0] - a)) < 0.7 + 0.7 and np.hypot(*(bends[-1] - b)) < 1.5 + 0.7


def test_a_leg_that_grazes_another_connections_bend_bends_there_too() -> None:
    # connection 0 bends at c; connection 1 runs straight past c, 0.03 mm from it (a tangent past the same corner)
    from embroform.lacing.route import _share_grazed_bends

    c = np.array([10.0, 5.0])
    passes = [
        (np.array([0.0, -1.0]), np.array([0.0, -0.5]), np.array([0.0, 0.0])),
        (np.array([20.0, 0.0]), np.array([20.0, 0.5]), np.array([0.0, 10.03])),
        (np.array([20.0, 0.03]), np.array([21.0, 0.0]), np.array([22.0, 0.0])),
    ]
    pieces = [[c], []]
    out = _share_grazed_bends(passes, pieces)
    assert len(out[0]) == 1 and np.allclose(out[0][0], c)
    # the grazing float now meets the bend at the same stitch point instead of passing 0.03 mm beside it
    assert len(out[1]) == 1 and np.allclose(out[1][0], c)
    far = _share_grazed_bends(passes, [[np.array([10.0, 5.5])], []])
    assert far[1] == []


def test_a_wall_of_laid_lacing_sends_the_path_round_its_end_where_it_may_bend() -> None:
    from embroform.geometry2d import segments_cross

    op = _paths()
    a, b = np.array([-2.0, 5.0]), np.array([-2.0, 15.0])
    assert op.path(a, b) == []
    # a float already laid from the sheet's edge out to (-20, 10) lies across the straight way
    wall = (np.array([[0.0, 10.0]]), np.array([[-20.0, 10.0]]))
    far = op.path(a, b, walls=wall)
    assert far is not None
    # where the laid float's own end may be bent at too, the path turns round it there
    near = op.path(a, b, walls=wall, extra=np.array([[-20.0, 10.0]]))
    assert near is not None and any(np.allclose(q, [-20.0, 10.0]) for q in near)
    for bends in (far, near):
        pts = np.array([a, *bends, b])
        assert not any(segments_cross(p, q, wall[0], wall[1]).any() for p, q in zip(pts[:-1], pts[1:], strict=True))
        assert not shapely.intersects(LineString(pts), SHEET)
    assert _length(a, near, b) < _length(a, far, b)
    assert _length(a, near, b) == pytest.approx(2 * np.hypot(18.0, 5.0))
    # and no path is looked for beyond a length limit
    assert op.path(a, b, walls=wall, extra=np.array([[-20.0, 10.0]]), limit=30.0) is None


def test_a_rung_that_crosses_the_rung_inside_it_is_routed_round_it_off_the_sheet() -> None:
    from embroform.geometry2d import segments_cross
    from embroform.lacing.route import _untangle, pass_segments

    # three passes left of the sheet; rung 0 runs straight down between the first two, rung 1's
    # straight way from the second pass to the third crosses it
    passes = [
        (np.array([-2.0, 14.0]), np.array([-2.0, 13.0]), np.array([-2.0, 12.0])),
        (np.array([-2.0, 8.0]), np.array([-1.5, 7.5]), np.array([-1.0, 7.0])),
        (np.array([-4.0, 13.0]), np.array([-4.0, 14.0]), np.array([-4.0, 15.0])),
    ]
    ends = [(passes[0][2], passes[1][0]), (passes[1][2], passes[2][0])]
    tight = _paths([np.array(p) for p in passes])
    loose = _paths()
    assert segments_cross(ends[1][0], ends[1][1], ends[0][0][None], ends[0][1][None]).any()
    pieces, walled = _untangle(ends, [[], []], [0, 0], pass_segments(passes), [0, 1], tight, loose, {}, SHEET, lambda q: False, NEVER)
    assert walled == {1} and pieces[0] == []
    rung = np.array([ends[1][0], *pieces[1], ends[1][1]])
    assert not any(segments_cross(p, q, ends[0][0][None], ends[0][1][None]).any() for p, q in zip(rung[:-1], rung[1:], strict=True))
    assert not shapely.intersects(LineString(rung), SHEET)
    # it goes round the far end of the first pass, above the lacing it would have crossed
    assert max(q[1] for q in pieces[1]) > 14.0


def test_a_rung_that_crosses_only_a_pass_is_routed_round_it() -> None:
    from embroform.geometry2d import segments_cross
    from embroform.lacing.route import _untangle, pass_segments

    # a rung straight down beside the sheet, from the first pass to the second, across a third tunnel's pass
    passes = [
        (np.array([-2.0, 14.0]), np.array([-2.0, 13.0]), np.array([-2.0, 12.0])),
        (np.array([-2.0, 4.0]), np.array([-2.0, 3.0]), np.array([-2.0, 2.0])),
        (np.array([-3.5, 8.0]), np.array([-2.6, 8.0]), np.array([-0.5, 8.0])),
    ]
    fixed = pass_segments(passes)
    ends = [(passes[0][2], passes[1][0])]
    assert segments_cross(ends[0][0], ends[0][1], fixed[:, 0], fixed[:, 1]).any()
    pieces, walled = _untangle(ends, [[]], [0], fixed, [0], _paths([np.array(p) for p in passes]), _paths(), {}, SHEET,
                               lambda q: False, NEVER)
    assert walled == {0}
    rung = np.array([ends[0][0], *pieces[0], ends[0][1]])
    assert not any(segments_cross(p, q, fixed[:, 0], fixed[:, 1]).any() for p, q in zip(rung[:-1], rung[1:], strict=True))
    assert min(q[0] for q in pieces[0]) < -3.5  # round the pass's far end, away from the sheet


def test_a_transit_that_crosses_a_rung_goes_round_its_bend() -> None:
    from embroform.geometry2d import segments_cross
    from embroform.lacing.route import TRANSIT, _round_all, pass_segments

    # a rung (area 0) beside the sheet bends out to x = -6; a transit straight down beside it crosses it twice
    passes = [
        (np.array([-1.0, 18.0]), np.array([-1.0, 17.0]), np.array([-1.0, 16.0])),
        (np.array([-1.0, 4.0]), np.array([-1.0, 3.0]), np.array([-1.0, 2.0])),
        (np.array([-3.0, 19.0]), np.array([-3.0, 18.5]), np.array([-3.0, 17.0])),
        (np.array([-3.0, 1.0]), np.array([-3.0, 0.5]), np.array([-3.0, -1.0])),
    ]
    ends = [(passes[0][2], passes[1][0]), (passes[2][2], passes[3][0])]
    rung = np.array([ends[0][0], [-6.0, 10.0], ends[0][1]])
    openings = (_paths([np.array(p) for p in passes]), _paths())
    pieces, walled = _round_all(ends, [[rung[1]], []], [0, TRANSIT], pass_segments(passes), [1], lambda area: openings, {}, SHEET, NEVER)
    assert walled == {1} and len(pieces[0]) == 1
    transit = np.array([ends[1][0], *pieces[1], ends[1][1]])
    assert not any(segments_cross(p, q, rung[:-1], rung[1:]).any() for p, q in zip(transit[:-1], transit[1:], strict=True))
    assert min(q[0] for q in pieces[1]) <= -6.0  # outside the rung's bend


def test_a_walled_in_end_hops_over_the_sheet_with_no_stitch_on_it() -> None:
    from embroform.lacing.passes import Boxes
    from embroform.lacing.route import _hopped

    # a slot cut into the sheet from its top edge, walled in at its mouth by one tunnel's footprint
    sheet = box(0.0, 0.0, 60.0, 40.0).difference(box(20.0, 10.0, 30.0, 45.0))
    foot = Boxes(np.array([[25.0, 36.0]]), np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]]), np.array([[-6.0, 6.0, -1.5, 1.5]]))
    wall = shapely.polygons(foot.corners(0, 0.0))
    op = OpeningPaths(sheet, 0.6, [wall], np.zeros((0, 4, 2)), lambda q: False, FIELD)
    a, b = np.array([25.0, 15.0]), np.array([75.0, 20.0])
    assert op.path(a, b) is None
    for ends in ((a, b), (b, a)):
        bends = _hopped(*ends, op, foot, (), NEVER)
        assert bends is not None and bends
        # every bend (a stitch point) lies in the opening; the hop from the walled-in end misses the tunnel
        assert all(op.in_opening(q) and not sheet.contains(shapely.Point(q)) for q in bends)
        hop = bends[0] if ends[0] is a else bends[-1]
        assert not foot.hits(a, hop).any()
        # past the hop the string stays off the sheet
        rest = [*bends, b] if ends[0] is a else [b, *bends]
        assert shapely.intersection(LineString(rest), sheet).length < 1e-6
    # without the tunnel nothing walls the slot in
    assert OpeningPaths(sheet, 0.6, [], np.zeros((0, 4, 2)), lambda q: False, FIELD).path(a, b) is not None


# two slabs joined by a neck 4 mm wide and 10 mm long
NECKED = shapely.union_all([box(0.0, 0.0, 40.0, 20.0), box(39.0, 8.0, 51.0, 12.0), box(50.0, 0.0, 90.0, 20.0)])


def test_a_path_may_cross_a_neck_of_the_sheet_but_never_bends_on_it() -> None:
    a, b = np.array([45.0, 16.0]), np.array([45.0, 4.0])
    walled = OpeningPaths(NECKED, 0.6, [], np.zeros((0, 4, 2)), lambda q: False, FIELD)
    necked = OpeningPaths(NECKED, 0.6, [], np.zeros((0, 4, 2)), lambda q: False, FIELD, neck_mm=6.0)
    round_ = walled.path(a, b)
    assert round_ is not None and _length(a, round_, b) > 60.0  # round an end of a slab
    hop = necked.path(a, b)
    assert hop == []  # straight over the neck
    # the slabs, 20 mm wide, stay walls: from above one to below it the path goes round
    c, d = np.array([20.0, 22.0]), np.array([20.0, -2.0])
    over = necked.path(c, d)
    assert over is not None and shapely.intersection(LineString([c, *over, d]), NECKED).length < 1e-6
    # no bend of the necked opening lies on the sheet
    assert not shapely.contains_xy(NECKED, necked.nodes[:, 0], necked.nodes[:, 1]).any()


def test_a_walled_in_transit_hops_over_a_neck_where_a_rung_would_not() -> None:
    from embroform.lacing.route import TRANSIT, _round_all, pass_segments

    # a rung of area 0 closes the pocket above the neck from slab to slab; the connection runs from
    # that pocket to the one below the neck, so every way round the slabs crosses the rung
    passes = [
        (np.array([37.0, 19.0]), np.array([38.0, 19.0]), np.array([39.5, 19.0])),
        (np.array([50.5, 19.0]), np.array([52.0, 19.0]), np.array([53.0, 19.0])),
        (np.array([43.0, 16.0]), np.array([44.0, 16.0]), np.array([45.0, 16.0])),
        (np.array([45.0, 4.0]), np.array([46.0, 4.0]), np.array([47.0, 4.0])),
    ]
    fixed = pass_segments(passes)
    ends = [(passes[0][2], passes[1][0]), (passes[2][2], passes[3][0])]
    runs = [np.array(p) for p in passes]
    tight = OpeningPaths(NECKED, 0.6, [], np.zeros((0, 4, 2)), lambda q: False, FIELD, runs)
    necked = OpeningPaths(NECKED, 0.6, [], np.zeros((0, 4, 2)), lambda q: False, FIELD, runs, neck_mm=6.0)
    start = [[], tight.path(*ends[1])]
    assert start[1] is not None
    for area, hops in ((TRANSIT, True), (1, False)):
        pieces, walled = _round_all(ends, start, [0, area], fixed, [1],
                                    lambda a: (tight, necked) if a < 0 else (tight,), {}, NECKED, NEVER)
        path = LineString([ends[1][0], *pieces[1], ends[1][1]])
        assert (walled == {1}) is hops
        assert path.crosses(LineString(ends[0])) is not hops
        if hops:  # over the neck, 4 mm of sheet
            assert shapely.intersection(path, NECKED).length == pytest.approx(4.0, abs=0.1)
