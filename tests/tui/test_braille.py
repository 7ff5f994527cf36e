"""The braille rasteriser: a pure function from shapes to lines of text."""

from __future__ import annotations

import numpy as np
import pytest

from tui.braille import BRAILLE_BASE, Shape, bounds_of, rasterise


def dots(ch: str) -> int:
    return bin(ord(ch) - BRAILLE_BASE).count("1")


def test_empty_drawing_is_blank_cells_of_the_asked_size() -> None:
    img = rasterise([], 7, 3)
    assert img.lines == (chr(BRAILLE_BASE) * 7,) * 3
    assert (img.layers == -1).all()
    assert img.scale == 0.0


def test_horizontal_line_fills_the_bottom_row_of_dots_across_the_width() -> None:
    # A horizontal segment is centred vertically: 3 rows of cells = 12 dot rows,
    # centre row 5.5 -> rounds to dot row 6 (cell row 1, dot row 2 -> bits 0x04 and 0x20).
    img = rasterise([Shape(np.array([[0.0, 0.0], [10.0, 0.0]]))], 5, 3)
    assert img.lines[0] == chr(BRAILLE_BASE) * 5
    assert img.lines[2] == chr(BRAILLE_BASE) * 5
    assert img.lines[1] == chr(BRAILLE_BASE + 0x04 + 0x20) * 5
    assert img.scale == pytest.approx(9 / 10)


def test_y_up_the_top_of_the_drawing_is_the_first_line() -> None:
    # A vertical segment from (0, 0) to (0, 1) plus a point at the top.
    shapes = [Shape(np.array([[0.0, 0.0], [0.0, 10.0]])),
              Shape(np.array([[0.0, 10.0]]), kind="points", layer=2)]
    img = rasterise(shapes, 3, 4)
    assert img.layers[0].max() == 2  # the marker is in the top row of cells
    assert img.layers[-1].max() == 0  # the bottom only has the line


def test_square_outline_is_closed_and_keeps_its_aspect() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    img = rasterise([Shape(square, closed=True)], 20, 10)
    # 20 cols x 10 rows = 40 x 40 dots: the square covers the whole block.
    assert all(dots(line[0]) >= 4 for line in img.lines)  # left edge drawn in every row
    assert all(dots(line[-1]) >= 4 for line in img.lines)  # the closing edge too
    open_img = rasterise([Shape(square, closed=False)], 20, 10)
    assert any(dots(line[0]) == 0 for line in open_img.lines[1:-1]) is True


def test_wide_shape_is_centred_vertically() -> None:
    wide = np.array([[0, 0], [100, 0], [100, 10], [0, 10]], float)
    img = rasterise([Shape(wide, closed=True)], 10, 10)
    used = [i for i, line in enumerate(img.lines) if any(dots(c) for c in line)]
    assert used and used[0] > 0 and used[-1] < 9
    assert abs((used[0] + used[-1]) / 2 - 4.5) <= 1


def test_higher_layer_wins_a_shared_cell_and_nan_points_are_skipped() -> None:
    line = Shape(np.array([[0.0, 0.0], [10.0, 0.0], [np.nan, np.nan]]), layer=1)
    mark = Shape(np.array([[5.0, 0.0]]), kind="points", layer=3)
    img = rasterise([mark, line], 10, 1)
    assert img.layers.max() == 3
    assert set(np.unique(img.layers)) <= {-1, 1, 3}


def test_single_point_and_bounds() -> None:
    assert bounds_of([]) is None
    assert bounds_of([Shape(np.array([[1.0, 2.0], [3.0, -1.0]]))]) == (1.0, -1.0, 3.0, 2.0)
    img = rasterise([Shape(np.array([[4.0, 4.0]]))], 3, 3)
    assert sum(dots(c) for line in img.lines for c in line) == 1


def test_explicit_bounds_clip_what_falls_outside() -> None:
    seg = Shape(np.array([[-100.0, 0.5], [100.0, 0.5]]))
    img = rasterise([seg], 4, 1, bounds=(0.0, 0.0, 1.0, 1.0))
    assert all(len(line) == 4 for line in img.lines)
    assert sum(dots(c) for c in img.lines[0]) > 0
