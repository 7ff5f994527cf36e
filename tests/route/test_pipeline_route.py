"""`run_pipeline(..., until="route")` writes the three pictures and the route figures."""

from __future__ import annotations

import json

import pytest

from embroform.examples import write_example
from embroform.params import Params
from embroform.pipeline import available_stages, run_pipeline


@pytest.mark.timeout(300)
def test_pipeline_until_route_writes_pictures_and_figures(tmp_path) -> None:
    if "route" not in available_stages():
        pytest.skip("the layout stage is not registered in this build")
    mesh = tmp_path / "cone.obj"
    write_example("cone", mesh)
    params = Params().replace(layout={"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1})
    res = run_pipeline(mesh, tmp_path / "out", params, until="route")
    out = tmp_path / "out"
    for name in ("points", "areas", "route"):
        assert (out / f"{name}.svg").stat().st_size > 0 and (out / f"{name}.png").stat().st_size > 0
    for name in ("merge_sets", "lacing_areas", "route"):
        assert (out / f"{name}.json").exists()
    m = json.loads((out / "metrics.json").read_text())
    assert m == res.metrics or m["tunnels"] == res.metrics["tunnels"]
    assert m["seams_laced_fraction"] == 1.0
    assert m["merge_sets_unlaced"] == 0
    assert m["skirt_violations"] == 0
    assert m["tunnels"] == m["merge_points"] >= 2 * m["merge_sets"]
    assert len(m["lacing_crossing_list"]) == m["lacing_crossings"]
    assert m["pull_distance_mm"] < m["lacing_length_mm"]
