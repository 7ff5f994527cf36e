"""Shared fixtures: the shared test meshes (read in place) and temp folders."""

from __future__ import annotations

import fcntl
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


def run_short(name: str, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The whole pipeline on a built-in shape (``example:NAME``) or a shared mesh, short layout schedule.

    The pipeline is deterministic, so every module that reads the same run's files shares one
    run: the first caller makes it under a lock, in a folder that all processes of this test
    session see (pytest-xdist's workers included); later callers only read it.
    """
    from embroform.examples import write_example
    from embroform.params import Params
    from embroform.pipeline import run_pipeline

    base = tmp_path_factory.getbasetemp()
    root = (base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base) / "short-runs"
    root.mkdir(exist_ok=True)
    key = name.replace(":", "_").replace(".", "_")
    out, done = root / key, root / f"{key}.done"
    with open(root / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            if name.startswith("example:"):
                mesh = root / f"{key}.obj"
                write_example(name.split(":")[1], mesh)
            else:
                mesh = shared_mesh(name)
            short = Params().replace(layout={"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1})
            run_pipeline(mesh, out, short)
            done.touch()
    return out
