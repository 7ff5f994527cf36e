"""The job database's schema, as numbered migrations.

Each migration is registered with sqlite-utils' :class:`Migrations` and also
sets ``PRAGMA user_version`` to its number, so the schema version can be read
without sqlite-utils. :func:`migrate` runs the pending ones inside one
``BEGIN IMMEDIATE`` transaction, so two processes opening a fresh database at
the same time cannot both apply them.
"""

from __future__ import annotations

import json
import sqlite3
import time

from sqlite_utils import Database
from sqlite_utils.migrations import Migrations

from embroform.params import MATERIALS, Material

from .states import DEVICE_KIND, JobState, StepKind, StepState

SCHEMA_VERSION = 3
"""The newest schema this code knows; a database with a higher version is refused."""

JOB_STATES = tuple(s.value for s in JobState)
STEP_STATES = tuple(s.value for s in StepState)
STEP_KINDS = tuple(k.value for k in StepKind)
DEVICE_KINDS = tuple(sorted(set(DEVICE_KIND.values())))

migrations = Migrations("embroform.jobs")


def _in(values: tuple[str, ...]) -> str:
    return "(" + ", ".join(f"'{v}'" for v in values) + ")"


def material_row(m: Material) -> dict:
    """A ``materials`` row from a preset of :mod:`embroform.params`."""
    return {
        "key": m.key,
        "name": m.name,
        "thickness_mm": m.thickness_mm,
        "weight_g_m2": m.weight_g_m2,
        "bending_rigidity_mN_m": m.bending_rigidity_mN_m,
        "cut": json.dumps(vars(m.cut)),
        "engrave": json.dumps(vars(m.engrave)),
        "preset": m.key,
        "updated_at": time.time(),
    }


@migrations(name="0001_initial")
def m0001_initial(db: Database) -> None:
    # One statement at a time: executescript() would COMMIT the caller's
    # BEGIN IMMEDIATE transaction first.
    script = f"""
        CREATE TABLE materials (
            key TEXT PRIMARY KEY,
            name TEXT NOT NULL,
            thickness_mm REAL NOT NULL,
            weight_g_m2 REAL NOT NULL,
            bending_rigidity_mN_m REAL NOT NULL,
            cut TEXT NOT NULL,          -- JSON LaserSetting
            engrave TEXT NOT NULL,      -- JSON LaserSetting
            preset TEXT NOT NULL,       -- the embroform.params preset the pipeline uses
            updated_at REAL NOT NULL
        );
        CREATE TABLE devices (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            name TEXT NOT NULL UNIQUE,
            kind TEXT NOT NULL CHECK (kind IN {_in(DEVICE_KINDS)}),
            model TEXT NOT NULL DEFAULT '',
            connection TEXT NOT NULL DEFAULT '',
            settings TEXT NOT NULL DEFAULT '{{}}',
            created_at REAL NOT NULL
        );
        CREATE TABLE jobs (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            batch_id TEXT,
            name TEXT NOT NULL,
            mesh_path TEXT NOT NULL,
            mesh_sha256 TEXT NOT NULL,
            mesh_file TEXT NOT NULL,
            folder TEXT NOT NULL,
            params TEXT NOT NULL,
            material TEXT NOT NULL REFERENCES materials(key),
            hoop TEXT NOT NULL,
            priority INTEGER NOT NULL DEFAULT 0,
            state TEXT NOT NULL CHECK (state IN {_in(JOB_STATES)}),
            step TEXT NOT NULL DEFAULT 'compute',
            attempts INTEGER NOT NULL DEFAULT 0,
            token INTEGER NOT NULL DEFAULT 0,
            lease_owner TEXT,
            lease_expires REAL,
            progress_stage TEXT,
            progress REAL,
            error_stage TEXT,
            error_message TEXT,
            error_traceback TEXT,
            created_at REAL NOT NULL,
            updated_at REAL NOT NULL,
            finished_at REAL
        );
        CREATE INDEX jobs_claim ON jobs (state, priority DESC, id);
        CREATE INDEX jobs_batch ON jobs (batch_id);
        CREATE TABLE steps (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            job_id INTEGER NOT NULL REFERENCES jobs(id),
            name TEXT NOT NULL,
            seq INTEGER NOT NULL,
            kind TEXT NOT NULL CHECK (kind IN {_in(STEP_KINDS)}),
            state TEXT NOT NULL CHECK (state IN {_in(STEP_STATES)}),
            attempts INTEGER NOT NULL DEFAULT 0,
            started_at REAL,
            finished_at REAL,
            device_id INTEGER REFERENCES devices(id),
            operator TEXT,
            note TEXT,
            message TEXT,
            instructions TEXT NOT NULL DEFAULT '{{}}',
            token INTEGER NOT NULL DEFAULT 0,
            lease_owner TEXT,
            lease_expires REAL,
            UNIQUE (job_id, name)
        );
        CREATE TABLE events (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            job_id INTEGER REFERENCES jobs(id),
            step TEXT,
            at REAL NOT NULL,
            actor TEXT NOT NULL,
            kind TEXT NOT NULL,
            from_state TEXT,
            to_state TEXT,
            detail TEXT NOT NULL DEFAULT '{{}}'
        );
        CREATE INDEX events_job ON events (job_id, id);
        CREATE TRIGGER events_no_update BEFORE UPDATE ON events
            BEGIN SELECT RAISE(ABORT, 'the events table is append-only'); END;
        CREATE TRIGGER events_no_delete BEFORE DELETE ON events
            BEGIN SELECT RAISE(ABORT, 'the events table is append-only'); END;
        CREATE TABLE artifacts (
            id INTEGER PRIMARY KEY AUTOINCREMENT,
            job_id INTEGER NOT NULL REFERENCES jobs(id),
            stage TEXT NOT NULL,
            kind TEXT NOT NULL,
            path TEXT NOT NULL,         -- relative to the data folder
            sha256 TEXT NOT NULL,
            size INTEGER NOT NULL,
            object TEXT NOT NULL,       -- content-addressed copy, relative to the data folder
            attempt INTEGER NOT NULL,
            created_at REAL NOT NULL,
            UNIQUE (job_id, path, sha256)
        );
        CREATE INDEX artifacts_job ON artifacts (job_id, stage);
        CREATE TABLE settings (
            key TEXT PRIMARY KEY,
            value TEXT NOT NULL         -- JSON
        );
        """
    for statement in _statements(script):
        db.execute(statement)
    db["materials"].insert_all([material_row(m) for m in MATERIALS.values()])
    db.execute("PRAGMA user_version = 1")


@migrations(name="0002_lease_index")
def m0002_lease_index(db: Database) -> None:
    # Reclaiming looks for computing jobs whose lease ran out.
    db.execute("CREATE INDEX jobs_lease ON jobs (state, lease_expires)")
    db.execute("PRAGMA user_version = 2")


@migrations(name="0003_stations")
def m0003_stations(db: Database) -> None:
    # A station: one laser, one embroidery machine, the terminal in front of them (jobs.stations).
    db.execute("""
        CREATE TABLE stations (
            name TEXT PRIMARY KEY,
            laser_port TEXT NOT NULL,
            baud INTEGER NOT NULL,
            embroidery TEXT NOT NULL,   -- mount point of the machine's volume, or 'auto'
            hoop TEXT NOT NULL,
            material TEXT NOT NULL,
            created_at REAL NOT NULL
        )""")
    db.execute("PRAGMA user_version = 3")


def _statements(script: str) -> list[str]:
    """Split a script into statements (a trigger body's ``;`` stays inside it)."""
    out, buf = [], []
    for line in script.splitlines():
        line = line.split("--", 1)[0].rstrip()
        if not line.strip():
            continue
        buf.append(line)
        text = "\n".join(buf)
        if text.endswith(";") and sqlite3.complete_statement(text):
            out.append(text)
            buf = []
    return out


def schema_version(db: Database) -> int:
    """The schema version recorded in the file (``PRAGMA user_version``)."""
    return int(db.execute("PRAGMA user_version").fetchone()[0])
