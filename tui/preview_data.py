"""Shapes for the job screen's preview, read from a job's stage results.

The pipeline saves each stage's result in the job folder
(:func:`embroform.results.save_result`). This module picks the furthest stage
it can draw and turns it into :class:`~tui.braille.Shape` layers:

- ``route`` (with the layout under it): the lacing polyline;
- ``layout`` + ``points``: the merged contour and the merge points;
- ``flat_patches``: the flattened patches' outlines side by side (before the
  layout exists).

Stage types are imported lazily, so a build without a stage simply draws
less. Nothing here imports Textual.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .braille import Shape

LAYER_NAMES = ("patches", "contour", "merge points", "route")
"""Legend of the layer indices (higher layers win a shared cell)."""
PATCHES, CONTOUR, MERGE_POINTS, ROUTE = range(4)


@dataclass(frozen=True)
class Preview:
    """What to draw and what it shows.

    Attributes
    ----------
    shapes : tuple of Shape
    stage : str
        The furthest stage drawn (``""`` when nothing could be drawn).
    note : str
        A line for the operator (what is drawn, or why nothing is).
    """

    shapes: tuple[Shape, ...]
    stage: str
    note: str


def _load(folder: Path, module: str, cls: str, name: str) -> Any | None:
    if not (folder / f"{name}.json").exists():
        return None
    try:
        kind = getattr(importlib.import_module(f"embroform.{module}"), cls)
        from embroform.results import load_result

        return load_result(kind, folder, name)
    except (ImportError, AttributeError, TypeError, ValueError, KeyError, OSError):
        return None


def _arrays(value: Any) -> list[np.ndarray]:
    """Every (n, 2) float array found in ``value`` (a result or a field of one)."""
    if isinstance(value, np.ndarray):
        return [value] if value.ndim == 2 and value.shape[1] == 2 and value.dtype.kind == "f" else []
    if isinstance(value, (list, tuple)):
        return [a for v in value for a in _arrays(v)]
    return []


def flat_patch_shapes(flat: Any, gap: float = 0.1) -> list[Shape]:
    """Outlines of flattened patches, placed in a row with a gap.

    Parameters
    ----------
    flat : FlatPatches
        Each patch has ``uv`` (p, 2) float and ``boundary`` (b,) int.
    gap : float
        Space between patches as a fraction of the largest patch's width.
    """
    outlines = [np.asarray(p.uv, float)[np.asarray(p.boundary, int)] for p in flat.patches]
    outlines = [o for o in outlines if len(o) >= 2]
    if not outlines:
        return []
    widest = max(float(np.ptp(o[:, 0])) for o in outlines) or 1.0
    shapes, x = [], 0.0
    for o in outlines:
        o = o - o.min(axis=0)
        shapes.append(Shape(o + np.array([x, 0.0]), closed=True, layer=PATCHES))
        x += float(o[:, 0].max()) + gap * widest
    return shapes


def _first(obj: Any, *names: str) -> list[np.ndarray]:
    for name in names:
        found = _arrays(getattr(obj, name, None))
        if found:
            return found
    return []


def layout_shapes(layout: Any, merge: Any = None, route: Any = None) -> list[Shape]:
    """Contour, merge points and route of the later stages, as far as they exist.

    Reads ``Layout.contour_mm`` ((c, 2) float, mm), ``MergeSets.point_xy``
    ((p, 2) float) and ``Route.lacing_xy`` ((k, 2) float, the lacing polyline),
    with ``contour`` / ``points`` / ``polyline`` accepted for other result shapes.
    """
    shapes: list[Shape] = []
    for arr in _first(layout, "contour_mm", "contour"):
        shapes.append(Shape(arr, closed=True, layer=CONTOUR))
    if merge is not None:
        pts = _first(merge, "point_xy", "points")
        if pts:
            shapes.append(Shape(np.concatenate(pts), kind="points", layer=MERGE_POINTS))
    if route is not None:
        for arr in _first(route, "lacing_xy", "polyline"):
            shapes.append(Shape(arr, layer=ROUTE))
    return shapes


def job_preview(folder: Path | None) -> Preview:
    """The preview of the furthest drawable stage in ``folder``."""
    if folder is None or not Path(folder).is_dir():
        return Preview((), "", "No pictures yet: the job has not been computed.")
    folder = Path(folder)
    layout = _load(folder, "layout", "Layout", "layout")
    if layout is not None:
        merge = _load(folder, "points", "MergeSets", "merge_sets")
        route = _load(folder, "route", "Route", "route")
        shapes = layout_shapes(layout, merge, route)
        if shapes:
            stage = "route" if route is not None else "points" if merge is not None else "layout"
            return Preview(tuple(shapes), stage, f"Stage '{stage}' (mm).")
    flat = _load(folder, "flatten", "FlatPatches", "flat_patches")
    if flat is not None:
        shapes = flat_patch_shapes(flat)
        if shapes:
            return Preview(tuple(shapes), "flatten", f"{len(shapes)} flattened patches (before layout).")
    return Preview((), "", "No stage picture to draw in this job's folder yet.")
