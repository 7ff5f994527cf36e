"""The database file: WAL, schema version, and clear errors for corrupted or locked files."""

from __future__ import annotations

import sqlite3

import pytest

from jobs import queue
from jobs.db import JobDB
from jobs.errors import DatabaseError
from jobs.schema import SCHEMA_VERSION

BACKENDS = ("sqlite", "postgresql")


@pytest.mark.sqlite_only
def test_fresh_database_is_wal_versioned_and_seeded(db):
    assert db.query("PRAGMA journal_mode")[0]["journal_mode"] == "wal"
    assert db.query("PRAGMA user_version")[0]["user_version"] == SCHEMA_VERSION
    keys = [m["key"] for m in db.materials()]
    assert keys == sorted(["cotton", "waxed-cotton", "tpu", "faux-leather", "felt"])
    leather = db.material("faux-leather")
    assert (leather["thickness_mm"], leather["weight_g_m2"], leather["bending_rigidity_mN_m"]) == (1.5, 426.0, 0.328)


def test_reopening_applies_no_migration_twice(data_dir):
    JobDB.in_folder(data_dir).close()
    with JobDB.in_folder(data_dir) as db:
        assert len(db.query("SELECT * FROM _sqlite_migrations")) == SCHEMA_VERSION
        assert len(db.materials()) == 5


def test_corrupted_file_gives_a_clear_error(data_dir):
    (data_dir / "jobs.db").write_bytes(b"this is not sqlite, just some bytes " * 200)
    with pytest.raises(DatabaseError, match="corrupted") as info:
        JobDB.in_folder(data_dir)
    assert "backup" in info.value.hint and str(data_dir / "jobs.db") in info.value.message


def test_newer_schema_is_refused(data_dir):
    JobDB.in_folder(data_dir).close()
    raw = sqlite3.connect(data_dir / "jobs.db")
    raw.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    raw.close()
    with pytest.raises(DatabaseError, match="newer"):
        JobDB.in_folder(data_dir)


def test_locked_file_gives_a_clear_error(data_dir, meshes):
    JobDB.in_folder(data_dir).close()
    holder = sqlite3.connect(data_dir / "jobs.db", isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")
    try:
        db = JobDB.in_folder(data_dir, timeout=0.2)
        with pytest.raises(DatabaseError, match="locked") as info:
            queue.claim(db, "w")
        assert "claim a job" in info.value.message
        with pytest.raises(DatabaseError, match="locked"):
            queue.submit(db, [meshes / "ball.obj"], roots=[meshes])
        assert db.jobs() == []  # readers are not blocked in WAL mode
        db.close()
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    assert not (data_dir / "jobs").exists()


def test_cli_prints_one_paragraph_for_a_corrupted_file(data_dir, capsys):
    from tui.cli import main

    (data_dir / "jobs.db").write_bytes(b"garbage" * 1000)
    assert main(["--data-dir", str(data_dir), "jobs"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: The job database") and "corrupted" in err and "Traceback" not in err


def test_old_schema_is_migrated_in_place(data_dir):
    from sqlite_utils import Database

    from jobs.schema import migrations

    raw = sqlite3.connect(data_dir / "jobs.db", isolation_level=None)
    migrations.apply(Database(raw), stop_before="0002_lease_index")
    assert raw.execute("PRAGMA user_version").fetchone()[0] == 1
    raw.close()
    with JobDB.in_folder(data_dir) as db:
        assert db.query("PRAGMA user_version")[0]["user_version"] == SCHEMA_VERSION == 4
        assert db.query("SELECT name FROM sqlite_master WHERE name = 'jobs_lease'")
        assert db.query("SELECT name FROM sqlite_master WHERE name = 'stations'")


@pytest.mark.postgresql_only
def test_postgresql_database_is_versioned_seeded_and_migrated_once(data_dir, database):
    JobDB.in_folder(data_dir, database=database).close()
    with JobDB.in_folder(data_dir, database=database) as db:
        names = [r["name"] for r in db.query("SELECT name FROM _migrations ORDER BY name")]
        assert names == ["0001_initial", "0002_lease_index", "0003_stations", "0004_blobs"]
        leather = db.material("faux-leather")
        assert (leather["thickness_mm"], leather["weight_g_m2"], leather["bending_rigidity_mN_m"]) == (1.5, 426.0, 0.328)
        assert not (data_dir / "jobs.db").exists()


@pytest.mark.postgresql_only
def test_postgresql_newer_schema_is_refused(data_dir, database):
    with JobDB.in_folder(data_dir, database=database) as db, db.write() as conn:
        conn.execute("INSERT INTO _migrations (name, applied_at) VALUES ('9999_future', 0)")
    with pytest.raises(DatabaseError, match="newer"):
        JobDB.in_folder(data_dir, database=database)


@pytest.mark.postgresql_only
def test_postgresql_lock_held_too_long_gives_a_clear_error(data_dir, database):
    from jobs.backend import WRITE_LOCK

    holder = JobDB.in_folder(data_dir, database=database)
    holder.backend.begin(holder.conn, "hold", shared=False)
    try:
        with JobDB.in_folder(data_dir, database=database, timeout=0.2) as db:
            with pytest.raises(DatabaseError, match="locked") as info:
                queue.claim(db, "w")
            assert "claim a job" in info.value.message and str(WRITE_LOCK) not in info.value.message
            assert db.jobs() == []  # reads take no lock
    finally:
        holder.conn.execute("ROLLBACK")
        holder.close()


def test_unreachable_server_names_the_url_without_its_password(data_dir):
    with pytest.raises(DatabaseError, match="cannot be reached") as info:
        JobDB.in_folder(data_dir, database="postgresql://shop:s3cret@127.0.0.1:1/embroform")
    text = f"{info.value.message} {info.value.hint}"
    assert "postgresql://shop@127.0.0.1:1/embroform" in text and "s3cret" not in text
    assert "server runs" in text and "EMBROFORM_DATABASE" in text


def test_database_that_is_not_a_url_is_refused(data_dir, capsys):
    from tui.cli import main

    assert main(["--data-dir", str(data_dir), "--database", "mysql://x/y", "jobs"]) == 3
    err = capsys.readouterr().err
    assert "is not a PostgreSQL URL" in err and "Traceback" not in err


def test_cli_takes_the_database_from_the_environment(data_dir, monkeypatch, capsys):
    from tui.cli import main

    monkeypatch.setenv("EMBROFORM_DATABASE", "postgresql://shop:pw@127.0.0.1:1/embroform")
    assert main(["--data-dir", str(data_dir), "jobs"]) == 3
    err = capsys.readouterr().err
    assert err.startswith("error: The job database postgresql://shop@127.0.0.1:1/embroform cannot be reached")
    assert not (data_dir / "jobs.db").exists()
