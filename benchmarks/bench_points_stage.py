"""Benchmark of the points stage alone, and a check that two builds find the same merge sets.

Each RUN folder holds a run saved with ``embroform run MESH --out RUN
--until layout`` (or further). The points stage
(:func:`embroform.lacing.points.merge_points`) runs on its saved mesh, patch
graph and layout at the default options; its CPU time (``time.process_time``,
steadier than the wall clock on a loaded machine) and its figures are printed.

``--save DIR`` writes each run's ``merge_sets`` result into DIR/RUN-NAME;
``--against DIR`` compares it, array by array and byte by byte, with the one
saved in DIR/RUN-NAME (exit status 1 if any differs): a folder of an earlier
``--save``, or the parent folder of the runs themselves when they were saved
with ``--until points`` or further.

Usage::

    python benchmarks/bench_points_stage.py RUN [RUN ...] [--save DIR] [--against DIR]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from bench_route_stage import bench

from embroform.graph import PatchGraph
from embroform.lacing.points import merge_points
from embroform.layout import Layout
from embroform.mesh import Mesh
from embroform.params import Params
from embroform.results import load_result, save_result

RESULTS = ("merge_sets",)


def time_points(run: Path, out: Path) -> str:
    """Find the saved run's merge sets, save them into ``out``; one line of figures."""
    mesh = load_result(Mesh, run, "mesh")
    graph = load_result(PatchGraph, run, "patch_graph")
    layout = load_result(Layout, run, "layout")
    t0 = time.process_time()
    ms = merge_points(layout, graph, mesh, Params())
    cpu = time.process_time() - t0
    save_result(ms, out, "merge_sets")
    return (
        f"{run.name}: points stage {cpu:.2f} s CPU; {len(layout.contour_mm)} contour points, {ms.n_sets} sets, "
        f"{ms.n_points} points, {ms.dropped_shallow + ms.moved_shallow + ms.dropped_ends_on_sheet + ms.moved_ends_on_sheet} dropped or moved"
    )


def main(argv: list[str] | None = None) -> int:
    return bench(__doc__, "run folders saved with --until layout or further", time_points, RESULTS, argv)


if __name__ == "__main__":
    sys.exit(main())
