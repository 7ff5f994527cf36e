"""The areas' order that laces best: of the orders tried, the one whose route crosses itself least.

The areas stage anneals the order of the lacing areas on the length of the
straight connections between them (the paper's cost). A second order is
annealed with each connection also paying ``params.areas.crossing_cost_mm``
for every rung of an area that it crosses (:func:`embroform.lacing.areas.lacing_areas`).
Neither is a faithful guess of the route: a transit runs round the hull, not
straight. So both are routed and the order kept is the one whose lacing has
fewer crossings (then fewer inside areas, then the shorter string); its
route is handed on to the route stage.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from .. import procpool
from ..params import Params
from ..progress import NEVER, CancelToken, Progress, no_progress
from .areas import LacingAreas, lacing_areas
from .points import MergeSets
from .route import BETWEEN_AREAS, Route, route


@dataclass(frozen=True)
class OrderTrial:
    """One order tried: its price per rung crossed and what its route gave."""

    crossing_cost_mm: float
    crossings: int
    crossings_in_areas: int
    lacing_length_mm: float

    def key(self) -> tuple[int, int, float]:
        return self.crossings, self.crossings_in_areas, self.lacing_length_mm


def areas_by_route(
    merge_sets: MergeSets,
    layout,
    params: Params,
    seed: int = 0,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
) -> tuple[LacingAreas, Route, tuple[OrderTrial, ...]]:
    """The lacing areas in the order whose route crosses itself least, that route, and every trial.

    The orders are annealed and routed in ``params.layout.workers`` processes
    (0: :func:`embroform.procpool.default_workers`), one order each; progress
    is reported as stage ``"areas"``. An order that comes out the same as one
    tried before it is not listed again.
    """
    prices = (0.0, params.areas.crossing_cost_mm) if params.areas.crossing_cost_mm else (0.0,)
    workers = min(len(prices), params.layout.workers or procpool.default_workers())
    trial = partial(_routed_order, merge_sets, layout, params, seed)
    progress("areas", 0.0, f"{len(prices)} orders of the areas, annealed and routed")
    if workers <= 1:
        done = []
        for k, price in enumerate(prices):
            cancel.check()
            done.append(trial(price, cancel))
            progress("areas", (k + 1) / len(prices), f"order {k + 1}/{len(prices)} routed")
    else:
        def routed(n: int, total: int) -> None:
            progress("areas", n / total, f"order {n}/{total} routed")

        with procpool.ProcessPool(trial, workers, name="embroform-areas") as pool:
            done = pool.map(prices, cancel=cancel, on_result=routed)
    best: tuple[tuple, LacingAreas, Route] | None = None
    trials: list[OrderTrial] = []
    seen: list[LacingAreas] = []
    for price, (la, rt) in zip(prices, done, strict=True):
        if any(_same_order(la, o) for o in seen):
            continue
        seen.append(la)
        t = OrderTrial(price, rt.lacing_crossings, sum(r != BETWEEN_AREAS for r in rt.crossing_reason), rt.lacing_length_mm)
        trials.append(t)
        if best is None or t.key() < best[0]:
            best = (t.key(), la, rt)
    assert best is not None
    return best[1], best[2], tuple(trials)


def _routed_order(merge_sets: MergeSets, layout, params: Params, seed: int, price: float, cancel: CancelToken = NEVER):
    """The areas annealed with ``price`` per rung a connection crosses, and their route."""
    la = lacing_areas(merge_sets, layout, params, seed=seed, cancel=cancel, crossing_cost_mm=price)
    return la, route(la, merge_sets, layout, params, cancel=cancel)


def _same_order(a: LacingAreas, b: LacingAreas) -> bool:
    """Whether two results of the same areas visit them in the same order, entries and directions."""
    return bool(
        np.array_equal(a.order, b.order)
        and np.array_equal(a.entry, b.entry)
        and np.array_equal(a.area_direction, b.area_direction)
    )
