"""Submitting jobs, claiming them with a lease, and recording a worker's results.

Claiming is one write transaction around an ``UPDATE … RETURNING``: the row is
chosen and taken under SQLite's write lock, or on PostgreSQL locked with
``FOR UPDATE SKIP LOCKED`` (claimers skip each other's rows instead of
waiting), so no job is claimed twice.
A claim gives a :class:`Lease` with a *fencing token* (the job's ``token``
column, incremented on every claim). Every later write of the worker checks
the token; once the lease expired and another worker reclaimed the job, the
first worker's writes raise :class:`~jobs.errors.LeaseLost` and change nothing.
"""

from __future__ import annotations

import glob
import json
import os
import shutil
import uuid
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from embroform.errors import EmbroFormError
from embroform.params import (
    DEFAULT_HOOP,
    DEFAULT_MATERIAL,
    MATERIALS,
    params_from_recipe,
    parse_hoop,
)

from . import blobs, states
from .db import JobDB, now
from .errors import JobError, LeaseLost, SubmitError, TransitionError
from .files import (
    MAX_MESH_BYTES,
    artifact_kind,
    check_inside,
    job_folder_name,
    mesh_extension,
    relative_to_data,
    sha256_file,
    staging_copy,
    store_object,
)
from .instructions import step_instructions
from .states import ALL_STEPS, STEP_KIND, JobState, StepName

DEFAULT_LEASE_S = 30.0

GIVE_BACK_LIMIT = 3
"""Computations of a job that may stall or crash (see :func:`give_back`): the last one fails the job."""


@dataclass(frozen=True)
class MeshInput:
    """A mesh file that passed every submit-time check.

    Attributes
    ----------
    path : Path
        Resolved path of the file.
    sha256 : str
        SHA-256 of its bytes.
    ext : str
        Its (whitelisted) extension, lower case.
    name : str
        Display name (file stem); never used to build a file name.
    """

    path: Path
    sha256: str
    ext: str
    name: str


@dataclass(frozen=True)
class Submission:
    """What :func:`submit` queued.

    Attributes
    ----------
    job_ids : tuple of int
    batch_id : str or None
        Set when a folder, a glob or several meshes were submitted together.
    """

    job_ids: tuple[int, ...]
    batch_id: str | None


@dataclass(frozen=True)
class Lease:
    """A worker's claim on a job.

    Attributes
    ----------
    job_id : int
    token : int
        Fencing token; writes with an older token are rejected.
    owner : str
        Who holds it (``worker@host:pid``).
    expires : float
        Epoch seconds; after this another worker may reclaim the job.
    attempt : int
        How many times the job has been claimed, this claim included.
    reclaimed_from : str or None
        The previous owner whose lease had expired, if this was a reclaim.
    """

    job_id: int
    token: int
    owner: str
    expires: float
    attempt: int
    reclaimed_from: str | None = None


# ------------------------------------------------------------------- submitting


def available_stages() -> tuple[str, ...]:
    """Stages this pipeline build implements (imported late: the pipeline is heavy to import)."""
    from embroform.pipeline import available_stages as stages

    return stages()


def all_stages() -> tuple[str, ...]:
    """Every stage name of the pipeline, in order."""
    from embroform.pipeline import STAGES

    return STAGES


def mesh_roots(db: JobDB) -> list[Path]:
    """Folders meshes may be submitted from.

    ``$EMBROFORM_MESH_ROOTS`` (separated by ``os.pathsep``), else the database
    setting ``mesh_roots``, else the current folder and the home folder.
    """
    env = os.environ.get("EMBROFORM_MESH_ROOTS")
    if env:
        return [Path(p).expanduser() for p in env.split(os.pathsep) if p]
    stored = db.setting("mesh_roots")
    if stored:
        return [Path(p).expanduser() for p in stored]
    return [Path.cwd(), Path.home()]


def expand_inputs(inputs: Iterable[str | Path]) -> tuple[list[Path], bool]:
    """Files named by the inputs (a folder: its mesh files; a glob: its matches).

    Returns
    -------
    files : list of Path
    is_batch : bool
        True for a folder, a glob, or more than one file.
    """
    files: list[Path] = []
    batch = False
    for item in inputs:
        text = str(item)
        p = Path(text).expanduser()
        if p.is_dir():
            batch = True
            found = sorted(q for q in p.iterdir() if q.is_file() and not q.name.startswith("."))
            found = [q for q in found if _readable_ext(q)]
            if not found:
                raise SubmitError(f"The folder '{p}' contains no mesh files.", "Mesh files end in .obj, .stl, .ply, .off, .glb or .gltf.")
            files.extend(found)
        elif not p.exists() and any(c in text for c in "*?["):
            batch = True
            found = sorted(Path(q) for q in glob.glob(os.path.expanduser(text)) if Path(q).is_file())
            if not found:
                raise SubmitError(f"The pattern '{text}' matches no file.", "Check the pattern (quote it so the shell does not expand it first).")
            files.extend(found)
        else:
            files.append(p)
    if not files:
        raise SubmitError("No mesh was given.", "Name one or more mesh files, a folder or a glob.")
    return files, batch or len(files) > 1


def _readable_ext(path: Path) -> bool:
    try:
        mesh_extension(path)
    except SubmitError:
        return False
    return True


def shown_path(path: str | Path) -> str:
    """A path as text for the database and the screen: bytes that are not UTF-8 become U+FFFD."""
    return os.fsencode(path).decode("utf-8", "replace")


def check_mesh(path: Path, roots: list[Path], *, repair: bool = False) -> MeshInput:
    """Every submit-time check of one mesh file; raises :class:`SubmitError`."""
    real = check_inside(path, roots)
    if not real.is_file():
        raise SubmitError(f"The mesh file '{path}' does not exist or is not a file.", "Check the path.")
    ext = mesh_extension(real)
    size = real.stat().st_size
    if size > MAX_MESH_BYTES:
        raise SubmitError(f"The mesh file '{path}' is {size / 2**20:.0f} MiB, larger than the "
                          f"{MAX_MESH_BYTES / 2**20:.0f} MiB allowed.", "Decimate the mesh first.")
    from embroform.mesh import load_mesh
    from embroform.params import MeshParams

    try:
        load_mesh(real, MeshParams(subdivide=0), repair=repair)  # validation only: no need to subdivide
    except EmbroFormError as exc:
        raise SubmitError(f"The mesh '{path}' was refused: {exc.message}", exc.hint) from exc
    return MeshInput(real, sha256_file(real), ext, shown_path(real.stem)[:80])


def _check_options(db: JobDB, material: str, hoop: str, priority: int, until: str | None) -> str:
    try:
        mat = db.material(material)
    except JobError as exc:
        raise SubmitError(exc.message, exc.hint) from exc
    if mat["preset"] not in MATERIALS:
        raise SubmitError(f"Material '{material}' has no pipeline preset.", f"Presets: {', '.join(MATERIALS)}.")
    try:
        h = parse_hoop(hoop)
    except EmbroFormError as exc:
        raise SubmitError(exc.message, exc.hint) from exc
    if not isinstance(priority, int):
        raise SubmitError(f"Priority must be an integer, not {priority!r}.")
    if until is not None and until not in all_stages():
        raise SubmitError(f"Unknown stage '{until}'.", f"Use one of: {', '.join(all_stages())}.")
    if until is not None and until not in available_stages():
        raise SubmitError(f"Stage '{until}' is not available in this version of the pipeline.",
                          f"Available stages: {', '.join(available_stages())}.")
    return h.name if h.name != "custom" else f"{h.width_mm:g}x{h.height_mm:g}"


def submit(
    db: JobDB,
    inputs: Iterable[str | Path],
    *,
    material: str = DEFAULT_MATERIAL,
    hoop: str = DEFAULT_HOOP,
    priority: int = 0,
    until: str | None = None,
    repair: bool = False,
    recipe: dict[str, Any] | None = None,
    roots: list[Path] | None = None,
) -> Submission:
    """Check and queue one or many meshes; all or nothing.

    Every mesh is checked (inside an allowed folder, a readable mesh format,
    loadable and valid) and every option (material, hoop, stage, the recipe of
    :data:`embroform.params.RECIPE_KEYS`) before anything is written; then all
    jobs are inserted in one transaction. The worker builds the job's
    parameters from the stored recipe with the same builder as ``embroform run``.

    Raises
    ------
    SubmitError
        For the first refused input or option; nothing is queued.
    """
    spec = _check_options(db, material, hoop, priority, until)
    recipe = dict(recipe or {})
    try:
        params_from_recipe(recipe, hoop=spec, material=db.material(material)["preset"])
    except EmbroFormError as exc:
        raise SubmitError(exc.message, exc.hint) from exc
    files, is_batch = expand_inputs(inputs)
    allowed = roots if roots is not None else mesh_roots(db)
    meshes = [check_mesh(f, allowed, repair=repair) for f in files]
    params = {"until": until, "repair": bool(repair), **recipe}
    return enqueue(db, meshes, material=material, hoop=spec, priority=priority,
                   params=params, batch_id=uuid.uuid4().hex[:12] if is_batch else None)


def enqueue(
    db: JobDB,
    meshes: list[MeshInput],
    *,
    material: str = DEFAULT_MATERIAL,
    hoop: str = DEFAULT_HOOP,
    priority: int = 0,
    params: dict[str, Any] | None = None,
    batch_id: str | None = None,
) -> Submission:
    """Insert checked meshes as queued jobs in one transaction (see :func:`submit`).

    Each job gets its folder with a copy of the mesh; if anything fails, the
    transaction is rolled back and the folders made so far are removed.
    """
    mat = db.material(material)
    hoop_obj = parse_hoop(hoop)
    params = params or {"until": None, "seed": 0, "repair": False}
    made: list[Path] = []
    ids: list[int] = []
    t = now()
    try:
        with db.write("queue jobs") as conn:
            for m in meshes:
                job_id = db.insert(
                    "INSERT INTO jobs (batch_id, name, mesh_path, mesh_sha256, mesh_file, folder, params, "
                    "material, hoop, priority, state, created_at, updated_at) "
                    "VALUES (?, ?, ?, ?, '', '', ?, ?, ?, ?, 'queued', ?, ?)",
                    (batch_id, m.name, shown_path(m.path), m.sha256, json.dumps(params), material, hoop,
                     int(priority), t, t),
                )
                folder = Path("jobs") / job_folder_name(job_id, m.sha256)
                mesh_file = folder / "input" / f"mesh{m.ext}"
                target = db.data_dir / mesh_file
                target.parent.mkdir(parents=True, exist_ok=False)
                made.append(db.data_dir / folder)
                shutil.copyfile(m.path, target)
                if sha256_file(target) != m.sha256:
                    raise SubmitError(f"The mesh '{m.path}' changed while it was being submitted.",
                                      "Submit it again once it is written completely.")
                conn.execute("UPDATE jobs SET folder = ?, mesh_file = ? WHERE id = ?",
                             (folder.as_posix(), mesh_file.as_posix(), job_id))
                blobs.put(db, target, m.sha256)
                conn.executemany(
                    "INSERT INTO steps (job_id, name, seq, kind, state, instructions) VALUES (?, ?, ?, ?, 'pending', ?)",
                    [(job_id, step.value, seq, STEP_KIND[step].value,
                      json.dumps({} if step == StepName.COMPUTE else step_instructions(step, mat, hoop_obj)))
                     for seq, step in enumerate(ALL_STEPS)])
                db.event(job_id, "submitted", to_state="queued", mesh=shown_path(m.path), sha256=m.sha256,
                         material=material, hoop=hoop, priority=priority, batch_id=batch_id, params=params)
                ids.append(job_id)
    except BaseException:
        for folder in made:
            shutil.rmtree(folder, ignore_errors=True)
        raise
    return Submission(tuple(ids), batch_id)


# --------------------------------------------------------------------- claiming


def claim(db: JobDB, owner: str, *, lease_s: float = DEFAULT_LEASE_S, job_id: int | None = None) -> Lease | None:
    """Atomically take the next queued job (or one whose lease expired).

    Highest priority first, then oldest; with ``job_id``, only that job.
    Returns ``None`` when nothing is claimable.
    """
    t = now()
    only, args = ("", ()) if job_id is None else (" AND id = ?", (int(job_id),))
    lock = db.backend.skip_locked
    with db.write("claim a job", shared=True) as conn:
        # Two index-ordered look-ups (an OR would sort every queued row on each claim).
        queued = conn.execute(
            f"SELECT id, state, lease_owner, priority FROM jobs WHERE state = 'queued'{only} "
            f"ORDER BY priority DESC, id LIMIT 1{lock}", args).fetchone()
        expired = conn.execute(
            f"SELECT id, state, lease_owner, priority FROM jobs WHERE state = 'computing' AND lease_expires < ?{only} "
            f"ORDER BY priority DESC, id LIMIT 1{lock}", (t, *args)).fetchone()
        found = [r for r in (queued, expired) if r is not None]
        if not found:
            return None
        row = min(found, key=lambda r: (-r["priority"], r["id"]))
        got = conn.execute(
            "UPDATE jobs SET state = 'computing', step = 'compute', token = token + 1, lease_owner = ?, "
            "lease_expires = ?, attempts = attempts + 1, updated_at = ?, progress_stage = NULL, progress = NULL "
            "WHERE id = ? AND state = ? RETURNING token, attempts",
            (owner, t + lease_s, t, row["id"], row["state"]),
        ).fetchone()
        token, attempts = int(got[0]), int(got[1])
        conn.execute(
            "UPDATE steps SET state = 'started', attempts = attempts + 1, started_at = ?, finished_at = NULL, "
            "token = ?, lease_owner = ?, lease_expires = ?, message = NULL WHERE job_id = ? AND name = 'compute'",
            (t, token, owner, t + lease_s, row["id"]),
        )
        reclaimed = row["lease_owner"] if row["state"] == "computing" else None
        db.event(row["id"], "reclaimed" if reclaimed else "claimed", step="compute", actor=owner,
                 from_state=row["state"], to_state="computing", token=token, attempt=attempts,
                 previous_owner=reclaimed)
    return Lease(int(row["id"]), token, owner, t + lease_s, attempts, reclaimed)


def _fence(db: JobDB, lease: Lease) -> None:
    """Inside a write: raise :class:`LeaseLost` unless the lease still holds (the job's row stays locked)."""
    row = db.conn.execute(f"SELECT state, token, lease_owner FROM jobs WHERE id = ?{db.backend.for_update}",
                          (lease.job_id,)).fetchone()
    if row is None or row["state"] != "computing" or int(row["token"]) != lease.token:
        state = row["state"] if row else "deleted"
        token = row["token"] if row else "-"
        raise LeaseLost(
            f"Job {lease.job_id}: the lease of {lease.owner} (token {lease.token}) is no longer valid; "
            f"the job is now '{state}' with token {token}. The write was rejected.",
            "Another worker reclaimed the job after the lease expired, or it was cancelled; "
            "nothing needs to be done.",
        )


def renew(db: JobDB, lease: Lease, *, lease_s: float = DEFAULT_LEASE_S,
          progress: tuple[str, float] | None = None) -> Lease:
    """Extend the lease (and store the latest progress); raises :class:`LeaseLost`."""
    t = now()
    with db.write("renew a lease", shared=True) as conn:
        _fence(db, lease)
        if progress is not None:
            conn.execute("UPDATE jobs SET lease_expires = ?, progress_stage = ?, progress = ? WHERE id = ?",
                         (t + lease_s, progress[0], float(progress[1]), lease.job_id))
        else:
            conn.execute("UPDATE jobs SET lease_expires = ? WHERE id = ?", (t + lease_s, lease.job_id))
        conn.execute("UPDATE steps SET lease_expires = ? WHERE job_id = ? AND name = 'compute'",
                     (t + lease_s, lease.job_id))
    return Lease(lease.job_id, lease.token, lease.owner, t + lease_s, lease.attempt, lease.reclaimed_from)


def still_held(db: JobDB, lease: Lease) -> bool:
    """Whether the job is still computing under this lease (a cheap read)."""
    rows = db.query("SELECT state, token FROM jobs WHERE id = ?", (lease.job_id,))
    return bool(rows) and rows[0]["state"] == "computing" and int(rows[0]["token"]) == lease.token


def record_artifacts(db: JobDB, lease: Lease, stage: str, paths: Iterable[Path],
                     publish: tuple[Path, Path] | None = None) -> tuple[int, int]:
    """Record a stage's files, content-addressed, under the lease.

    A file whose path and bytes are already recorded for the job (a re-run that
    gave the same result) is recognised and not added again.

    Parameters
    ----------
    publish : (attempt folder, out folder), optional
        The files lie in the attempt's own folder: each is copied beside its
        place in the out folder and renamed into place inside the transaction
        that checks the lease, so only the lease holder's files ever land
        there, each whole. The recorded path is the published one.

    Returns
    -------
    (new, unchanged) : tuple of int
    """
    found, staged = [], []
    try:
        for p in paths:
            p = Path(p)
            if not p.is_file():
                continue
            if publish is not None:
                final = publish[1] / _inside(p, publish[0])
                staged.append((staging_copy(p, final, lease.token), final))
                p, read = final, staged[-1][0]
            else:
                read = p
            sha = sha256_file(read)
            found.append((relative_to_data(db.data_dir, p), sha, read.stat().st_size, artifact_kind(p),
                          store_object(db.data_dir, read, sha)))
        new = unchanged = 0
        with db.write("record artifacts", shared=True) as conn:
            _fence(db, lease)
            for tmp, final in staged:
                os.replace(tmp, final)
            for rel, sha, size, kind, obj in found:
                blobs.put(db, db.data_dir / obj, sha)
                cur = conn.execute(
                    "INSERT INTO artifacts (job_id, stage, kind, path, sha256, size, object, attempt, "
                    "created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT DO NOTHING",
                    (lease.job_id, stage, kind, rel, sha, size, obj, lease.attempt, now()),
                )
                if cur.rowcount:
                    new += 1
                else:
                    unchanged += 1
            db.event(lease.job_id, "stage_done", step="compute", actor=lease.owner, stage=stage,
                     new=new, unchanged=unchanged, files=[f[0] for f in found])
    finally:
        for tmp, _final in staged:
            tmp.unlink(missing_ok=True)
    return new, unchanged


def _inside(path: Path, folder: Path) -> Path:
    try:
        return path.resolve().relative_to(folder.resolve())
    except ValueError:
        raise JobError(f"The pipeline reported the file '{path}', which is outside its attempt folder '{folder}'.",
                       "A pipeline writes only into the folder it is given; this is a bug of the runner.") from None


def current_artifacts(db: JobDB, job_id: int) -> list[dict[str, Any]]:
    """The newest recorded version of each artifact path of a job."""
    return db.query(
        "SELECT * FROM artifacts WHERE id IN (SELECT MAX(id) FROM artifacts WHERE job_id = ? GROUP BY path) ORDER BY id",
        (int(job_id),),
    )


def refresh_instructions(db: JobDB, job_id: int) -> None:
    """Inside a write: rebuild the physical steps' instructions (material edits, new files)."""
    job = dict(db.conn.execute("SELECT material, hoop FROM jobs WHERE id = ?", (job_id,)).fetchone())
    mat = db.material(job["material"])
    files = current_artifacts(db, job_id)
    hoop = parse_hoop(job["hoop"])
    for step in states.PHYSICAL_STEPS:
        db.conn.execute("UPDATE steps SET instructions = ? WHERE job_id = ? AND name = ?",
                        (json.dumps(step_instructions(step, mat, hoop, files)), job_id, step.value))


def complete(db: JobDB, lease: Lease, metrics: dict[str, Any] | None = None) -> None:
    """Mark the compute step done and the job ``ready``; raises :class:`LeaseLost`."""
    t = now()
    with db.write("finish a job's computation", shared=True) as conn:
        _fence(db, lease)
        conn.execute("UPDATE jobs SET state = 'ready', step = 'compute', lease_owner = NULL, lease_expires = NULL, "
                     "progress = 1.0, error_stage = NULL, error_message = NULL, error_traceback = NULL, "
                     "updated_at = ? WHERE id = ?", (t, lease.job_id))
        conn.execute("UPDATE steps SET state = 'done', finished_at = ?, lease_owner = NULL, lease_expires = NULL "
                     "WHERE job_id = ? AND name = 'compute'", (t, lease.job_id))
        refresh_instructions(db, lease.job_id)
        db.event(lease.job_id, "computed", step="compute", actor=lease.owner, from_state="computing",
                 to_state="ready", token=lease.token, metrics=_small(metrics or {}))


def _small(metrics: dict[str, Any]) -> dict[str, Any]:
    text = json.dumps(metrics, default=str)
    return metrics if len(text) < 20_000 else {"stages": metrics.get("stages"), "truncated": True}


def fail(db: JobDB, lease: Lease, stage: str | None, message: str, traceback_text: str) -> None:
    """Mark the job failed with the stage, message and traceback; files are kept."""
    with db.write("record a failure", shared=True):
        _fence(db, lease)
        _failed(db, lease, stage, message, traceback_text)


def _failed(db: JobDB, lease: Lease, stage: str | None, message: str, traceback_text: str) -> None:
    """Inside a fenced write: the job and its compute step become ``failed``."""
    t = now()
    db.conn.execute("UPDATE jobs SET state = 'failed', lease_owner = NULL, lease_expires = NULL, error_stage = ?, "
                    "error_message = ?, error_traceback = ?, updated_at = ?, finished_at = ? WHERE id = ?",
                    (stage, message, traceback_text, t, t, lease.job_id))
    db.conn.execute("UPDATE steps SET state = 'failed', finished_at = ?, message = ?, lease_owner = NULL, "
                    "lease_expires = NULL WHERE job_id = ? AND name = 'compute'", (t, message, lease.job_id))
    db.event(lease.job_id, "failed", step="compute", actor=lease.owner, from_state="computing",
             to_state="failed", stage=stage, message=message)


def _queued_again(db: JobDB, lease: Lease, note: str | None = None) -> None:
    """Inside a fenced write: the job goes back to ``queued``, its compute step to ``pending``."""
    db.conn.execute("UPDATE jobs SET state = 'queued', lease_owner = NULL, lease_expires = NULL, updated_at = ? "
                    "WHERE id = ?", (now(), lease.job_id))
    db.conn.execute("UPDATE steps SET state = 'pending', lease_owner = NULL, lease_expires = NULL, message = ? "
                    "WHERE job_id = ? AND name = 'compute'", (note, lease.job_id))


def release(db: JobDB, lease: Lease, reason: str) -> None:
    """Give the job back to the queue (a worker shutting down cleanly); does not count as an attempt."""
    with db.write("release a job", shared=True):
        _fence(db, lease)
        _queued_again(db, lease)
        db.event(lease.job_id, "released", step="compute", actor=lease.owner, from_state="computing",
                 to_state="queued", reason=reason)


def give_back(db: JobDB, lease: Lease, stage: str | None, reason: str, traceback_text: str = "",
              *, limit: int = GIVE_BACK_LIMIT) -> str:
    """Give back a computation that stalled or crashed; the ``limit``-th such one fails the job.

    Counted since the job was submitted or last requeued (``retry``).

    Returns
    -------
    str
        ``given_back`` (queued again, the reason on the compute step and in the
        event) or ``failed`` (the reason in the job's error message).
    """
    with db.write("give a job back", shared=True) as conn:
        _fence(db, lease)
        count = 1 + int(conn.execute(
            "SELECT COUNT(*) FROM events WHERE job_id = ? AND kind = 'given_back' AND id > "
            "(SELECT COALESCE(MAX(id), 0) FROM events WHERE job_id = ? AND kind = 'requeued')",
            (lease.job_id, lease.job_id)).fetchone()[0])
        if count >= limit:
            _failed(db, lease, stage, f"{reason} Attempt {count} of {limit} that stalled or crashed: "
                    "not retried again.", traceback_text)
            return "failed"
        _queued_again(db, lease, reason)
        db.event(lease.job_id, "given_back", step="compute", actor=lease.owner, from_state="computing",
                 to_state="queued", stage=stage, reason=reason, count=count, limit=limit)
    return "given_back"


# ------------------------------------------------------------ operator actions


def cancel(db: JobDB, job_id: int, *, reason: str = "", actor: str | None = None) -> None:
    """Cancel a job in any state but ``done``/``cancelled``.

    A worker computing it, or a machine step running it, notices at its next
    check and stops; their later writes are rejected.
    """
    with db.write("cancel a job") as conn:
        job = db.job(job_id)
        states.check(job["state"], JobState.CANCELLED, job_id=job_id)
        t = now()
        conn.execute("UPDATE jobs SET state = 'cancelled', lease_owner = NULL, lease_expires = NULL, "
                     "updated_at = ?, finished_at = ? WHERE id = ?", (t, t, job_id))
        conn.execute("UPDATE steps SET state = 'cancelled', finished_at = ?, lease_expires = NULL "
                     "WHERE job_id = ? AND state IN ('started', 'needs_attention')", (t, job_id))
        db.event(job_id, "cancelled", actor=actor, from_state=job["state"], to_state="cancelled", reason=reason)


def set_priority(db: JobDB, job_id: int, priority: int, *, actor: str | None = None) -> None:
    """Change a job's priority (higher is claimed first); one event."""
    with db.write("change a priority") as conn:
        job = db.job(job_id)
        if job["state"] in states.TERMINAL:
            raise TransitionError(f"Job {job_id} is '{job['state']}'; its priority no longer matters.")
        conn.execute("UPDATE jobs SET priority = ?, updated_at = ? WHERE id = ?", (int(priority), now(), job_id))
        db.event(job_id, "priority", actor=actor, before=job["priority"], after=int(priority))


def requeue(db: JobDB, job_id: int, *, reason: str = "", actor: str | None = None) -> None:
    """Compute the job again (retry a failure, or redo the computation of a ready job).

    All steps go back to ``pending``. Refused while a step is started (finish,
    confirm or cancel it first).
    """
    with db.write("requeue a job") as conn:
        job = db.job(job_id)
        states.check(job["state"], JobState.QUEUED, redo=True, job_id=job_id)
        busy = conn.execute("SELECT name FROM steps WHERE job_id = ? AND state = 'started'", (job_id,)).fetchone()
        if busy:
            raise TransitionError(f"Job {job_id} cannot be recomputed while its step '{busy[0]}' is started.",
                                  f"Confirm or redo that step first: embroform step {job_id} confirm {busy[0]}.")
        conn.execute("UPDATE jobs SET state = 'queued', step = 'compute', error_stage = NULL, error_message = NULL, "
                     "error_traceback = NULL, updated_at = ?, finished_at = NULL WHERE id = ?", (now(), job_id))
        conn.execute("UPDATE steps SET state = 'pending', started_at = NULL, finished_at = NULL WHERE job_id = ?",
                     (job_id,))
        db.event(job_id, "requeued", step="compute", actor=actor, from_state=job["state"], to_state="queued",
                 reason=reason)

