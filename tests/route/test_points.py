"""Merge point sets: exact matching through shared 3D vertices, the selection rules, the presets."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.lacing.points import (
    KIND_CORNER,
    KIND_CURVATURE,
    PointsError,
    _crowding_rank,
    _Set,
    merge_points,
    seam_closure,
    turning_angles,
)
from embroform.lacing.seating import holds_tie_in
from embroform.params import CRITERIA, Params
from embroform.results import load_result, save_result
from tests.route.layouts import cube_case, cylinder_case


@pytest.fixture(scope="module")
def cube():
    return cube_case()


@pytest.fixture(scope="module")
def cyl():
    return cylinder_case()


def test_turning_angles_of_a_square_window_three() -> None:
    # a square with 3 edges per side: only the windows across a corner turn (by 90 degrees)
    side = np.linspace(0, 1, 4)[:-1]
    sq = np.concatenate([np.c_[side, 0 * side], np.c_[1 + 0 * side, side], np.c_[1 - side, 1 + 0 * side], np.c_[0 * side, 1 - side]])
    ang = turning_angles(sq, 3)
    assert np.isclose(ang.max(), np.pi / 2)
    assert np.count_nonzero(np.isclose(ang, np.pi / 2)) == 8  # two windows per corner
    assert np.count_nonzero(np.isclose(ang, 0.0)) == 4


@pytest.mark.parametrize("name", ["cube", "cyl"])
def test_every_set_is_one_3d_point_on_two_or_more_patches(name, cube, cyl) -> None:
    case = {"cube": cube, "cyl": cyl}[name]
    ms = merge_points(case.layout, case.graph, case.mesh, Params())
    assert ms.n_sets > 0
    for s in range(ms.n_sets):
        idx = ms.members(s)
        assert len(idx) >= 2
        # all copies are the same 3D point, on different patches
        assert np.allclose(ms.point_xyz[idx], ms.point_xyz[idx[0]], atol=1e-9)
        assert len(set(ms.point_patch[idx].tolist())) == len(idx)
        # and distinct places on the fabric, at least min_gap apart
        d = np.linalg.norm(ms.point_xy[idx][:, None] - ms.point_xy[idx][None], axis=2)
        assert d[np.triu_indices(len(idx), 1)].min() >= ms.min_gap_mm - 1e-9
    # every point lies on the contour edge it names
    c = case.layout.contour_mm
    a, b = c[ms.point_edge], c[(ms.point_edge + 1) % len(c)]
    assert np.allclose(a + ms.point_t[:, None] * (b - a), ms.point_xy)
    # points are numbered in contour order, sets by first appearance
    assert np.all(np.diff(ms.point_arc) >= 0)
    first = [int(np.flatnonzero(ms.point_set == s)[0]) for s in range(ms.n_sets)]
    assert first == sorted(first)


def test_points_follow_the_3d_map(cube) -> None:
    """A seam point's 3D position maps back, through the patch's rigid motion, onto its 2D copy."""
    ms = merge_points(cube.layout, cube.graph, cube.mesh, Params())
    lay = cube.layout
    for i in range(ms.n_points):
        p = int(ms.point_patch[i])
        fp = cube.flat.patches[p]
        # barycentric along the contour edge: same t in uv
        e = int(ms.point_edge[i])
        va, vb = lay.contour_vertex[e], lay.contour_vertex[(e + 1) % len(lay.contour_vertex)]
        la, lb = (int(np.flatnonzero(fp.vertices == v)[0]) for v in (va, vb))
        uv = (1 - ms.point_t[i]) * fp.uv[la] + ms.point_t[i] * fp.uv[lb]
        assert np.allclose(lay.place(p, uv[None])[0], ms.point_xy[i], atol=1e-6)
        xyz = (1 - ms.point_t[i]) * cube.mesh.vertices[va] + ms.point_t[i] * cube.mesh.vertices[vb]
        assert np.allclose(xyz, ms.point_xyz[i], atol=1e-9)


def test_three_point_corners_are_always_kept(cyl) -> None:
    # even with a huge crowding distance, corners with three distinct copies stay
    params = Params().replace(points={"min_spacing_mm": 500.0, "max_spacing_mm": None})
    ms = merge_points(cyl.layout, cyl.graph, cyl.mesh, params)
    corner_sets = [s for s in range(ms.n_sets) if ms.set_kind[s] == KIND_CORNER and len(ms.members(s)) >= 3]
    assert len(corner_sets) >= 2
    assert ms.dropped_crowded > 0


def test_three_point_corners_claim_room_before_two_point_corners() -> None:
    # both kinds of corner score infinity; before, the two-copy corner with the lower vertex number
    # claimed the room first and the protected corner's tunnels landed on its tunnels (knight, 2.3 mm apart)
    copies2 = [(0, 0.5, 0), (4, 0.5, 1)]
    copies3 = [(1, 0.5, 0), (5, 0.5, 1), (9, 0.5, 2)]
    two = _Set(KIND_CORNER, -1, float("nan"), 3, float("inf"), copies2)
    three = _Set(KIND_CORNER, -1, float("nan"), 7, float("inf"), copies3)
    curv = _Set(KIND_CURVATURE, 2, 0.4, -1, 3.0, copies2)
    assert sorted([curv, two, three], key=_crowding_rank) == [three, two, curv]


def test_spacing_closes_every_gap_to_20_mm(cyl, cube) -> None:
    for case in (cyl, cube):
        ms = merge_points(case.layout, case.graph, case.mesh, Params())
        assert ms.long_gaps == 0
        assert ms.max_gap_mm <= 20.0 + 1e-6
        # independent check along each boundary copy: neighbours on the contour at most 20 mm apart
        for b in np.unique(ms.point_boundary[ms.point_boundary >= 0]):
            for p in np.unique(ms.point_patch[ms.point_boundary == b]):
                sel = np.flatnonzero((ms.point_boundary == b) & (ms.point_patch == p))
                sel = sel[np.argsort(ms.point_param[sel])]
                total = float(np.linalg.norm(np.diff(case.layout.contour_mm, axis=0, append=case.layout.contour_mm[:1]), axis=1).sum())
                lo, hi = ms.glued_lo[b], ms.glued_hi[b]
                for i, j in zip(sel[:-1], sel[1:], strict=True):
                    if not np.isnan(lo) and ms.point_param[i] <= lo and ms.point_param[j] >= hi:
                        continue  # the glued span lies between them
                    gap = abs(ms.point_arc[j] - ms.point_arc[i])
                    assert min(gap, total - gap) <= 20.0 + 1e-6


def test_presets_give_increasing_counts(cyl) -> None:
    counts = [
        merge_points(cyl.layout, cyl.graph, cyl.mesh, Params().replace(points=CRITERIA[k])).n_points
        for k in ("top10", "top10-20mm", "top10-10mm")
    ]
    assert counts[0] < counts[1] < counts[2]


def test_seam_closure_counts_unlaced_sets(cube) -> None:
    ms = merge_points(cube.layout, cube.graph, cube.mesh, Params())
    laced, total, _ = seam_closure(ms, np.ones(ms.n_sets, bool))
    assert total == pytest.approx(sum(b.length for b in cube.graph.boundaries) * cube.layout.scale_mm_per_unit)
    assert laced == pytest.approx(total)
    some = np.ones(ms.n_sets, bool)
    some[np.flatnonzero(ms.set_boundary >= 0)[0]] = False
    assert seam_closure(ms, some)[0] < total - 1.0


def test_round_trip(tmp_path, cyl) -> None:
    ms = merge_points(cyl.layout, cyl.graph, cyl.mesh, Params())
    save_result(ms, tmp_path, "merge_sets")
    back = load_result(type(ms), tmp_path, "merge_sets")
    assert np.array_equal(back.point_xy, ms.point_xy) and back.n_sets == ms.n_sets


def test_mismatched_layout_is_refused(cube, cyl) -> None:
    with pytest.raises(PointsError, match="not on any boundary"):
        merge_points(cube.layout, cyl.graph, cube.mesh, Params())


def test_a_set_on_a_spike_gets_tunnels_that_hold_their_tie_ins_or_none(cube, monkeypatch) -> None:
    """Seats within 3 mm of a chosen point hold no tie-in (a spike there): its set moves off it or goes.

    Either way no tunnel stays on the spike, and the seams stay laced within
    the max spacing. On the cube with 40 mm spacing, some sets have neighbours
    close enough to be dropped and some have to move.
    """
    import embroform.lacing.points as points
    from embroform.lacing.seating import holds_tie_in, seat_tunnels

    params = Params().replace(points={"max_spacing_mm": 40.0})
    base = merge_points(cube.layout, cube.graph, cube.mesh, params)
    spike_r = 3.0
    outcomes = set()
    for s in range(base.n_sets):
        if base.set_kind[s] == KIND_CORNER:
            continue
        spike = base.point_xy[base.members(s)[0]]

        def on_spike(c, spike=spike):
            return np.linalg.norm(np.reshape(c, (-1, 2)) - spike, axis=1) < spike_r

        def seat(*a, **k):
            c, t, r = seat_tunnels(*a, **k)
            return c, t, np.where(on_spike(c), 0.0, r)

        monkeypatch.setattr(points, "seat_tunnels", seat)
        ms = merge_points(cube.layout, cube.graph, cube.mesh, params)
        assert not on_spike(ms.tunnel_xy).any()
        assert holds_tie_in(ms.seat_room_mm, params.tunnel).all()
        laced, total, max_gap = seam_closure(ms, np.ones(ms.n_sets, dtype=bool))
        assert laced == pytest.approx(total) and max_gap <= 40.0 + 1e-6
        assert (ms.dropped_shallow, ms.moved_shallow) in ((1, 0), (0, 1))
        assert ms.n_sets == base.n_sets - ms.dropped_shallow
        outcomes.add("dropped" if ms.dropped_shallow else "moved")
    assert outcomes == {"dropped", "moved"}


def _ends_on_sheet_near(monkeypatch, spot: np.ndarray, radius: float):
    """Make every tunnel seated within ``radius`` of ``spot`` have its pass ends on the sheet (a slit's closed end there)."""
    import embroform.lacing.points as points

    def near(c):
        return np.linalg.norm(np.reshape(c, (-1, 2)) - spot, axis=1) < radius

    def ends(contour, centre, tangent, tp, which=None, cut=None):
        c = np.reshape(centre, (-1, 2))
        c = c if which is None else c[np.asarray(which)]
        return np.where(near(c), -np.inf, 1.0)

    monkeypatch.setattr(points, "pass_end_room", ends)
    return near


def test_a_seam_set_whose_pass_ends_lie_on_the_sheet_moves_off_or_goes(cube, monkeypatch) -> None:
    """No seat within 3 mm of a chosen point has its pass ends off the sheet: its set moves along the seam or goes.

    Its tie-ins hold, so it counts as ``ends_on_sheet``, not ``shallow``; no
    tunnel stays there and the seams stay laced within the max spacing.
    """
    params = Params().replace(points={"max_spacing_mm": 40.0})
    base = merge_points(cube.layout, cube.graph, cube.mesh, params)
    outcomes = set()
    for s in range(base.n_sets):
        if base.set_kind[s] == KIND_CORNER:
            continue
        near = _ends_on_sheet_near(monkeypatch, base.point_xy[base.members(s)[0]], 3.0)
        ms = merge_points(cube.layout, cube.graph, cube.mesh, params)
        assert not near(ms.tunnel_xy).any()
        laced, total, max_gap = seam_closure(ms, np.ones(ms.n_sets, dtype=bool))
        assert laced == pytest.approx(total) and max_gap <= 40.0 + 1e-6
        assert (ms.dropped_shallow, ms.moved_shallow) == (0, 0)
        assert (ms.dropped_ends_on_sheet, ms.moved_ends_on_sheet) in ((1, 0), (0, 1))
        assert ms.n_sets == base.n_sets - ms.dropped_ends_on_sheet
        outcomes.add("dropped" if ms.dropped_ends_on_sheet else "moved")
    assert outcomes == {"dropped", "moved"}


def test_a_corner_copy_whose_pass_ends_lie_on_the_sheet_is_left_out_or_its_set_goes(cube, monkeypatch) -> None:
    """A corner copy at a slit's closed end: a corner of three copies leaves it out, one of two goes as a whole.

    Either only where every copy left out (or, for a whole set, every copy)
    has merge points within the max spacing on both sides along the contour.
    """
    params = Params().replace(points={"max_spacing_mm": 40.0})
    base = merge_points(cube.layout, cube.graph, cube.mesh, params)
    corners = [s for s in range(base.n_sets) if base.set_kind[s] == KIND_CORNER]
    assert corners
    seen = set()
    for s in corners:
        idx = base.members(s)
        near = _ends_on_sheet_near(monkeypatch, base.point_xy[idx[0]], 1.0)
        ms = merge_points(cube.layout, cube.graph, cube.mesh, params)
        if len(idx) >= 3:
            assert (ms.corner_copies_dropped, ms.corner_sets_dropped) in ((1, 0), (0, 0))
        else:
            assert (ms.corner_copies_dropped, ms.corner_sets_dropped) in ((0, 1), (0, 0))
        if ms.corner_copies_dropped or ms.corner_sets_dropped:
            assert not near(ms.tunnel_xy).any()
            seen.add(len(idx) >= 3)
        assert ms.n_sets == base.n_sets - ms.corner_sets_dropped
    assert False in seen  # a two-copy corner of the cube goes as a whole


def test_a_corner_copy_without_a_merge_point_near_on_one_side_is_left_out_with_a_stand_in(cube, monkeypatch) -> None:
    """A three-copy corner copy with no good seat, whose neighbour along the contour is beyond the max spacing, still goes.

    The seam on that side gets a spacing set near the corner whose tunnels
    hold, so no tunnel stays at the spot and the seams stay laced within the
    max spacing; on the cube at 20 mm one corner needs such a stand-in.
    """
    params = Params().replace(points={"max_spacing_mm": 20.0})
    base = merge_points(cube.layout, cube.graph, cube.mesh, params)
    stand_ins = 0
    for s in [s for s in range(base.n_sets) if base.set_kind[s] == KIND_CORNER and len(base.members(s)) >= 3]:
        near = _ends_on_sheet_near(monkeypatch, base.point_xy[base.members(s)[0]], 4.0)
        ms = merge_points(cube.layout, cube.graph, cube.mesh, params)
        assert (ms.corner_copies_dropped, ms.corner_sets_dropped) == (1, 0)
        assert not near(ms.tunnel_xy).any()
        laced, total, max_gap = seam_closure(ms, np.ones(ms.n_sets, dtype=bool))
        assert laced == pytest.approx(total) and max_gap <= 20.0 + 1e-6
        assert holds_tie_in(ms.seat_room_mm[~near(ms.seat_xy)], params.tunnel).all()
        stand_ins += ms.n_sets - base.n_sets
        assert ms.added_spacing - base.added_spacing == ms.n_sets - base.n_sets
    assert stand_ins == 1
