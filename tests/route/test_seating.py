"""Tunnel seats: enough fabric under every tie-in, even at sharp corners."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.lacing.passes import FACE_CLEARANCE_MM
from embroform.lacing.seating import _passes_part, seat_tunnels, tunnel_room
from embroform.params import Params

TP = Params().tunnel


def _arc(xy: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.roll(xy, -1, axis=0) - xy, axis=1))])


def _edge_distances(xy: np.ndarray, p: np.ndarray) -> np.ndarray:
    a, b = xy, np.roll(xy, -1, axis=0)
    d = b - a
    u = np.clip(((p - a) * d).sum(axis=1) / (d * d).sum(axis=1), 0, 1)
    return np.linalg.norm(a + u[:, None] * d - p, axis=1)


def _on_contour(xy: np.ndarray, p: np.ndarray) -> float:
    return float(_edge_distances(xy, p).min())


def _spike(tip_angle_deg: float, length: float = 40.0) -> np.ndarray:
    """A counter-clockwise kite: a spike of the given tip angle at (0, 0), pointing -x."""
    h = length * np.tan(np.radians(tip_angle_deg) / 2)
    return np.array([[0.0, 0.0], [length, -h], [length + 30.0, 0.0], [length, h]])


def test_a_tunnel_on_a_straight_boundary_stays_where_it_is():
    sq = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 60.0], [0.0, 60.0]])
    arc = np.array([30.0, 90.0])
    xy = np.array([[30.0, 0.0], [60.0, 30.0]])
    tan = np.array([[1.0, 0.0], [0.0, 1.0]])
    c, t, room = seat_tunnels(sq, arc, xy, tan, TP)
    assert np.allclose(c, xy) and np.allclose(t, tan)
    assert np.allclose(room, min(TP.d_in_mm, TP.d_out_mm))


@pytest.mark.parametrize(("tip", "least"), [(40.0, 0.6), (60.0, 0.9), (90.0, 0.9)])
def test_a_tunnel_at_a_sharp_tip_moves_off_it_onto_fabric(tip, least):
    """Off the tip, a 60 or 90 degree spike holds the whole tunnel; 40 degrees, most of it within 6 mm."""
    xy = _spike(tip)
    tan0 = xy[1] - xy[0]
    tan0 /= np.linalg.norm(tan0)
    # naively square to the edge at the tip, the inner stitches poke out of the spike
    naive = tunnel_room(xy[:1], tan0[None], xy, TP)[0]
    assert naive < 0.5
    c, t, room = seat_tunnels(xy, np.array([0.0]), xy[:1], tan0[None], TP)
    assert room[0] >= least * TP.d_in_mm
    assert tunnel_room(c, t, xy, TP)[0] == pytest.approx(room[0])
    assert _on_contour(xy, c[0]) < 1e-9
    moved = np.linalg.norm(c[0] - xy[0])
    assert 0 < moved <= TP.seat_shift_mm + 1e-9
    # still a tunnel across the boundary (along the edge it now sits on, within the turn limit)
    k = int(np.argmin(_edge_distances(xy, c[0])))
    edge = xy[(k + 1) % 4] - xy[k]
    edge /= np.linalg.norm(edge)
    assert float(t[0] @ edge) >= np.cos(np.radians(TP.seat_turn_deg)) - 1e-9


def test_neighbouring_seats_keep_their_order_and_a_tunnel_apart():
    xy = _spike(50.0)
    total = _arc(xy)[-1]
    arc = np.array([0.0, 12.0, total - 12.0])
    e = xy[1] - xy[0]
    e /= np.linalg.norm(e)
    f = xy[0] - xy[3]
    f /= np.linalg.norm(f)
    pts = np.array([xy[0], xy[0] + 12.0 * e, xy[0] - 12.0 * f])
    tans = np.array([e, e, f])
    c, _, _ = seat_tunnels(xy, arc, pts, tans, TP)
    a_all = _arc(xy)

    # arc position of each seat: walk the edges
    def arc_of(p):
        best = None
        for k in range(len(xy)):
            a, b = xy[k], xy[(k + 1) % len(xy)]
            d = b - a
            u = float(np.clip((p - a) @ d / (d @ d), 0, 1))
            dist = float(np.linalg.norm(a + u * d - p))
            if best is None or dist < best[0]:
                best = (dist, a_all[k] + u * np.linalg.norm(d))
        return best[1]

    s = np.array([arc_of(p) for p in c])
    s = np.where(s > total / 2, s - total, s)  # unwrap around the tip at arc 0
    keep = TP.length_mm + 2 * TP.skirt_margin_mm + TP.stitch_gap_mm
    order = np.argsort(arc - np.where(arc > total / 2, total, 0))
    assert np.all(np.diff(s[order]) >= keep - 1e-6)
    assert not np.allclose(c[0], xy[0])  # the tip's tunnel did move, within the room it had


def test_footprint_meeting_is_detected():
    from embroform.lacing.seating import _footprints_meet

    c = np.array([[0.0, 0.0], [10.0, 0.0]])
    t = np.array([[1.0, 0.0], [1.0, 0.0]])
    other_c, other_t = np.array([[0.0, 3.9]]), np.array([[-1.0, 0.0]])  # facing across a 3.9 mm notch
    assert _footprints_meet(c, t, other_c, other_t, TP).tolist() == [True, False]
    assert not _footprints_meet(c[:1], t[:1], np.array([[0.0, 4.1]]), other_t, TP)[0]


def test_seat_limits_are_parameters():
    xy = _spike(60.0)
    tan0 = (xy[1] - xy[0]) / np.linalg.norm(xy[1] - xy[0])
    fixed = Params().replace(tunnel={"seat_shift_mm": 0.0, "seat_turn_deg": 0.0}).tunnel
    c, t, _ = seat_tunnels(xy, np.array([0.0]), xy[:1], tan0[None], fixed)
    assert np.allclose(c[0], xy[0])


@pytest.mark.timeout(300)
def test_pipeline_seats_every_tunnel_on_the_examples(tmp_path):
    """On a built-in shape, the route stitches every tunnel at its seat, with room."""
    from embroform.examples import write_example
    from embroform.lacing.points import MergeSets
    from embroform.lacing.route import Route
    from embroform.layout import Layout
    from embroform.pipeline import run_pipeline
    from embroform.results import load_result

    mesh = tmp_path / "pebble.obj"
    write_example("pebble", mesh)
    params = Params().replace(layout={"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1})
    out = tmp_path / "out"
    run_pipeline(mesh, out, params, until="route")
    ms = load_result(MergeSets, out, "merge_sets")
    rt = load_result(Route, out, "route")
    lay = load_result(Layout, out, "layout")
    assert ms.seat_xy is not None and np.allclose(rt.tunnel_xy, ms.tunnel_xy)
    room = tunnel_room(rt.tunnel_xy, rt.tunnel_along, lay.contour_mm, TP)
    assert np.allclose(room, ms.seat_room_mm, atol=1e-9)
    assert room.min() >= 0.5 * TP.d_in_mm
    assert rt.tunnel_overlaps == 0 and rt.extra_tunnel_passes == 0 and rt.skirt_violations == 0


def test_a_string_meeting_a_neighbours_skirt_box_is_seen():
    from embroform.lacing.seating import _passes_blocked

    along = np.array([[1.0, 0.0]])
    # in line along the contour: 7 mm apart the end stitches clear the neighbour's skirt box, 5 mm apart not
    assert not _passes_blocked(np.array([[0.0, 0.0]]), along, np.array([[7.0, 0.0]]), along, TP)[0]
    assert _passes_blocked(np.array([[0.0, 0.0]]), along, np.array([[5.0, 0.0]]), along, TP)[0]
    # a neighbour turned across the string, 5 mm ahead (a corner where the contour folds back)
    assert _passes_blocked(np.array([[0.0, 0.0]]), along, np.array([[5.0, 1.0]]), np.array([[0.0, 1.0]]), TP)[0]
    # side by side across the contour, far enough: clear
    assert not _passes_blocked(np.array([[0.0, 0.0]]), along, np.array([[0.0, 12.0]]), along, TP)[0]


@pytest.mark.parametrize("tip", [15.0, 20.0, 25.0])
def test_a_tunnel_on_a_spike_too_thin_near_its_tip_goes_as_far_as_its_tie_in_needs(tip):
    """Within ``seat_shift_mm`` of a thin spike's tip no seat holds a tie-in; further along one does."""
    from embroform.lacing.seating import FAR_SHIFT

    xy = _spike(tip)
    tan0 = (xy[1] - xy[0]) / np.linalg.norm(xy[1] - xy[0])
    shallow = TP.geometry.shallow_tie_in_mm
    # every seat within seat_shift_mm of the tip, square to the edge, leaves the tie-in shallow
    s = np.linspace(0.0, TP.seat_shift_mm, 25)
    assert tunnel_room(s[:, None] * tan0[None], np.tile(tan0, (25, 1)), xy, TP).max() < shallow
    c, t, room = seat_tunnels(xy, np.array([0.0]), xy[:1], tan0[None], TP)
    assert room[0] >= shallow
    assert tunnel_room(c, t, xy, TP)[0] == pytest.approx(room[0])
    moved = float(np.linalg.norm(c[0] - xy[0]))
    assert TP.seat_shift_mm < moved <= FAR_SHIFT * TP.seat_shift_mm + 1e-9


def test_a_spike_with_no_deep_seat_in_reach_reports_its_room():
    """A 10 degree spike is too thin for a tie-in within twice the seat shift: the room says so."""
    xy = _spike(10.0)
    tan0 = (xy[1] - xy[0]) / np.linalg.norm(xy[1] - xy[0])
    c, t, room = seat_tunnels(xy, np.array([0.0]), xy[:1], tan0[None], TP)
    assert room[0] < TP.geometry.shallow_tie_in_mm
    assert tunnel_room(c, t, xy, TP)[0] == pytest.approx(room[0])


def _notch(half_angle_deg: float) -> np.ndarray:
    """A counter-clockwise sheet with a V-shaped notch whose apex is at (30, 10), each side rising at the given angle."""
    h = 30.0 * np.tan(np.radians(half_angle_deg))
    return np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 10.0 + h], [30.0, 10.0], [0.0, 10.0 + h]])


def _clearance(xy: np.ndarray):
    import shapely

    from embroform.lacing.passes import clearance_outside

    return clearance_outside(xy, np.roll(xy, -1, axis=0), shapely.Polygon(xy))


def _ends_room_of(xy: np.ndarray, c: np.ndarray, t: np.ndarray) -> list[float]:
    """How far outside the cut the nearer pass end of each tunnel lies (the route's pass ends), mm."""
    from embroform.lacing.seating import _ends_room

    clearance = _clearance(xy)
    return [_ends_room(i, c[i], t[i], c, t, clearance, TP.geometry) for i in range(len(c))]


def test_a_tunnel_crowded_beside_a_notch_moves_until_its_pass_ends_lie_in_the_opening():
    from embroform.lacing.passes import OPENING_MARGIN_MM
    from embroform.lacing.seating import holds_tie_in

    xy = _notch(45.0)
    arc = _arc(xy)
    right = (xy[3] - xy[2]) / np.linalg.norm(xy[3] - xy[2])  # down the right side, toward the apex
    left = (xy[4] - xy[3]) / np.linalg.norm(xy[4] - xy[3])
    # one tunnel 3 mm before the apex, its neighbour 5 mm after it: the first one's string would
    # leave it toward the neighbour's skirt box and the other side's fabric
    pts = np.array([xy[3] - 3.0 * right, xy[3] + 5.0 * left])
    s = np.array([arc[3] - 3.0, arc[3] + 5.0])
    tan = np.array([right, left])
    c0, t0, _ = seat_tunnels(xy, s, pts, tan, TP, open_ends=False)
    assert min(_ends_room_of(xy, c0, t0)) < OPENING_MARGIN_MM
    c, t, room = seat_tunnels(xy, s, pts, tan, TP)
    assert min(_ends_room_of(xy, c, t)) >= OPENING_MARGIN_MM
    assert holds_tie_in(room, TP).all()
    assert np.allclose(room, tunnel_room(c, t, xy, TP))
    assert max(_on_contour(xy, q) for q in c) < 1e-9
    # the crowded tunnel moved or turned (within the search's reach); its neighbour moved only the
    # little their passes needed to part (each laid first, the other has a pass that crosses it nowhere)
    assert not (np.allclose(c[0], c0[0]) and np.allclose(t[0], t0[0]))
    assert np.linalg.norm(c[0] - c0[0]) <= 2 * TP.seat_shift_mm
    assert np.linalg.norm(c[1] - c0[1]) <= 1.0
    assert _passes_part(0, 1, c, t, _clearance(xy), TP.geometry)


def test_a_pass_end_whose_float_would_cross_the_sheet_goes_where_its_float_stays_off_it():
    """A tooth of the sheet beside a tunnel: the first end clear of it along the string's line has its float across the tooth.

    The stitch plan holds such a bent pass with stitches along its float,
    which then go through the sheet; the end must go where the float passes
    over the tooth instead (lifted into the opening or tilted).
    """
    import shapely

    from embroform.lacing.passes import OPENING_MARGIN_MM, Boxes, clearance_outside, pass_ends

    geo = TP.geometry
    # the sheet below y = 0, counter-clockwise, with a tooth 1 mm wide and 2.2 mm high just beyond the skirt box
    xy = np.array([[-30.0, -20.0], [30.0, -20.0], [30.0, 0.0], [4.3, 0.0], [4.3, 2.2], [3.3, 2.2], [3.3, 0.0], [-30.0, 0.0]])
    poly = shapely.Polygon(xy)
    clearance = clearance_outside(xy, np.roll(xy, -1, axis=0), poly)
    c, along, across = np.zeros((1, 2)), np.array([[-1.0, 0.0]]), np.array([[0.0, 1.0]])
    foot = Boxes(c, along, across, geo.box()[None])
    skirt = Boxes(c, along, across, geo.skirt_box[None])
    line = c[0] + across[0] * geo.pass_offset_mm
    ends = pass_ends(line, along[0], across[0], geo.reach_mm, geo.half_length_mm,
                     geo.pass_offset_mm - FACE_CLEARANCE_MM, skirt, foot, 0, clearance)
    end = max(ends, key=lambda q: q[0])  # the end on the tooth's side
    assert clearance(end[None])[0] >= OPENING_MARGIN_MM
    run = line + np.linspace(0.0, 1.0, 400)[:, None] * (end - line)
    run = run[~skirt.contains(run)[:, 0]]
    assert len(run) and clearance(run).min() >= -0.05  # the float stays off the sheet (its end excepted, grid 0.05 mm)



def _pass_on_a_straight_edge():
    """A tunnel on the straight top edge of a sheet below y = 0, its string along +x: the point under it, pass_ends' arguments and the clearance."""
    import shapely

    from embroform.lacing.passes import Boxes, clearance_outside

    geo = TP.geometry
    xy = np.array([[-30.0, -20.0], [30.0, -20.0], [30.0, 0.0], [-30.0, 0.0]])
    clearance = clearance_outside(xy, np.roll(xy, -1, axis=0), shapely.Polygon(xy))
    c, along, across = np.zeros((1, 2)), np.array([[1.0, 0.0]]), np.array([[0.0, 1.0]])
    foot = Boxes(c, along, across, geo.box()[None])
    skirt = Boxes(c, along, across, geo.skirt_box[None])
    line = c[0] + across[0] * geo.pass_offset_mm
    args = (line, along[0], across[0], geo.reach_mm, geo.half_length_mm, geo.pass_offset_mm - FACE_CLEARANCE_MM, skirt, foot, 0, clearance)
    return line, args, clearance


def test_a_pass_keeps_its_floats_off_the_passes_laid_before_or_gives_way():
    """A float laid before lies across the way to a pass's plain exit: with it as a wall the exit moves, in the opening."""
    from embroform.geometry2d import Segments, segments_cross
    from embroform.lacing.passes import OPENING_MARGIN_MM, pass_ends

    line, args, clearance = _pass_on_a_straight_edge()
    plain = pass_ends(*args)
    x = 0.5 * (line[0] + plain[1][0])  # a float laid before, across the way to the plain exit
    wall = np.array([[x, line[1] - 0.3], [x, line[1] + 0.3]])
    assert segments_cross(line, plain[1], wall[0], wall[1])
    ends = pass_ends(*args, walls=Segments(wall[:1], wall[1:]))
    assert ends is not None
    assert not any(segments_cross(line, q, wall[0], wall[1]) for q in ends)
    assert clearance(np.array(ends)).min() >= OPENING_MARGIN_MM
    high = np.array([[x, -1.0], [x, 20.0]])  # nothing gets past this one: no pass, the caller lays the plain one
    assert pass_ends(*args, walls=Segments(high[:1], high[1:])) is None


def test_a_pass_keeps_clear_of_a_pass_laid_before_that_its_float_would_graze():
    """A float laid before ends 0.1 mm beside the way to the plain exit: asked to keep clear, the exit keeps 0.3 mm off it."""
    import shapely

    from embroform.geometry2d import Segments
    from embroform.lacing.passes import OPENING_MARGIN_MM, PASS_CLEAR_MM, pass_ends

    line, args, clearance = _pass_on_a_straight_edge()
    plain = pass_ends(*args)
    x = 0.5 * (line[0] + plain[1][0])
    wall = np.array([[x, line[1] + 0.1], [x, line[1] + 3.0]])  # ends 0.1 mm beside the float to the plain exit
    walls = Segments(wall[:1], wall[1:])
    assert np.allclose(pass_ends(*args, walls=walls), plain)  # it crosses nothing
    ends = pass_ends(*args, walls=walls, wall_clear_mm=PASS_CLEAR_MM)
    assert ends is not None and not np.allclose(ends, plain)
    floats = [shapely.LineString([line, q]) for q in ends]
    assert min(f.distance(shapely.LineString(wall)) for f in floats) >= PASS_CLEAR_MM - 1e-9
    assert clearance(np.array(ends)).min() >= OPENING_MARGIN_MM
    # the test of nearness: crossing, within the distance, or farther
    assert walls.near(np.array([x - 1.0, line[1] + 0.05]), np.array([[x + 1.0, line[1] + 0.05], [x + 1.0, line[1] - 1.0]]), 0.3).tolist() == [True, False]
    assert walls.near(np.array([x - 1.0, line[1] + 1.0]), np.array([[x + 1.0, line[1] + 1.0]]), 0.3).tolist() == [True]


def test_a_cut_shared_by_several_seatings_answers_as_a_fresh_one_does():
    """The seats, rooms and pass ends' rooms of one shared Cut, asked again after other seatings, equal a fresh Cut's."""
    from embroform.lacing.seating import Cut, pass_end_room

    xy = _notch(45.0)
    arc = _arc(xy)
    right = (xy[3] - xy[2]) / np.linalg.norm(xy[3] - xy[2])
    left = (xy[4] - xy[3]) / np.linalg.norm(xy[4] - xy[3])
    shared = Cut(xy)
    asked = []
    for before, after in ((3.0, 5.0), (2.0, 6.0), (3.0, 3.5), (3.0, 5.0), (1.0, 7.0), (3.0, 4.0), (2.0, 6.0)):
        pts = np.array([xy[3] - before * right, xy[3] + after * left])
        s = np.array([arc[3] - before, arc[3] + after])
        tan = np.array([right, left])
        asked.append((seat_tunnels(xy, s, pts, tan, TP, cut=shared), seat_tunnels(xy, s, pts, tan, TP)))
    for (mine, fresh) in asked:
        for x, y in zip(mine, fresh, strict=True):
            assert np.array_equal(x, y)
        c, t, _ = mine
        assert np.array_equal(pass_end_room(xy, c, t, TP, cut=shared), pass_end_room(xy, c, t, TP))
    assert not all(np.array_equal(asked[0][0][0], a[0][0]) for a in asked)  # the seatings differ


def test_a_cut_keeps_the_footprint_and_pass_tests_per_set_of_neighbours():
    """The same seats tested beside a neighbour far off, then near, then far again: each answer is the test's own."""
    from embroform.lacing.seating import Cut, _footprints_meet, _passes_blocked

    cut = Cut(np.array([[-50.0, -50.0], [50.0, -50.0], [50.0, 50.0], [-50.0, 50.0]]))
    c = np.stack([np.linspace(0.0, 10.0, 21), np.zeros(21)], axis=1)
    t = np.tile([1.0, 0.0], (21, 1))
    answers = []
    for x in (40.0, 6.0, 40.0, 3.0, 6.0):
        oc, ot = np.array([[x, 0.0]]), np.array([[0.0, 1.0]])
        meet, blocked = cut.meet(c, t, oc, ot, TP), cut.blocked(c, t, oc, ot, TP)
        assert np.array_equal(meet, _footprints_meet(c, t, oc, ot, TP))
        assert np.array_equal(blocked, _passes_blocked(c, t, oc, ot, TP))
        answers.append((meet.sum(), blocked.sum()))
    assert answers[0] == (0, 0) and answers[1][0] > 0 and answers[3] != answers[1]


def test_a_cut_keeps_a_seats_room_only_where_it_depends_on_the_seat_alone():
    """A seat far off the sheet is measured to the segments near all the seats asked with it, so its room is not kept."""
    from embroform.lacing.seating import Cut, _room

    xy = _spike(60.0)
    cut = Cut(xy)
    near, far = np.array([[20.0, xy[1][1] * 0.5]]), np.array([[-12.0, 0.0]])
    t = np.array([[1.0, 0.0]])
    both = np.vstack([near, far])
    got = cut.rooms(both, np.vstack([t, t]), TP)
    assert np.array_equal(got, _room(both, np.vstack([t, t]), cut.index, cut.poly, TP)[0])
    alone = cut.rooms(far, t, TP)
    assert np.array_equal(alone, _room(far, t, cut.index, cut.poly, TP)[0])
    assert alone[0] != got[1]
    assert np.array_equal(cut.rooms(near, t, TP), _room(near, t, cut.index, cut.poly, TP)[0])


def test_two_tunnels_round_a_concave_corner_move_until_their_passes_part():
    """Each 3.5 mm from the apex of a right-angled notch: 7 mm apart along the cut but 4.95 mm across.

    Every end of the one tunnel's pass then lies beyond the other, so
    whichever is laid first, the second has no pass that crosses none of
    its floats; the seating moves one of them until both orders work.
    """
    from embroform.lacing.passes import OPENING_MARGIN_MM
    from embroform.lacing.seating import holds_tie_in

    xy = _notch(45.0)
    arc = _arc(xy)
    right = (xy[3] - xy[2]) / np.linalg.norm(xy[3] - xy[2])
    left = (xy[4] - xy[3]) / np.linalg.norm(xy[4] - xy[3])
    pts = np.array([xy[3] - 3.5 * right, xy[3] + 3.5 * left])
    s = np.array([arc[3] - 3.5, arc[3] + 3.5])
    tan = np.array([right, left])
    c0, t0, _ = seat_tunnels(xy, s, pts, tan, TP, open_ends=False)
    assert not _passes_part(0, 1, c0, t0, _clearance(xy), TP.geometry)
    c, t, room = seat_tunnels(xy, s, pts, tan, TP)
    assert _passes_part(0, 1, c, t, _clearance(xy), TP.geometry)
    assert holds_tie_in(room, TP).all()
    assert min(_ends_room_of(xy, c, t)) >= OPENING_MARGIN_MM
    assert max(_on_contour(xy, q) for q in c) < 1e-9
    assert np.linalg.norm(c - c0, axis=1).max() <= 2 * TP.seat_shift_mm


@pytest.mark.parametrize(("apart", "part"), [(7.0, True), (6.0, False)])
def test_two_tunnels_on_a_straight_edge_have_passes_that_part_at_the_merge_points_spacing(apart, part):
    """7 mm apart (the spacing rule) each pass's end fits between the two; 6 mm apart it lies in the other's skirt box."""
    xy = np.array([[0.0, 0.0], [60.0, 0.0], [60.0, 20.0], [0.0, 20.0]])
    pts = np.array([[30.0, 20.0], [30.0 - apart, 20.0]])
    tan = np.array([[-1.0, 0.0], [-1.0, 0.0]])
    assert _passes_part(0, 1, pts, tan, _clearance(xy), TP.geometry) is part
