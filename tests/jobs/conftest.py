"""Fixtures of the job tests: a data folder, small valid meshes, a database, a queued job.

A test module that sets ``BACKENDS = ("sqlite", "postgresql")`` runs each of
its tests that use the ``database`` fixture (``db`` does) on both backends;
on PostgreSQL every test gets a database of its own on the session's server
(:mod:`tests.jobs.pgserver`), and is skipped with the reason when there is
none. ``@pytest.mark.sqlite_only`` keeps a test of such a module on SQLite,
``@pytest.mark.postgresql_only`` on PostgreSQL.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import trimesh

from jobs import queue
from jobs.db import JobDB

from . import pgserver


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    backends = getattr(metafunc.module, "BACKENDS", None)
    if "database" not in metafunc.fixturenames or backends is None:
        return  # the database fixture's default: SQLite
    if metafunc.definition.get_closest_marker("sqlite_only"):
        backends = ("sqlite",)
    if metafunc.definition.get_closest_marker("postgresql_only"):
        backends = ("postgresql",)
    metafunc.parametrize("database", backends, indirect=True)


@pytest.fixture(scope="session")
def pg_server():
    server, reason = pgserver.start()
    yield server, reason
    if server is not None:
        server.close()


@pytest.fixture
def database(request: pytest.FixtureRequest, pg_server):
    """``None`` (SQLite in the data folder) or the URL of a fresh PostgreSQL database."""
    if getattr(request, "param", "sqlite") == "sqlite":
        yield None
        return
    server, reason = pg_server
    if server is None:
        pytest.skip(reason)
    url = server.create_database()
    yield url
    server.drop_database(url)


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
def db(data_dir: Path, database: str | None):
    with JobDB.in_folder(data_dir, timeout=5.0, database=database) as conn:
        yield conn


@pytest.fixture
def submitted(db: JobDB, meshes: Path) -> int:
    """The id of one queued job."""
    return queue.submit(db, [meshes / "ball.obj"], roots=[meshes], until="mesh").job_ids[0]
