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

import numpy as np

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

    Progress is reported as stage ``"areas"``; an order that comes out the
    same as one tried already is not routed again.
    """
    prices = (0.0, params.areas.crossing_cost_mm) if params.areas.crossing_cost_mm else (0.0,)
    best: tuple[tuple, LacingAreas, Route] | None = None
    trials: list[OrderTrial] = []
    seen: list[LacingAreas] = []
    for k, price in enumerate(prices):
        def part(stage: str, fraction: float, message: str = "", k: int = k) -> None:
            progress("areas", (k + fraction) / len(prices), message)

        la = lacing_areas(merge_sets, layout, params, seed=seed, progress=part, cancel=cancel, crossing_cost_mm=price)
        if any(_same_order(la, o) for o in seen):
            continue
        seen.append(la)
        rt = route(la, merge_sets, layout, params, progress=part, cancel=cancel)
        trial = OrderTrial(
            price, rt.lacing_crossings, sum(r != BETWEEN_AREAS for r in rt.crossing_reason), rt.lacing_length_mm
        )
        trials.append(trial)
        if best is None or trial.key() < best[0]:
            best = (trial.key(), la, rt)
    assert best is not None
    return best[1], best[2], tuple(trials)


def _same_order(a: LacingAreas, b: LacingAreas) -> bool:
    """Whether two results of the same areas visit them in the same order, entries and directions."""
    return bool(
        np.array_equal(a.order, b.order)
        and np.array_equal(a.entry, b.entry)
        and np.array_equal(a.area_direction, b.area_direction)
    )
