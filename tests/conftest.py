"""Shared fixtures: the shared test meshes (read in place) and temp folders."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

os.environ.setdefault("EMBROFORM_STRICT", "1")

# Property tests draw the same examples on every machine, so CI never fails on one local runs did not see.
settings.register_profile("embroform", derandomize=True, deadline=None, print_blob=True)
settings.load_profile("embroform")

REPO = Path(__file__).resolve().parents[1]
SHARED_MESHES = Path(os.environ.get("EMBROFORM_SHARED_MESHES", REPO.parent / "shared" / "meshes"))


def shared_mesh(name: str) -> Path:
    """Path of a mesh in ``../shared/meshes``; skips the test if it is absent."""
    path = SHARED_MESHES / name
    if not path.exists():
        pytest.skip(f"shared test mesh {path} is not available (the ../shared/meshes folder is absent)")
    return path


@pytest.fixture
def mesh_path():
    return shared_mesh


_SHORT_RUNS: dict[str, Path] = {}
"""Run folders of :func:`run_short` by mesh name: the pipeline is deterministic, so modules that
read the same run's files share one run instead of repeating it."""


def run_short(name: str, tmp: Path) -> Path:
    """The whole pipeline on a built-in shape (``example:NAME``) or a shared mesh, short layout schedule.

    Returns the run folder (``tmp / "out"``, or the folder of an earlier call for the same mesh in
    this session: callers only read it).
    """
    from embroform.examples import write_example
    from embroform.params import Params
    from embroform.pipeline import run_pipeline

    if name in _SHORT_RUNS:
        return _SHORT_RUNS[name]
    if name.startswith("example:"):
        mesh = tmp / "mesh.obj"
        write_example(name.split(":")[1], mesh)
    else:
        mesh = shared_mesh(name)
    short = Params().replace(layout={"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1})
    _SHORT_RUNS[name] = run_pipeline(mesh, tmp / "out", short).out_dir
    return _SHORT_RUNS[name]
