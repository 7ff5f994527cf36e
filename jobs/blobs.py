"""Job files for hosts that share a PostgreSQL job database but not a folder.

On PostgreSQL every file the job table records (the submitted mesh, each
artifact) is also stored in the ``blobs`` table by its SHA-256, in the
transaction that records it. A host whose data folder lacks a file, or holds
different bytes, fetches it (:func:`local_copy`): the bytes are checked
against the recorded hash before they are written into the host's data
folder, and a station checks every file it streams or delivers the same way
(:func:`verified_files`). On SQLite (one host) the data folder is the store;
the hash is still checked before a machine gets a file.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from .db import JobDB, now
from .errors import JobError
from .files import sha256_file, store_object


def shared(db: JobDB) -> bool:
    """Whether files must travel through the database (a PostgreSQL job database)."""
    return bool(db.database)


def put(db: JobDB, path: Path, sha: str) -> None:
    """Inside a write, on a shared database: keep ``path``'s bytes under their hash (once)."""
    if not shared(db):
        return
    data = Path(path).read_bytes()
    db.conn.execute("INSERT INTO blobs (sha256, size, content, created_at) VALUES (?, ?, ?, ?) "
                    "ON CONFLICT DO NOTHING", (sha, len(data), data, now()))


def local_copy(db: JobDB, rel: str, sha: str) -> Path:
    """The file ``rel`` (relative to the data folder) with the bytes of hash ``sha``, on this host.

    A missing or different local file is fetched from the database (shared
    databases only) and checked against ``sha`` before it is written.

    Raises
    ------
    JobError
        If the local file differs and there is no good stored copy.
    """
    path = db.data_dir / rel
    if path.is_file() and sha256_file(path) == sha:
        return path
    if not shared(db):
        state = "differs from" if path.exists() else "is missing, unlike"
        raise JobError(f"The job file {path} {state} the one recorded (sha256 {sha[:16]}…).",
                       "Recompute the job (embroform retry ID, or step ID redo compute) to make it again.")
    rows = db.query("SELECT content FROM blobs WHERE sha256 = ?", (sha,))
    data = bytes(rows[0]["content"]) if rows else None
    if data is None or hashlib.sha256(data).hexdigest() != sha:
        why = "has no stored copy" if data is None else "has a damaged stored copy"
        raise JobError(f"The job file {rel} (sha256 {sha[:16]}…) {why} in {db.backend.location}.",
                       "Recompute the job (embroform retry ID) on a host that can write to the database.")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.fetch")
    tmp.write_bytes(data)
    os.replace(tmp, path)
    store_object(db.data_dir, path, sha)
    return path


def verified_files(db: JobDB, job_id: int, rels: list[str]) -> list[Path]:
    """Local, hash-checked copies of a job's recorded files (paths relative to the data folder).

    A path the job table has no record of (a simulator's placeholder) is
    passed through as it is.
    """
    from .queue import current_artifacts

    recorded = {a["path"]: a["sha256"] for a in current_artifacts(db, job_id)}
    return [local_copy(db, rel, recorded[rel]) if rel in recorded else db.data_dir / rel for rel in rels]
