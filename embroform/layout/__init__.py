"""Stage 4, the layout: one connected, non-overlapping 2D piece of all patches that fits the hoop.

:mod:`.stage` runs it (trees, annealing, repair, hoop fit);
:mod:`.anneal` and :mod:`.kernel` are the simulated annealing, :mod:`.geometry`
the rigid placements and distance fields, :mod:`.lacing` the lacing term of the
objective, :mod:`.contour` the exact checks and the merged contour, and
:mod:`.split` the cutting of a patch that cannot be placed, and :mod:`.remedies`
the layouts that cut patches (to pack, and for the lacing).
"""

from .remedies import lacing_split, layout_with_splits
from .stage import (
    Layout,
    Prepared,
    UnpackableError,
    draw_layout,
    draw_trees,
    finish,
    fit_scale,
    layout,
    prepare,
    weighted_spanning_tree,
)

__all__ = [
    "Layout",
    "Prepared",
    "UnpackableError",
    "draw_layout",
    "draw_trees",
    "finish",
    "fit_scale",
    "lacing_split",
    "layout",
    "layout_with_splits",
    "prepare",
    "weighted_spanning_tree",
]
