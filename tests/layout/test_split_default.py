"""Splitting unpackable patches is the default (``--split auto``); ``--split never`` refuses them."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from embroform.errors import InputError
from embroform.pipeline import STAGES
from embroform.results import load_result
from embroform.segment import Segmentation
from tui.cli import main
from tui.cli.pipeline_cmds import parse_recipe_options

SHORT = ["--subdivide", "0", "-j", "1", "--set", "layout.anneal_max_iter=300", "--set", "layout.spanning_trees=4"]
"""A short annealing schedule: the star's outcome (unpackable unsplit, packable after splits) does not depend on it."""


def star_prism(points: int = 6, inner: float = 0.3, height: float = 1.5) -> trimesh.Trimesh:
    """A prism over a star with thin spikes, taller than the gaps between them.

    Its walls are flat rectangles that, laid out beside the star top they
    hang from, reach across the neighbouring spikes; the built-in segmentation
    leaves a patch that touches the rest only along such boundaries.
    """
    n = 2 * points
    angle = np.arange(n) * np.pi / points
    radius = np.where(np.arange(n) % 2 == 0, 1.0, inner)
    ring = np.c_[radius * np.cos(angle), radius * np.sin(angle)]
    vertices = np.vstack([np.c_[ring, np.zeros(n)], np.c_[ring, np.full(n, height)], [[0, 0, 0], [0, 0, height]]])
    faces = []
    for i in range(n):
        j = (i + 1) % n
        faces += [[i, j, n + j], [i, n + j, n + i], [2 * n, j, i], [2 * n + 1, n + i, n + j]]
    mesh = trimesh.Trimesh(vertices, np.asarray(faces), process=False)
    return mesh.subdivide().subdivide()


@pytest.fixture(scope="module")
def star(tmp_path_factory):
    path = tmp_path_factory.mktemp("star") / "star.obj"
    star_prism().export(path)
    return str(path)


@pytest.mark.timeout(600)
def test_the_default_run_splits_the_unpackable_star_and_finishes(star, tmp_path, capsys):
    out = tmp_path / "auto"
    assert main(["run", star, "--out", str(out), *SHORT]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["stages"] == list(STAGES)
    assert m["layout_splits"] and all(s.startswith("patch ") and " split into patches " in s for s in m["layout_splits"])
    assert m["overlap_area_mm2"] == 0
    summary = capsys.readouterr().out
    for report in m["layout_splits"]:
        assert f"split: {report}" in summary
    # the later stages work on the split patches: the saved segmentation has them
    seg = load_result(Segmentation, out, "segmentation")
    assert seg.method == "split" and m["patches"] == seg.n_patches


@pytest.mark.timeout(300)
def test_split_never_refuses_the_star_with_the_collision(star, tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["run", star, "--out", str(out), "--until", "layout", "--split", "never", *SHORT]) == 2
    err = capsys.readouterr().err
    assert "The patches cannot be joined into one piece" in err and "--split auto" in err
    m = json.loads((out / "metrics.json").read_text())
    assert m["failed"]["stage"] == "layout" and "layout_splits" not in m


def test_the_split_option_reaches_the_recipe():
    assert parse_recipe_options("")["split"] == "auto"
    assert parse_recipe_options("--split never")["split"] == "never"
    assert parse_recipe_options("--split-unpackable")["split"] == "auto"  # the old flag restates the default
    with pytest.raises(InputError, match="split"):
        parse_recipe_options("--split sometimes")
