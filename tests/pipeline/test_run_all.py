"""The whole pipeline on a built-in example, with a short layout schedule:
every stage runs, every shop file is written, and every figure is documented."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from embroform.examples import write_example
from embroform.params import Params
from embroform.pipeline import STAGES, available_stages, run_pipeline

REPO = Path(__file__).resolve().parents[2]

SHOP_FILES = (
    "design.exp", "design.inf", "cut.gcode", "engrave.gcode", "frame.gcode",
    "laser.pdf", "pattern.svg", "pattern.dxf", "report.pdf", "metrics.json",
    "flatten.svg", "flatten.png", "layout.svg", "layout.png", "points.png", "areas.png",
    "route.png", "stitches.png",
)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    mesh = tmp / "cone.obj"
    write_example("cone", mesh)
    params = Params().replace(layout={"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1})
    seen: list[str] = []
    res = run_pipeline(mesh, tmp / "out", params, on_stage_done=lambda stage, files: seen.append(stage))
    return res, seen


def test_every_stage_runs_in_order(full_run) -> None:
    res, seen = full_run
    assert available_stages() == STAGES
    assert tuple(seen) == STAGES == res.stages_done


def test_every_shop_file_is_written(full_run) -> None:
    res, _ = full_run
    for name in SHOP_FILES:
        path = res.out_dir / name
        assert path.exists() and path.stat().st_size > 0, name
    assert (res.out_dir / "report.pdf").read_bytes().startswith(b"%PDF")
    assert not [p for p in res.out_dir.iterdir() if p.name.startswith(".")], "temporary files left behind"


def test_figures_of_a_valid_result(full_run) -> None:
    m = full_run[0].metrics
    assert m["flipped_triangles"] == 0
    assert m["overlap_area_mm2"] == 0
    assert m["seams_laced_fraction"] == 1.0 and m["merge_sets_unlaced"] == 0
    assert m["colour_changes"] == 1
    assert m["stitches"] > 0 and m["embroidery_minutes"] > 0
    assert set(m["timings_s"]) == {*STAGES, "total"}


def test_every_metric_is_documented(full_run) -> None:
    doc = (REPO / "docs" / "metrics.md").read_text()
    documented = set(re.findall(r"`([a-z0-9_]+)`", doc))
    metrics = json.loads((full_run[0].out_dir / "metrics.json").read_text())
    missing = sorted(k for k in metrics if k not in documented)
    assert not missing, f"metrics.json keys missing from docs/metrics.md: {missing}"
