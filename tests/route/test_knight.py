"""decimated-knight.off end to end to the route: the crumpled mesh is subdivided, packs and laces.

A short annealing schedule keeps this a test (the paper's schedule is in
benchmarks/bench_layout.py and bench_route.py); the figures asserted are the
ones the layout and route must reach on every input.
"""

from __future__ import annotations

import json

import pytest

from embroform.params import Params
from embroform.pipeline import run_pipeline
from tests.conftest import shared_mesh


@pytest.mark.timeout(300)
def test_the_knight_packs_and_every_merge_set_is_laced_cleanly(tmp_path):
    # 2000 iterations: with the lacing term the knight's 4 trees still carry a clearance penalty at 500
    params = Params().replace(layout={"anneal_max_iter": 2000, "spanning_trees": 4})
    run_pipeline(shared_mesh("decimated-knight.off"), tmp_path, params, until="route")
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["mesh_subdivisions"] == 2 and m["mesh_saddle_fraction"] < 0.05
    assert m["overlap_area_mm2"] == 0.0
    assert m["min_clearance_mm"] >= params.clearance_mm
    assert m["seams_laced_fraction"] == 1.0 and m["merge_sets_unlaced"] == 0
    assert m["skirt_violations"] == 0
    assert m["extra_tunnel_passes"] == 0 and m["tunnel_overlaps"] == 0
    assert m["direction_violations"] == 0
    # every crossing is reported with where it is and why
    crossings = m["lacing_crossing_list"]
    assert len(crossings) == m["lacing_crossings"]
    assert all(c["reason"] and {"x_mm", "y_mm"} <= set(c) for c in crossings)
    # rerouted round all the lacing, the knight's zig-zags cross at most once per ten tunnels
    assert m["lacing_crossings"] <= params.targets.crossings_per_tunnel_max * m["tunnels"]
    for name in ("layout.svg", "layout.png", "points.svg", "areas.svg", "route.svg", "route.png"):
        assert (tmp_path / name).stat().st_size > 0
