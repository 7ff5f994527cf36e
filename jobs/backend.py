"""The two database servers behind :class:`jobs.db.JobDB`: SQLite (embedded) and PostgreSQL.

The job database's SQL is written once, in SQLite's dialect with ``?``
placeholders, in the subset both servers share (``RETURNING``,
``ON CONFLICT``). A backend supplies what differs:

- opening a connection, and for PostgreSQL a thin adapter
  (:class:`PgConnection`) that turns ``?`` into psycopg's ``%s`` and returns
  rows that read by index and by name like :class:`sqlite3.Row`;
- starting a write transaction (:meth:`Sqlite.begin`, :meth:`Postgres.begin`);
- the row-locking suffixes a claim needs (``FOR UPDATE SKIP LOCKED`` on
  PostgreSQL, nothing on SQLite, whose writers are serialised anyway);
- the schema's migrations (:mod:`jobs.schema` in the backend's DDL);
- translating the driver's errors into :class:`~jobs.errors.DatabaseError`.

Write transactions on PostgreSQL keep SQLite's guarantees. A write takes a
transaction-level advisory lock, exclusive by default, so a write that reads
and then changes a row sees the same serial world as under SQLite's
``BEGIN IMMEDIATE``. Writes on the compute lease path (claim, renew, results:
:mod:`jobs.queue`) take the same lock *shared*: they run side by side and
coordinate by locking the job's row (``SKIP LOCKED`` when claiming,
``FOR UPDATE`` when checking a fencing token).
"""

from __future__ import annotations

import contextlib
import functools
import random
import sqlite3
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, urlencode, urlsplit

from sqlite_utils import Database

from .errors import DatabaseError
from .schema import (
    MIGRATIONS,
    MIXED_CASE_COLUMNS,
    SCHEMA_VERSION,
    PgDdl,
    migrations,
    pg_applied,
    pg_migrate,
    schema_version,
)

DB_NAME = "jobs.db"

SCHEMES = ("postgresql", "postgres")
"""URL schemes of a PostgreSQL database (``--database``, ``EMBROFORM_DATABASE``)."""

_BUSY_S = 0.05
"""SQLite's own wait for a lock once the database is open and in WAL mode (reads during recovery)."""

WRITE_LOCK = 0x656D62726F  # "embro"
"""The advisory lock key that PostgreSQL write transactions take (see the module docstring)."""

CONNECT_TIMEOUT_S = 10


def is_url(database: str | None) -> bool:
    """Whether ``database`` names a PostgreSQL server (a ``postgresql://`` URL)."""
    return bool(database) and urlsplit(str(database)).scheme in SCHEMES


def shown_url(url: str) -> str:
    """The URL without its password (for messages and logs)."""
    parts = urlsplit(url)
    netloc = parts.netloc
    if "@" in netloc:
        user, host = netloc.rsplit("@", 1)
        netloc = f"{user.split(':', 1)[0]}@{host}"
    query = urlencode([(k, "***" if k == "password" else v) for k, v in parse_qsl(parts.query)], safe="/")
    return f"{parts.scheme}://{netloc}{parts.path}" + (f"?{query}" if query else "")


class Sqlite:
    """One SQLite file in WAL mode (``DATA/jobs.db``).

    Parameters
    ----------
    path : Path
    timeout : float
        Seconds a write waits for another process's write lock.
    """

    name = "sqlite"
    skip_locked = ""
    for_update = ""
    errors: tuple[type[BaseException], ...] = (sqlite3.Error,)

    def __init__(self, path: Path, timeout: float) -> None:
        self.path, self.timeout = Path(path), timeout
        self.location = str(self.path)
        self.where = f"The job database {self.location}"
        self.db: Database | None = None

    def connect(self, errors: Callable[[str], Any]) -> sqlite3.Connection:
        """Open, set the pragmas and migrate; ``errors(doing)`` translates inside its block
        (:meth:`jobs.db.JobDB._errors`)."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with errors("open"):
            conn = sqlite3.connect(str(self.path), timeout=self.timeout, isolation_level=None)
        conn.row_factory = sqlite3.Row
        try:
            with errors("open"):
                self.db = Database(conn, execute_plugins=False)
                conn.execute("PRAGMA foreign_keys = ON")
                # FULL: a step marked 'started' is on disk before a machine is told anything.
                conn.execute("PRAGMA synchronous = FULL")
                self._migrate(conn)
                # From here a short driver wait: write transactions wait in begin(),
                # and in WAL mode readers are not blocked by writers.
                conn.execute(f"PRAGMA busy_timeout = {int(min(self.timeout, _BUSY_S) * 1000)}")
        except BaseException:
            conn.close()
            raise
        return conn

    def _migrate(self, conn: sqlite3.Connection) -> None:
        found = schema_version(self.db)
        if found > SCHEMA_VERSION:
            raise _too_new(self.where, found)
        if found < SCHEMA_VERSION or migrations.pending(self.db):
            # Switching to WAL needs an exclusive lock that SQLite does not wait
            # for when another connection is switching at the same moment.
            self._retry_locked(lambda: self._enable_wal(conn), "switch the database to WAL mode")
            self.begin(conn, "migrate the schema", shared=False)
            try:
                migrations.apply(self.db)
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                raise
            conn.execute("COMMIT")

    def _enable_wal(self, conn: sqlite3.Connection) -> None:
        if conn.execute("PRAGMA journal_mode").fetchone()[0].lower() != "wal":
            self.db.enable_wal()

    def begin(self, conn: sqlite3.Connection, doing: str, shared: bool) -> None:
        """``BEGIN IMMEDIATE``: every write takes the file's one write lock at its start."""
        self._retry_locked(lambda: conn.execute("BEGIN IMMEDIATE"), doing)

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
                    raise self.translate(exc, doing) from exc
            time.sleep(random.uniform(0.0, pause))
            pause = min(pause * 2.0, 0.01)

    def translate(self, exc: BaseException, doing: str) -> DatabaseError:
        text = str(exc).lower()
        where = self.where
        if "locked" in text or "busy" in text:
            return _locked(where, self.timeout, doing)
        if "not a database" in text or "malformed" in text or "corrupt" in text:
            return DatabaseError(
                f"{where} is corrupted ({exc}).",
                f"Restore it from a backup, or move it aside to start an empty one; the job "
                f"folders in {self.path.parent / 'jobs'} are not touched.",
            )
        if "unable to open" in text or "readonly" in text or "read-only" in text:
            return DatabaseError(
                f"{where} cannot be opened for writing ({exc}).",
                "Check that the folder exists and that you may write to it, or choose "
                "another one with --data-dir.",
            )
        return DatabaseError(f"{where} failed to {doing}: {str(exc).rstrip('.')}.", "Rerun with --debug for details.")


def _locked(where: str, timeout: float, doing: str) -> DatabaseError:
    return DatabaseError(
        f"{where} is locked: another process held its write lock for more than "
        f"{timeout:g} s while this one tried to {doing}.",
        "Wait and retry; if it stays locked, find the process that keeps it open "
        "(a stuck embroform process or a database browser) and stop it.",
    )


def _too_new(where: str, found: int) -> DatabaseError:
    return DatabaseError(
        f"{where} has schema version {found}, newer than this embroform knows ({SCHEMA_VERSION}).",
        "Upgrade embroform, or use another --data-dir or --database.",
    )


# ------------------------------------------------------------------ PostgreSQL


@functools.lru_cache(maxsize=512)
def pg_sql(sql: str) -> str:
    """SQLite-style SQL for psycopg: ``?`` becomes ``%s``, a literal ``%`` becomes ``%%``.

    Question marks and percent signs inside quoted strings are left alone.
    """
    out, quote = [], None
    for ch in sql:
        if quote:
            out.append("%%" if ch == "%" else ch)
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
            out.append(ch)
        elif ch == "?":
            out.append("%s")
        elif ch == "%":
            out.append("%%")
        else:
            out.append(ch)
    return "".join(out)


_CANONICAL = {c.lower(): c for c in MIXED_CASE_COLUMNS}
"""PostgreSQL folds unquoted names to lower case; rows give them back as the schema spells them."""


class PgRow:
    """A result row readable by position and by column name, like :class:`sqlite3.Row`."""

    __slots__ = ("_index", "_values")

    def __init__(self, index: dict[str, int], values: Sequence[Any]) -> None:
        self._index, self._values = index, values

    def __getitem__(self, key: int | str) -> Any:
        if isinstance(key, str):
            return self._values[self._index[key]]
        return self._values[key]

    def keys(self) -> list[str]:
        return list(self._index)

    def __iter__(self) -> Iterator[Any]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)


def _pg_rows(cursor: Any) -> Callable[[Sequence[Any]], PgRow]:
    names = [_CANONICAL.get(d.name, d.name) for d in (cursor.description or ())]
    index = {n: i for i, n in enumerate(names)}
    return lambda values: PgRow(index, values)


class PgConnection:
    """A psycopg connection (autocommit; transactions by explicit ``BEGIN``) that speaks ``?``."""

    def __init__(self, raw: Any) -> None:
        self.raw = raw

    def execute(self, sql: str, params: Sequence[Any] = ()) -> Any:
        """Run one statement; without parameters the text goes to the server as it is."""
        if params:
            return self.raw.execute(pg_sql(sql), tuple(params))
        return self.raw.execute(sql)

    def executemany(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        """One statement for many parameter rows, sent in one round trip (psycopg's pipeline)."""
        with self.raw.cursor() as cur:
            cur.executemany(pg_sql(sql), [tuple(r) for r in rows])

    @property
    def in_transaction(self) -> bool:
        from psycopg.pq import TransactionStatus

        return self.raw.info.transaction_status != TransactionStatus.IDLE

    def close(self) -> None:
        self.raw.close()


class Postgres:
    """A database on a PostgreSQL server, shared by every host of the shop.

    Parameters
    ----------
    url : str
        ``postgresql://USER[:PASSWORD]@HOST[:PORT]/DBNAME`` (libpq's URI form).
    timeout : float
        Seconds a write waits for a lock (PostgreSQL's ``lock_timeout``).
    """

    name = "postgresql"
    skip_locked = " FOR UPDATE SKIP LOCKED"
    for_update = " FOR UPDATE"

    def __init__(self, url: str, timeout: float) -> None:
        import psycopg

        self.url, self.timeout = url, timeout
        self.location = shown_url(url)
        self.where = f"The job database {self.location}"
        self.errors = (psycopg.Error,)

    def connect(self, errors: Callable[[str], Any]) -> PgConnection:
        """Connect, set the lock timeout and migrate (see :meth:`Sqlite.connect`)."""
        import psycopg

        with errors("open"):
            raw = psycopg.connect(self.url, autocommit=True, row_factory=_pg_rows,
                                  connect_timeout=CONNECT_TIMEOUT_S, application_name="embroform")
        conn = PgConnection(raw)
        try:
            with errors("open"):
                conn.execute(f"SET lock_timeout = {int(self.timeout * 1000)}")
                self._migrate(conn)
        except BaseException:
            conn.close()
            raise
        return conn

    def _migrate(self, conn: PgConnection) -> None:
        """Apply pending migrations under the exclusive write lock (a current schema takes no lock)."""
        found = pg_applied(conn)
        if len(found) > SCHEMA_VERSION:
            raise _too_new(self.where, len(found))
        if found >= {name for name, _ in MIGRATIONS}:
            return
        self.begin(conn, "migrate the schema", shared=False)
        try:
            pg_migrate(PgDdl(conn))
        except BaseException:
            with contextlib.suppress(*self.errors):
                conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    def begin(self, conn: PgConnection, doing: str, shared: bool) -> None:
        conn.execute("BEGIN")
        lock = "pg_advisory_xact_lock_shared" if shared else "pg_advisory_xact_lock"
        conn.execute(f"SELECT {lock}({WRITE_LOCK})")

    def translate(self, exc: BaseException, doing: str) -> DatabaseError:
        import psycopg
        from psycopg import errors as pe

        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        where = self.where
        if isinstance(exc, pe.LockNotAvailable):
            return _locked(where, self.timeout, doing)
        if isinstance(exc, psycopg.OperationalError) and doing == "open":
            if "does not exist" in first and "database" in first:
                return DatabaseError(f"{where} does not exist on its server ({first}).",
                                     "Create it (createdb NAME, or CREATE DATABASE as the server's admin) "
                                     "or correct the database name in --database / EMBROFORM_DATABASE.")
            if "password" in first or "authentication" in first:
                return DatabaseError(f"{where} refused the login ({first}).",
                                     "Check the user and password in --database / EMBROFORM_DATABASE "
                                     "(or ~/.pgpass) and the server's pg_hba.conf.")
            return DatabaseError(
                f"{where} cannot be reached: {first}.",
                "Check that the PostgreSQL server runs and accepts connections from this host (host, port, "
                "firewall), and the URL in --database / EMBROFORM_DATABASE; without either option embroform "
                "uses the SQLite database in the data folder.")
        if isinstance(exc, (psycopg.OperationalError, psycopg.InterfaceError)):
            return DatabaseError(f"{where} lost its connection while trying to {doing} ({first}).",
                                 "Check the server and the network, then retry; a worker's job is "
                                 "reclaimed by another once its lease runs out.")
        return DatabaseError(f"{where} failed to {doing}: {first.rstrip('.')}.", "Rerun with --debug for details.")


def open_backend(data_dir: Path, database: str | None, timeout: float) -> Sqlite | Postgres:
    """The backend for a data folder and an optional ``postgresql://`` URL.

    Raises
    ------
    DatabaseError
        For a ``database`` that is neither empty nor a PostgreSQL URL.
    """
    if not database:
        return Sqlite(Path(data_dir) / DB_NAME, timeout)
    if not is_url(database):
        raise DatabaseError(f"'{shown_url(str(database))}' is not a PostgreSQL URL.",
                            "Give --database postgresql://USER@HOST:PORT/DBNAME (or set EMBROFORM_DATABASE), "
                            "or leave it out to use the SQLite database in the data folder.")
    return Postgres(str(database), timeout)

