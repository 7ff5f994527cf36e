"""Job folders, content hashes and the content-addressed object store.

Layout of a data folder::

    DATA/jobs.db                      the database
    DATA/jobs/000012-3f2a9c1b04de/    one job: id and the mesh's content hash
        input/mesh.obj                the submitted mesh (copied; extension from a whitelist)
        out/                          the pipeline's files (published by the lease holder)
        attempts/7/                   where the computation of claim (fencing token) 7 writes
    DATA/objects/ab/abcdef…           a copy of every artifact, by SHA-256

No file or folder name is built from user text: job folders are named by id
and hash, the mesh copy by a fixed name and a whitelisted extension.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

from .errors import SubmitError

CHUNK = 1 << 20
MAX_MESH_BYTES = 512 * 1024 * 1024

KINDS: dict[str, str] = {
    ".json": "result", ".npz": "result", ".png": "preview", ".svg": "svg", ".pdf": "pdf",
    ".gcode": "gcode", ".nc": "gcode", ".dxf": "dxf", ".exp": "embroidery", ".dst": "embroidery",
    ".pes": "embroidery", ".jef": "embroidery", ".vp3": "embroidery", ".txt": "text",
}


def sha256_file(path: str | Path) -> str:
    """SHA-256 of a file's bytes, as 64 hex digits."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


def artifact_kind(path: Path) -> str:
    """A coarse kind for a file from its extension (``result``, ``pdf``, ``embroidery`` …)."""
    return KINDS.get(path.suffix.lower(), "file")


def job_folder_name(job_id: int, mesh_sha256: str) -> str:
    """``000012-3f2a9c1b04de``: the job id and the first 12 hex digits of the mesh hash."""
    if not all(c in "0123456789abcdef" for c in mesh_sha256) or len(mesh_sha256) != 64:
        raise ValueError("mesh_sha256 must be 64 lowercase hex digits")
    return f"{int(job_id):06d}-{mesh_sha256[:12]}"


def mesh_extension(path: Path) -> str:
    """The mesh file's extension if it is one the loader reads; raises :class:`SubmitError`."""
    from embroform.mesh import FORMATS  # late: embroform.mesh imports trimesh

    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise SubmitError(
            f"'{path}' is not a mesh file this software reads (extension '{ext or 'none'}').",
            f"Use one of: {', '.join(FORMATS)}.",
        )
    return ext


def check_inside(path: Path, roots: list[Path]) -> Path:
    """The resolved ``path`` if it lies inside one of ``roots`` (symlinks resolved).

    Raises
    ------
    SubmitError
        If it lies outside every allowed folder.
    """
    real = Path(os.path.realpath(path))
    for root in roots:
        r = Path(os.path.realpath(root))
        if real == r or r in real.parents:
            return real
    raise SubmitError(
        f"'{path}' is outside the folders meshes may be submitted from ({', '.join(str(r) for r in roots)}).",
        "Move the file into one of them, or allow its folder with EMBROFORM_MESH_ROOTS "
        "(folders separated by ':') or the mesh_roots setting.",
    )


def store_object(data_dir: Path, path: Path, sha: str) -> str:
    """Keep ``path``'s bytes under ``objects/`` by hash; returns the relative object path.

    A copy, not a hard link: a writer that rewrites a file in place would
    otherwise change the stored bytes behind their hash.
    """
    rel = Path("objects") / sha[:2] / sha
    target = data_dir / rel
    if not target.exists():
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{sha}.{os.getpid()}.tmp")
        shutil.copyfile(path, tmp)
        os.replace(tmp, target)
    return rel.as_posix()


def attempt_folder(job_folder: Path, token: int) -> Path:
    """``JOB/attempts/TOKEN/``: where the computation of one claim writes (fresh, created).

    What older claims left is removed: their attempt folders (their compute
    processes are gone, and nothing was ever published from there) and the
    staging copies in ``out/`` of a worker killed while it published.
    """
    root = job_folder / "attempts"
    if root.is_dir():
        for old in root.iterdir():
            if old.name.isdigit() and int(old.name) < token:
                shutil.rmtree(old, ignore_errors=True)
    out = job_folder / "out"
    for tmp in out.rglob(".*.tmp") if out.is_dir() else ():
        older = tmp.name.rsplit(".", 2)[-2]
        if older.isdigit() and int(older) < token:
            tmp.unlink(missing_ok=True)
    folder = root / str(int(token))
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    return folder


def staging_copy(src: Path, final: Path, token: int) -> Path:
    """A copy of ``src`` beside ``final`` under a hidden temporary name (rename it into place)."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.with_name(f".{final.name}.{int(token)}.tmp")
    shutil.copyfile(src, tmp)
    return tmp


def relative_to_data(data_dir: Path, path: Path) -> str:
    """``path`` relative to the data folder (POSIX separators); absolute if outside it."""
    try:
        return Path(os.path.realpath(path)).relative_to(os.path.realpath(data_dir)).as_posix()
    except ValueError:
        return str(path)
