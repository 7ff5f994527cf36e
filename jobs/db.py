"""The job database: SQLite in the data folder, or a shared PostgreSQL database.

:class:`JobDB` owns one connection (use one per thread or process). Every
change goes through :meth:`JobDB.write`, one transaction that takes the
database's write lock at its start (``BEGIN IMMEDIATE`` on SQLite, an advisory
lock on PostgreSQL; :mod:`jobs.backend`), so two writers never both read a
row and then both change it.

The driver's low-level errors are translated into :class:`~jobs.errors.DatabaseError`
with a message naming the database and what to do (locked, corrupted, too
new, server unreachable).
"""

from __future__ import annotations

import contextlib
import getpass
import json
import os
import socket
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from .backend import DB_NAME, Postgres, Sqlite, open_backend
from .errors import JobNotFound
from .states import ALL_STEPS

__all__ = ["DB_NAME", "JobDB", "default_actor", "now"]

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


def _decode(row: Mapping[str, Any]) -> dict[str, Any]:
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
        The SQLite file (created with its folder if missing); with ``database``,
        a file in the data folder, which is its parent.
    timeout : float
        Seconds to wait for another process's write lock before giving up with
        a :class:`DatabaseError` that says the database is locked.
    actor : str, optional
        Who is writing (recorded on events); default ``user@host:pid``.
    database : str, optional
        A ``postgresql://`` URL: the jobs live on that server instead of in the
        SQLite file; the data folder keeps this host's job files.
    """

    def __init__(self, path: str | Path, *, timeout: float = 10.0, actor: str | None = None,
                 database: str | None = None) -> None:
        self.path = Path(path)
        self.timeout = timeout
        self.actor = actor or default_actor()
        self.database = database or None
        self.backend: Sqlite | Postgres = open_backend(self.path.parent, self.database, timeout)
        if isinstance(self.backend, Postgres):
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self.conn = self.backend.connect(self._errors)

    @classmethod
    def in_folder(cls, data_dir: str | Path, **kwargs: Any) -> JobDB:
        """The database of a data folder (``DATA/jobs.db``, or ``database=URL``)."""
        return cls(Path(data_dir) / DB_NAME, **kwargs)

    def reopen(self, *, actor: str | None = None) -> JobDB:
        """Another connection to the same database (for a thread of this process)."""
        return JobDB(self.path, timeout=self.timeout, actor=actor or self.actor, database=self.database)

    @property
    def data_dir(self) -> Path:
        """The folder holding this host's job folders and object store (and the SQLite file)."""
        return self.path.parent

    @property
    def where(self) -> str:
        """``The job database FILE|URL`` (without a password), for messages."""
        return self.backend.where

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
        except self.backend.errors as exc:
            raise self.backend.translate(exc, doing) from exc

    @contextlib.contextmanager
    def write(self, doing: str = "write", *, shared: bool = False) -> Iterator[Any]:
        """One write transaction; commits on success, rolls back on error.

        Parameters
        ----------
        shared : bool
            On PostgreSQL, take the write lock shared: for the compute lease
            path, whose writes lock the job's row themselves (:mod:`jobs.backend`).

        Yields
        ------
        connection
            The connection, for ``execute`` calls inside the transaction.
        """
        try:
            with self._errors(doing):
                self.backend.begin(self.conn, doing, shared)
            with self._errors(doing):
                yield self.conn
        except BaseException:
            if self.conn.in_transaction:
                with contextlib.suppress(*self.backend.errors):  # a lost connection rolled back already
                    self.conn.execute("ROLLBACK")
            raise
        with self._errors(doing):
            self.conn.execute("COMMIT")

    def insert(self, sql: str, params: tuple | list = ()) -> int:
        """Run an ``INSERT`` inside :meth:`write` and return the new row's ``id``."""
        return int(self.conn.execute(f"{sql} RETURNING id", params).fetchone()[0])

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
            raise JobNotFound(f"There is no job {job_id} in {self.backend.location}.",
                              "List the jobs with: embroform jobs")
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
            device_id = self.insert(
                "INSERT INTO devices (name, kind, model, connection, settings, created_at) VALUES (?, ?, ?, ?, ?, ?)",
                (name, kind, model, connection, json.dumps(settings or {}), now()),
            )
            self.event(None, "device_added", device=name, device_kind=kind, model=model)
            return device_id

    def devices(self) -> list[dict[str, Any]]:
        return self.query("SELECT * FROM devices ORDER BY id")

    def setting(self, key: str, default: Any = None) -> Any:
        rows = self.query("SELECT value FROM settings WHERE key = ?", (key,))
        return rows[0]["value"] if rows else default

    def set_setting(self, key: str, value: Any) -> None:
        with self.write("change a setting"):
            self.conn.execute("INSERT INTO settings (key, value) VALUES (?, ?) "
                              "ON CONFLICT (key) DO UPDATE SET value = excluded.value", (key, json.dumps(value)))
            self.event(None, "setting_changed", key=key, value=value)
