"""Stage results to preview shapes (duck-typed stage results, and a real pipeline folder)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from tui.braille import rasterise
from tui.preview_data import (
    CONTOUR,
    MERGE_POINTS,
    PATCHES,
    ROUTE,
    flat_patch_shapes,
    job_preview,
    layout_shapes,
)


def square(n: float) -> np.ndarray:
    return np.array([[0, 0], [n, 0], [n, n], [0, n]], float)


def test_flat_patches_are_laid_side_by_side_without_overlap() -> None:
    flat = SimpleNamespace(patches=[SimpleNamespace(uv=square(2.0) + 5.0, boundary=np.arange(4)),
                                    SimpleNamespace(uv=square(1.0) - 3.0, boundary=np.arange(4))])
    shapes = flat_patch_shapes(flat, gap=0.5)
    assert [s.layer for s in shapes] == [PATCHES, PATCHES]
    a, b = shapes
    assert a.points[:, 0].max() == 2.0 and b.points[:, 0].min() == 3.0  # gap = 0.5 * widest
    assert a.closed and b.closed


def test_layout_contour_merge_points_and_route() -> None:
    # the field names of embroform's Layout, MergeSets and Route
    layout = SimpleNamespace(contour_mm=square(10.0))
    merge = SimpleNamespace(point_xy=np.array([[0.0, 0.0], [10.0, 10.0]]))
    route = SimpleNamespace(lacing_xy=np.array([[1.0, 1.0], [9.0, 9.0]]))
    shapes = layout_shapes(layout, merge, route)
    assert [s.layer for s in shapes] == [CONTOUR, MERGE_POINTS, ROUTE]
    img = rasterise(shapes, 20, 10)
    assert img.layers.max() == ROUTE


def test_missing_folder_or_results_say_so(tmp_path) -> None:
    assert job_preview(None).shapes == ()
    assert "not been computed" in job_preview(tmp_path / "nope").note
    assert "No stage picture" in job_preview(tmp_path).note


def test_a_flattened_pipeline_run_is_drawn(tmp_path) -> None:
    from embroform.examples import write_example
    from embroform.pipeline import run_pipeline

    mesh = tmp_path / "cone.obj"
    write_example("cone", mesh)
    run_pipeline(mesh, tmp_path / "out", until="flatten")
    preview = job_preview(tmp_path / "out")
    assert preview.stage == "flatten" and preview.shapes
    assert all(s.layer == PATCHES and len(s.points) >= 3 for s in preview.shapes)
