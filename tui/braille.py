"""Draw 2D shapes in mm as lines of Unicode braille text (any terminal).

A braille character is a 2 × 4 grid of dots, so a text cell holds eight
pixels; with the usual 1:2 cell aspect those dots are nearly square. The
rasteriser fits the drawing into ``cols × rows`` cells keeping its aspect
(y up, as in the pipeline's pictures), draws polylines with Bresenham lines
and marks points with a small plus of dots. It is a pure function of its
inputs; the dashboard's preview widget styles each cell by its highest layer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

BRAILLE_BASE = 0x2800
# Bit of each dot, indexed [row][column] inside one character cell.
_DOT_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))


@dataclass(frozen=True)
class Shape:
    """One thing to draw.

    Attributes
    ----------
    points : (n, 2) float
        Coordinates in mm (or any unit; the drawing is scaled to fit), y up.
    closed : bool
        Join the last point back to the first (a polygon's outline).
    kind : str
        ``"line"`` (a polyline through the points) or ``"points"`` (a marker
        at each point).
    layer : int
        Which layer drew it; a cell shows the highest layer among its dots.
    """

    points: np.ndarray
    closed: bool = False
    kind: str = "line"
    layer: int = 0


@dataclass(frozen=True)
class BrailleImage:
    """A rasterised drawing.

    Attributes
    ----------
    lines : tuple of str
        ``rows`` strings of ``cols`` characters each (``U+2800`` for empty cells).
    layers : (rows, cols) int
        The highest layer that set a dot in each cell; ``-1`` where empty.
    scale : float
        Dots per drawing unit (0 when there is nothing to draw).
    """

    lines: tuple[str, ...]
    layers: np.ndarray
    scale: float


def _line(grid: np.ndarray, owner: np.ndarray, layer: int, x0: int, y0: int, x1: int, y1: int) -> None:
    dx, dy = abs(x1 - x0), -abs(y1 - y0)
    sx, sy = (1 if x0 < x1 else -1), (1 if y0 < y1 else -1)
    err = dx + dy
    h, w = grid.shape
    while True:
        if 0 <= x0 < w and 0 <= y0 < h:
            grid[y0, x0] = True
            owner[y0, x0] = layer
        if x0 == x1 and y0 == y1:
            return
        e2 = 2 * err
        if e2 >= dy:
            err += dy
            x0 += sx
        if e2 <= dx:
            err += dx
            y0 += sy


def _mark(grid: np.ndarray, owner: np.ndarray, layer: int, x: int, y: int) -> None:
    h, w = grid.shape
    for ox, oy in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
        px, py = x + ox, y + oy
        if 0 <= px < w and 0 <= py < h:
            grid[py, px] = True
            owner[py, px] = layer


def bounds_of(shapes: Sequence[Shape]) -> tuple[float, float, float, float] | None:
    """``(xmin, ymin, xmax, ymax)`` over every finite point, or ``None`` if there is none."""
    pts = [np.asarray(s.points, float).reshape(-1, 2) for s in shapes]
    pts = [p[np.isfinite(p).all(axis=1)] for p in pts]
    pts = [p for p in pts if len(p)]
    if not pts:
        return None
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def rasterise(
    shapes: Sequence[Shape],
    cols: int,
    rows: int,
    bounds: tuple[float, float, float, float] | None = None,
) -> BrailleImage:
    """Draw ``shapes`` into ``cols × rows`` braille cells.

    Parameters
    ----------
    shapes : sequence of Shape
    cols, rows : int
        Size of the text block (each at least 1).
    bounds : (xmin, ymin, xmax, ymax), optional
        The region to fit (default: the shapes' own bounds). The aspect ratio
        is kept and the drawing is centred.

    Returns
    -------
    BrailleImage
    """
    cols, rows = max(1, int(cols)), max(1, int(rows))
    w, h = 2 * cols, 4 * rows
    grid = np.zeros((h, w), dtype=bool)
    owner = np.full((h, w), -1, dtype=np.int32)
    box = bounds or bounds_of(shapes)
    scale = 0.0
    if box is not None:
        xmin, ymin, xmax, ymax = box
        span_x, span_y = max(xmax - xmin, 0.0), max(ymax - ymin, 0.0)
        if span_x == 0 and span_y == 0:
            scale = 1.0
        else:
            scale = min((w - 1) / span_x if span_x else np.inf, (h - 1) / span_y if span_y else np.inf)
        off_x = (w - 1 - span_x * scale) / 2.0
        off_y = (h - 1 - span_y * scale) / 2.0
        for shape in shapes:
            p = np.asarray(shape.points, float).reshape(-1, 2)
            p = p[np.isfinite(p).all(axis=1)]
            if not len(p):
                continue
            px = np.rint((p[:, 0] - xmin) * scale + off_x).astype(int)
            # y up in the drawing, down on the screen
            py = np.rint((h - 1) - ((p[:, 1] - ymin) * scale + off_y)).astype(int)
            if shape.kind == "points":
                for x, y in zip(px, py, strict=True):
                    _mark(grid, owner, shape.layer, int(x), int(y))
                continue
            idx = list(range(len(px)))
            if shape.closed and len(px) > 2:
                idx.append(0)
            if len(idx) == 1:
                _line(grid, owner, shape.layer, int(px[0]), int(py[0]), int(px[0]), int(py[0]))
            for a, b in zip(idx[:-1], idx[1:], strict=True):
                _line(grid, owner, shape.layer, int(px[a]), int(py[a]), int(px[b]), int(py[b]))
    codes = np.zeros((rows, cols), dtype=np.int32)
    layers = np.full((rows, cols), -1, dtype=np.int32)
    for r in range(4):
        for c in range(2):
            sub = grid[r::4, c::2]
            codes |= np.where(sub, _DOT_BITS[r][c], 0)
            sub_owner = owner[r::4, c::2]
            layers = np.maximum(layers, np.where(sub, sub_owner, -1))
    lines = tuple("".join(chr(BRAILLE_BASE + int(v)) for v in row) for row in codes)
    return BrailleImage(lines, layers, float(scale))
