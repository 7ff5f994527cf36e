"""The job database: one SQLite file in WAL mode, reached through sqlite-utils.

:class:`JobDB` owns one connection (use one per thread or process). Every
change goes through :meth:`JobDB.write`, which opens a ``BEGIN IMMEDIATE``
transaction: the write lock is taken at the start, so two writers never both
read a row and then both change it. sqlite-utils' ``atomic()`` opens a
deferred ``BEGIN`` and is not used for changes that read first.

SQLite's low-level errors are translated into :class:`~jobs.errors.DatabaseError`
with a message naming the file and what to do (locked, corrupted, too new).
"""

from __future__ import annotations

import contextlib
import getpass
import json
import os
import random
import socket
import sqlite3
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from sqlite_utils import Database

from .errors import DatabaseError, JobNotFound
from .schema import SCHEMA_VERSION, migrations, schema_version
from .states import ALL_STEPS

DB_NAME = "jobs.db"

_BUSY_S = 0.05
"""SQLite's own wait for a lock once the database is open and in WAL mode (reads during recovery)."""

_JSON_COLUMNS = ("params", "instructions", "detail", "cut", "engrave", "settings", "value")


def default_actor() -> str:
    """``user@host:pid`` of this process, recorded on every event it writes."""
    try:
        user = getpass.getuser()
    except (KeyError, OSError):
        user = "user"
    return f"{user}@{socket.gethostname()}:{os.getpid()}"


def now() -> float:
    """Wall-clock time in seconds since the epoch (leases are compared across processes)."""
    return time.time()


def _decode(row: sqlite3.Row) -> dict[str, Any]:
    out = dict(row)
    for key in _JSON_COLUMNS:
        if key in out and isinstance(out[key], str):
            try:
                out[key] = json.loads(out[key])
            except ValueError:
                pass
    return out


class JobDB:
    """A connection to the job database.

    Parameters
    ----------
    path : path
        The database file (created with its folder if missing).
    timeout : float
        Seconds to wait for another process's write lock before giving up with
        a :class:`DatabaseError` that says the file is locked.
    actor : str, optional
        Who is writing (recorded on events); default ``user@host:pid``.
    """

    def __init__(self, path: str | Path, *, timeout: float = 10.0, actor: str | None = None) -> None:
        self.path = Path(path)
        self.timeout = timeout
        self.actor = actor or default_actor()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self._errors("open"):
            self.conn = sqlite3.connect(str(self.path), timeout=timeout, isolation_level=None)
        self.conn.row_factory = sqlite3.Row
        try:
            with self._errors("open"):
                self.db = Database(self.conn, execute_plugins=False)
                self.conn.execute("PRAGMA foreign_keys = ON")
                # FULL: a step marked 'started' is on disk before a machine is told anything.
                self.conn.execute("PRAGMA synchronous = FULL")
                self._migrate()
                # From here a short driver wait: write transactions wait in _begin_immediate,
                # and in WAL mode readers are not blocked by writers.
                self.conn.execute(f"PRAGMA busy_timeout = {int(min(timeout, _BUSY_S) * 1000)}")
        except BaseException:
            self.conn.close()
            raise

    @classmethod
    def in_folder(cls, data_dir: str | Path, **kwargs: Any) -> JobDB:
        """The database of a data folder (``DATA/jobs.db``)."""
        return cls(Path(data_dir) / DB_NAME, **kwargs)

    @property
    def data_dir(self) -> Path:
        """The folder holding the database, the job folders and the object store."""
        return self.path.parent

    # ------------------------------------------------------------------ plumbing

    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> JobDB:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextlib.contextmanager
    def _errors(self, doing: str) -> Iterator[None]:
        try:
            yield
        except sqlite3.Error as exc:
            raise self._translate(exc, doing) from exc

    def _translate(self, exc: sqlite3.Error, doing: str) -> DatabaseError:
        text = str(exc).lower()
        where = f"The job database {self.path}"
        if "locked" in text or "busy" in text:
            return DatabaseError(
                f"{where} is locked: another process held its write lock for more than "
                f"{self.timeout:g} s while this one tried to {doing}.",
                "Wait and retry; if it stays locked, find the process that keeps it open "
                "(a stuck embroform process or a database browser) and stop it.",
            )
        if "not a database" in text or "malformed" in text or "corrupt" in text:
            return DatabaseError(
                f"{where} is corrupted ({exc}).",
                f"Restore it from a backup, or move it aside to start an empty one; the job "
                f"folders in {self.data_dir / 'jobs'} are not touched.",
            )
        if "unable to open" in text or "readonly" in text or "read-only" in text:
            return DatabaseError(
                f"{where} cannot be opened for writing ({exc}).",
                "Check that the folder exists and that you may write to it, or choose "
                "another one with --data-dir.",
            )
        return DatabaseError(f"{where} failed to {doing}: {str(exc).rstrip('.')}.", "Rerun with --debug for details.")

    def _migrate(self) -> None:
        found = schema_version(self.db)
        if found > SCHEMA_VERSION:
            raise DatabaseError(
                f"The job database {self.path} has schema version {found}, newer than this "
                f"embroform knows ({SCHEMA_VERSION}).",
                "Upgrade embroform, or use another --data-dir.",
            )
        if found < SCHEMA_VERSION or migrations.pending(self.db):
            # Switching to WAL needs an exclusive lock that SQLite does not wait
            # for when another connection is switching at the same moment.
            self._retry_locked(self._enable_wal, "switch the database to WAL mode")
            with self.write("migrate the schema"):
                migrations.apply(self.db)

    @contextlib.contextmanager
    def write(self, doing: str = "write") -> Iterator[sqlite3.Connection]:
        """One ``BEGIN IMMEDIATE`` transaction; commits on success, rolls back on error.

        Yields
        ------
        sqlite3.Connection
            The connection, for ``execute`` calls inside the transaction.
        """
        self._begin_immediate(doing)
        try:
            with self._errors(doing):
                yield self.conn
        except BaseException:
            if self.conn.in_transaction:
                self.conn.execute("ROLLBACK")
            raise
        with self._errors(doing):
            self.conn.execute("COMMIT")

    def _enable_wal(self) -> None:
        if self.conn.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
            self.db.enable_wal()

    def _begin_immediate(self, doing: str) -> None:
        self._retry_locked(lambda: self.conn.execute("BEGIN IMMEDIATE"), doing)

    def _retry_locked(self, action: Callable[[], object], doing: str) -> None:
        """Run ``action``, retrying while the database is locked, up to ``timeout``.

        SQLite's own busy handler sleeps in growing steps (up to 100 ms) and
        convoys under many writers; retry here with short random pauses instead.
        """
        deadline = time.monotonic() + self.timeout
        pause = 0.0005
        while True:
            try:
                action()
                return
            except sqlite3.OperationalError as exc:
                text = str(exc).lower()
                if ("locked" not in text and "busy" not in text) or time.monotonic() >= deadline:
                    raise self._translate(exc, doing) from exc
            time.sleep(random.uniform(0.0, pause))
            pause = min(pause * 2.0, 0.01)

    def query(self, sql: str, params: tuple | list | dict = ()) -> list[dict[str, Any]]:
        """Rows of a read query as dicts (JSON columns decoded)."""
        with self._errors("read"):
            return [_decode(r) for r in self.conn.execute(sql, params).fetchall()]

    def event(
        self,
        job_id: int | None,
        kind: str,
        *,
        step: str | None = None,
        from_state: str | None = None,
        to_state: str | None = None,
        actor: str | None = None,
        **detail: Any,
    ) -> None:
        """Append one audit event. Call inside :meth:`write`, with the change it records."""
        if not self.conn.in_transaction:
            raise RuntimeError("JobDB.event must be called inside JobDB.write()")
        self.conn.execute(
            "INSERT INTO events (job_id, step, at, actor, kind, from_state, to_state, detail) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (job_id, step, now(), actor or self.actor, kind, from_state, to_state,
             json.dumps(detail, default=str, sort_keys=True)),
        )

    # ------------------------------------------------------------------ reading

    def job(self, job_id: int) -> dict[str, Any]:
        """One job row; raises :class:`JobNotFound`."""
        rows = self.query("SELECT * FROM jobs WHERE id = ?", (int(job_id),))
        if not rows:
            raise JobNotFound(f"There is no job {job_id} in {self.path}.", "List the jobs with: embroform jobs")
        return rows[0]

    def jobs(self, *, state: str | None = None, batch_id: str | None = None) -> list[dict[str, Any]]:
        """Job rows, newest last, optionally filtered by state or batch."""
        sql, args = "SELECT * FROM jobs WHERE 1 = 1", []
        if state:
            sql += " AND state = ?"
            args.append(state)
        if batch_id:
            sql += " AND batch_id = ?"
            args.append(batch_id)
        return self.query(sql + " ORDER BY id", args)

    def steps(self, job_id: int) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM steps WHERE job_id = ? ORDER BY seq", (int(job_id),))

    def step(self, job_id: int, name: str) -> dict[str, Any]:
        rows = self.query("SELECT * FROM steps WHERE job_id = ? AND name = ?", (int(job_id), str(name)))
        if not rows:
            raise JobNotFound(f"Job {job_id} has no step '{name}'.", "Steps: " + ", ".join(ALL_STEPS) + ".")
        return rows[0]

    def events(self, job_id: int | None = None) -> list[dict[str, Any]]:
        if job_id is None:
            return self.query("SELECT * FROM events ORDER BY id")
        return self.query("SELECT * FROM events WHERE job_id = ? ORDER BY id", (int(job_id),))

    def events_after(self, after_id: int = 0, limit: int = 500) -> list[dict[str, Any]]:
        """Events with ``id > after_id``, oldest first (for following the log)."""
        return self.query("SELECT * FROM events WHERE id > ? ORDER BY id LIMIT ?", (int(after_id), int(limit)))

    def artifacts(self, job_id: int) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM artifacts WHERE job_id = ? ORDER BY id", (int(job_id),))

    def counts(self) -> dict[str, int]:
        """Number of jobs per state."""
        return {r["state"]: r["n"] for r in self.query("SELECT state, COUNT(*) AS n FROM jobs GROUP BY state")}

    # --------------------------------------------------------- materials, devices

    def materials(self) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM materials ORDER BY key")

    def material(self, key: str) -> dict[str, Any]:
        rows = self.query("SELECT * FROM materials WHERE key = ?", (key,))
        if not rows:
            keys = ", ".join(m["key"] for m in self.materials())
            raise JobNotFound(f"Unknown material '{key}'.", f"Use one of: {keys}.")
        return rows[0]

    def update_material(self, key: str, **fields: Any) -> dict[str, Any]:
        """Edit a material (for example its ``cut`` laser setting, a dict); one event."""
        allowed = {"name", "thickness_mm", "weight_g_m2", "bending_rigidity_mN_m", "cut", "engrave"}
        bad = set(fields) - allowed
        if bad:
            raise JobNotFound(f"Materials have no field {', '.join(sorted(bad))}.", f"Editable: {', '.join(sorted(allowed))}.")
        before = self.material(key)
        values = {k: json.dumps(v) if isinstance(v, dict) else v for k, v in fields.items()}
        values["updated_at"] = now()
        with self.write("edit a material"):
            sets = ", ".join(f"{k} = ?" for k in values)
            self.conn.execute(f"UPDATE materials SET {sets} WHERE key = ?", (*values.values(), key))
            self.event(None, "material_edited", material=key,
                       before={k: before[k] for k in fields}, after=fields)
        return self.material(key)

    def add_device(self, name: str, kind: str, *, model: str = "", connection: str = "", settings: dict | None = None) -> int:
        """Register a machine (or return the id of the one with that name)."""
        with self.write("register a device"):
            row = self.conn.execute("SELECT id FROM devices WHERE name = ?", (name,)).fetchone()
            if row:
                return int(row[0])
            cur = self.conn.execute(
                "INSERT INTO devices (name, kind, model, connection, settings, created_at) VALUES (?, ?, ?, ?, ?, ?)",
                (name, kind, model, connection, json.dumps(settings or {}), now()),
            )
            self.event(None, "device_added", device=name, device_kind=kind, model=model)
            return int(cur.lastrowid)

    def devices(self) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM devices ORDER BY id")

    def setting(self, key: str, default: Any = None) -> Any:
        rows = self.query("SELECT value FROM settings WHERE key = ?", (key,))
        return rows[0]["value"] if rows else default

    def set_setting(self, key: str, value: Any) -> None:
        with self.write("change a setting"):
            self.conn.execute("INSERT OR REPLACE INTO settings (key, value) VALUES (?, ?)", (key, json.dumps(value)))
            self.event(None, "setting_changed", key=key, value=value)
