"""Lacing areas: zipping the contour word, the merge through corners, and the annealed order."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from embroform.errors import Cancelled, ParamsError
from embroform.lacing.areas import anneal_order, exact_order, lacing_areas
from embroform.lacing.points import MergeSets, merge_points
from embroform.params import Params
from embroform.progress import CancelToken
from embroform.results import load_result, save_result
from tests.route.layouts import cube_case, cylinder_case


def word_sets(word: list[int]) -> MergeSets:
    """A MergeSets whose contour word is ``word`` (points on a circle)."""
    n = len(word)
    ang = 2 * np.pi * np.arange(n) / n
    xy = 100 * np.c_[np.cos(ang), np.sin(ang)]
    tan = np.c_[-np.sin(ang), np.cos(ang)]
    z = np.zeros
    s = max(word) + 1
    return MergeSets(
        point_xy=xy, point_set=np.array(word), point_edge=np.arange(n), point_t=z(n), point_arc=np.arange(n, dtype=float),
        point_patch=z(n, int), point_boundary=np.full(n, -1), point_param=np.full(n, np.nan), point_tangent=tan,
        point_normal=np.c_[tan[:, 1], -tan[:, 0]], point_chain_dir=z(n, int), set_kind=z(s, int), set_boundary=np.full(s, -1),
        set_param=np.full(s, np.nan), set_vertex=np.full(s, -1), set_score=z(s), near_boundary=z(0, int), near_param=z(0),
        candidates=0, dropped_close=0, dropped_crowded=0, added_spacing=0, long_gaps=0, max_gap_mm=0.0, min_spacing_mm=7.0,
        min_gap_mm=4.0, point_xyz=z((n, 3)), chain_offset=z(1, int), chain_arclen_mm=z(0), chain_loop=z(0, bool),
        glued_lo=z(0), glued_hi=z(0), end_set=z((0, 2), int),
    )


def visited_once(la, n: int) -> bool:
    return sorted(la.visit_point.tolist()) == list(range(n))


def test_nested_word_is_one_area() -> None:
    la = lacing_areas(word_sets([0, 1, 2, 2, 1, 0]), None, Params())
    assert la.n_areas == 1 and la.area_sets.tolist() == [3]
    assert visited_once(la, 6) and len(la.unassigned) == 0
    # the zig-zag from the apex outward pairs 2-2, 1-1, 0-0
    seq = la.sequence(0, 0)
    assert [p for p, _ in seq] == [2, 3, 1, 4, 0, 5]
    # backward side runs against the contour, forward side with it
    assert [s for _, s in seq] == [-1, 1, -1, 1, -1, 1]
    # entering from the far end reverses the order and every direction
    rev = la.sequence(0, 3)
    assert [p for p, _ in rev] == [5, 0, 4, 1, 3, 2]
    assert [s for _, s in rev] == [-1, 1, -1, 1, -1, 1]


def test_tracing_continues_past_a_three_point_corner() -> None:
    # corner c=0 with three branches a=1, b=2, d=3, each ending in an apex
    word = [0, 1, 1, 0, 2, 2, 0, 3, 3]
    la = lacing_areas(word_sets(word), None, Params())
    assert visited_once(la, len(word))
    assert len(la.unassigned) == 0
    assert la.area_sets.sum() == 5  # a, c (first join), b, c (third copy), d


def test_an_unzippable_word_reports_its_sets() -> None:
    ms = word_sets([0, 1, 0, 1])
    la = lacing_areas(ms, None, Params())
    assert la.n_areas == 0
    assert la.unassigned.tolist() == [0, 1]
    assert np.allclose(la.unassigned_xy, ms.point_xy[[0, 1]])


def test_annealing_matches_exact_enumeration_up_to_7_areas() -> None:
    """SA (the paper's schedule) against the exact optimum over every order, for 2..7 areas.

    Over 30 random instances (fixed seeds) the annealing must find the exact optimum in at
    least 90 % of them and never be more than 10 % above it (measured: 116 of 120 exact, worst
    +4.3 %, on a wider sample).
    """
    p = Params().areas
    exact = gaps = 0
    worst = 0.0
    for n in (2, 3, 4, 5, 6, 7):
        for seed in range(5):
            rng = np.random.default_rng(100 * n + seed)
            starts, ends = rng.uniform(0, 200, (n, 4, 2)), rng.uniform(0, 200, (n, 4, 2))
            cost = np.linalg.norm(ends[:, None, :, None] - starts[None, :, None, :], axis=-1)
            for i in range(n):
                cost[i, i] = np.inf
            allowed = np.ones((n, 4), bool)
            order, entry, _, total, _ = anneal_order(cost, allowed, np.arange(n), p.anneal_t0, p.anneal_cooling, p.anneal_max_iter, seed)
            _, _, best = exact_order(cost, allowed)
            assert sorted(order.tolist()) == list(range(n))
            recomputed = sum(cost[a, b, entry[a], entry[b]] for a, b in zip(order[:-1], order[1:], strict=True))
            assert recomputed == pytest.approx(total)
            assert total >= best - 1e-9
            exact += total <= best + 1e-9
            gaps += 1
            worst = max(worst, total / best - 1)
    assert exact >= 0.9 * gaps, f"exact optimum in {exact} of {gaps}"
    assert worst <= 0.10


def test_annealing_respects_allowed_entries() -> None:
    rng = np.random.default_rng(5)
    n = 5
    cost = rng.uniform(1, 10, (n, n, 4, 4))
    allowed = np.zeros((n, 4), bool)
    allowed[:, 2] = True
    order, entry, flips, total, _ = anneal_order(cost, allowed, np.zeros(n, int), 1.0, 0.99, 500, 0)
    assert set(entry.tolist()) <= {2, 0}  # 0 only if the single group was flipped
    assert len(set(entry.tolist())) == 1


@pytest.mark.parametrize("make", [cube_case, cylinder_case])
def test_real_layouts_zip_completely(make) -> None:
    case = make()
    ms = merge_points(case.layout, case.graph, case.mesh, Params())
    la = lacing_areas(ms, case.layout, Params(), seed=3)
    assert visited_once(la, ms.n_points)
    assert len(la.unassigned) == 0
    assert la.direction_conflicts == 0
    assert sorted(la.order.tolist()) == list(range(la.n_areas))


def test_seeded_and_saveable(tmp_path) -> None:
    case = cylinder_case()
    ms = merge_points(case.layout, case.graph, case.mesh, Params())
    a = lacing_areas(ms, case.layout, Params(), seed=7)
    b = lacing_areas(ms, case.layout, Params(), seed=7)
    assert np.array_equal(a.order, b.order) and np.array_equal(a.entry, b.entry)
    save_result(a, tmp_path, "lacing_areas")
    back = load_result(type(a), tmp_path, "lacing_areas")
    assert np.array_equal(back.visit_point, a.visit_point) and back.connect_length_mm == a.connect_length_mm


def test_cancel_is_honoured() -> None:
    tok = CancelToken()
    tok.cancel("stop")
    ms = word_sets([0, 1, 1, 0, 2, 2])
    with pytest.raises(Cancelled):
        lacing_areas(dataclasses.replace(ms), None, Params(), cancel=tok)


def test_a_negative_price_of_a_crossed_rung_is_refused() -> None:
    with pytest.raises(ParamsError) as err:
        Params().replace(areas={"crossing_cost_mm": -1.0})
    assert "areas.crossing_cost_mm" in err.value.message


@pytest.mark.parametrize("make", [cube_case, cylinder_case])
def test_the_two_orders_routed_in_two_processes_give_what_one_process_gives(make) -> None:
    from embroform.lacing.order import areas_by_route

    case = make()
    ms = merge_points(case.layout, case.graph, case.mesh, Params())
    one = areas_by_route(ms, case.layout, Params().replace(layout={"workers": 1}), seed=3)
    two = areas_by_route(ms, case.layout, Params().replace(layout={"workers": 2}), seed=3)
    assert one[2] == two[2]  # the same trials, in the same order
    assert np.array_equal(one[0].order, two[0].order) and np.array_equal(one[0].entry, two[0].entry)
    assert np.array_equal(one[1].lacing_xy, two[1].lacing_xy)
    tok = CancelToken()
    tok.cancel("stop")
    with pytest.raises(Cancelled):
        areas_by_route(ms, case.layout, Params().replace(layout={"workers": 2}), seed=3, cancel=tok)
