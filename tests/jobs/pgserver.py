"""A PostgreSQL server for the tests: the one in the environment, or a throw-away one started here.

:func:`start` looks, in order, for

1. a server named by libpq's environment (``PGHOST``/``PGPORT``/``PGUSER``/
   ``PGPASSWORD``, as ``pg_virtualenv`` sets them in CI);
2. PostgreSQL's server programs (``initdb``, ``pg_ctl``) on this machine: it
   makes a cluster in a temporary folder, with fsync off, listening on a
   socket in that folder only, and stops and removes it at the end (as root,
   it runs them as the ``postgres`` user, since PostgreSQL refuses root);

and otherwise says why there is none, which the tests report as their skip reason.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import subprocess
import tempfile
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlencode

ENV_KEYS = ("PGHOST", "PGPORT", "PGUSER", "PGPASSWORD")


@dataclass
class Server:
    """A reachable server and, if started here, how to stop it."""

    params: dict[str, str]
    """libpq connection keywords (host, port, user, password) without a database."""
    stop: list[str] = field(default_factory=list)
    folder: Path | None = None

    def url(self, dbname: str) -> str:
        """``postgresql:///DBNAME?host=…&port=…`` (a socket folder works as host)."""
        return f"postgresql:///{dbname}?{urlencode(self.params, safe='/')}"

    def admin(self):
        import psycopg

        return psycopg.connect(self.url("postgres"), autocommit=True, connect_timeout=10)

    def create_database(self) -> str:
        """A new empty database; returns its URL."""
        name = f"t_{uuid.uuid4().hex[:16]}"
        with self.admin() as conn:
            conn.execute(f"CREATE DATABASE {name}")
            # A test database need not survive a crash of its server: commits do not wait for the disk.
            conn.execute(f"ALTER DATABASE {name} SET synchronous_commit = off")
        return self.url(name)

    def drop_database(self, url: str) -> None:
        name = url.split("///", 1)[1].split("?", 1)[0]
        with self.admin() as conn:
            conn.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")

    def close(self) -> None:
        if self.stop:
            subprocess.run(self.stop, capture_output=True, timeout=60)
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)


def _from_env() -> Server | None:
    if not os.environ.get("PGHOST"):
        return None
    params = {k.lower()[2:]: os.environ[k] for k in ENV_KEYS if os.environ.get(k)}
    return Server(params)


def _binaries() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).parent if initdb else None


def _start_own(bindir: Path) -> Server:
    folder = Path(tempfile.mkdtemp(prefix="embroform-pg-"))
    as_user: list[str] = []
    user = pwd.getpwuid(os.getuid()).pw_name
    if os.getuid() == 0:
        postgres = pwd.getpwnam("postgres")  # KeyError: no such user
        os.chown(folder, postgres.pw_uid, postgres.pw_gid)
        as_user, user = ["runuser", "-u", "postgres", "--"], "postgres"
    data = folder / "data"
    subprocess.run([*as_user, str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", user, "-E", "UTF8"],
                   check=True, capture_output=True, timeout=120)
    port = "54329"
    options = (f"-k {folder} -p {port} -c listen_addresses='' -c fsync=off -c synchronous_commit=off "
               "-c full_page_writes=off -c max_connections=200")
    subprocess.run([*as_user, str(bindir / "pg_ctl"), "-D", str(data), "-o", options, "-l", str(folder / "log"),
                    "-w", "-t", "60", "start"], check=True, capture_output=True, timeout=90)
    stop = [*as_user, str(bindir / "pg_ctl"), "-D", str(data), "-m", "immediate", "-w", "stop"]
    return Server({"host": str(folder), "port": port, "user": user}, stop, folder)


def start() -> tuple[Server | None, str]:
    """A server for the tests, or ``None`` and the reason there is none."""
    try:
        import psycopg  # noqa: F401
    except ImportError as exc:
        return None, f"psycopg is not installed ({exc})"
    server = _from_env()
    if server is None:
        bindir = _binaries()
        if bindir is None:
            return None, ("no PostgreSQL server: PGHOST is not set and no initdb was found "
                          "(install Debian's postgresql package, or run the tests under pg_virtualenv)")
        try:
            server = _start_own(bindir)
        except (OSError, KeyError, subprocess.SubprocessError) as exc:
            detail = getattr(exc, "stderr", b"") or b""
            return None, f"could not start PostgreSQL from {bindir}: {exc} {detail.decode(errors='replace')[-300:]}"
    try:
        server.admin().close()
    except Exception as exc:  # noqa: BLE001 - any failure to reach it is the skip reason
        server.close()
        return None, f"the PostgreSQL server {server.params} cannot be reached: {exc}"
    return server, ""
