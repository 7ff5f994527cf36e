"""decimated-knight.off end to end to the route: the crumpled mesh is subdivided, segmented on a copy, packs and laces.

The figures asserted are the ones the layout and route must reach on every
input; benchmarks/bench_route.py runs the knight as a user would.
"""

from __future__ import annotations

import json

import pytest

from embroform.flatten import FlatPatches
from embroform.mesh import Mesh
from embroform.params import Params
from embroform.pipeline import run_pipeline
from embroform.results import load_result
from embroform.segment import Segmentation
from tests.conftest import shared_mesh
from tests.geometry.helpers import assert_all_disks


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_knight_segmented_on_a_copy_packs_and_every_merge_set_is_laced_cleanly(tmp_path):
    # the subdivided knight (16 000 faces) is segmented on a 6 000-face copy and its labels carried back;
    # its 26 patches need the default schedule: at 4000 iterations they still carry a clearance penalty
    params = Params().replace(segment={"coarse_above": 10_000, "coarse_faces": 6_000})
    run_pipeline(shared_mesh("decimated-knight.off"), tmp_path, params, until="route")
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["mesh_subdivisions"] == 2 and m["mesh_saddle_fraction"] < 0.05
    mesh = load_result(Mesh, tmp_path, "mesh")
    assert len(mesh.faces) > params.segment.coarse_above
    assert_all_disks(mesh, load_result(Segmentation, tmp_path, "segmentation").labels)
    # the full mesh segmented itself gives 25 patches at RMS 0.038 (README); the copy 27 at 0.025
    flat = load_result(FlatPatches, tmp_path, "flat_patches")
    assert flat.rms_edge_error <= 0.038
    assert flat.flipped == 0 and flat.self_crossing == 0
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
    for name in ("layout.svg", "layout.png", "points.svg", "areas.svg", "route.svg", "route.png"):
        assert (tmp_path / name).stat().st_size > 0
