"""Fixtures of the job tests: a data folder, small valid meshes, a database, a queued job."""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

from jobs import queue
from jobs.db import JobDB


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    d = tmp_path / "data"
    d.mkdir()
    return d


@pytest.fixture
def meshes(tmp_path: Path) -> Path:
    """A folder (an allowed mesh root) with two small closed meshes."""
    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.icosphere(subdivisions=1).export(folder / "ball.obj")
    trimesh.creation.box().export(folder / "box.stl")
    return folder


@pytest.fixture
def db(data_dir: Path):
    with JobDB.in_folder(data_dir, timeout=5.0) as conn:
        yield conn


@pytest.fixture
def submitted(db: JobDB, meshes: Path) -> int:
    """The id of one queued job."""
    return queue.submit(db, [meshes / "ball.obj"], roots=[meshes], until="mesh").job_ids[0]
