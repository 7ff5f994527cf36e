"""One job's pipeline in a compute process of its own, and the watchdog that bounds it.

The worker that holds a job's lease starts the compute process
(:class:`Compute`) with :func:`embroform.procpool.start_process` — default
SIGTERM/SIGINT, dies with the worker — in a process group of its own, so that
:meth:`Compute.kill` ends it together with the layout's pool in one
``killpg``. The compute process never touches the database: it writes into
its own attempt folder and reports over a pipe, as tuples whose first item
is the kind:

=============  ===============================================================
``faces``      ``(faces,)``: faces of the submitted mesh (sizes the watchdog)
``progress``   ``(stage, fraction, message)``
``stage``      ``(stage, [paths])``: a stage finished and wrote these files
``done``       ``(metrics, [paths])``: the run finished
``failed``     ``(stage, message, traceback)``: the pipeline raised
``crashed``    ``(stage, message, traceback)``: one of its own processes died
``died``       ``(exitcode,)``: the compute process ended without a last word
=============  ===============================================================

``died`` is made up by :meth:`Compute.receive` when the pipe closes without
one of ``done``, ``failed`` or ``crashed``.

A compute process whose worker died exits at once (``PR_SET_PDEATHSIG`` on
Linux; a thread also looks at ``os.getppid()`` every :data:`ORPHAN_POLL_S`),
and whatever it still writes lands in its own attempt folder, which only
the lease holder publishes (:func:`jobs.queue.record_artifacts`).
"""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from types import MappingProxyType
from typing import Any

from embroform import procpool
from embroform.errors import EmbroFormError
from embroform.params import Params
from embroform.progress import NEVER

FACES, PROGRESS, STAGE, DONE, FAILED, CRASHED, DIED = "faces", "progress", "stage", "done", "failed", "crashed", "died"
FINAL = frozenset({DONE, FAILED, CRASHED, DIED})
"""Kinds of message after which the compute process sends nothing more."""

ORPHAN_POLL_S = 0.5
"""Seconds between a compute process's looks at whether its worker still lives."""

STALL_FLOOR_S = 180.0
"""No job is given back for a lack of progress shorter than this."""

STAGE_S_PER_KFACE: Mapping[str, float] = MappingProxyType({
    "mesh": 10.0, "segment": 15.0, "flatten": 10.0, "graph": 5.0, "layout": 15.0,
    "points": 15.0, "areas": 15.0, "route": 30.0, "stitches": 5.0, "export": 15.0,
})
"""Per stage, seconds without progress allowed per 1000 faces of the submitted mesh (about 20
times the longest interval between two progress reports measured on spot and bunny)."""

_GROUPS: set[int] = set()


@dataclass(frozen=True)
class StallBound:
    """How long a computation may go without progress before its worker gives it back.

    Attributes
    ----------
    floor_s : float
        The least bound of any stage.
    per_kface_s : mapping of str to float
        Stage → seconds per 1000 faces of the submitted mesh.
    """

    floor_s: float = STALL_FLOOR_S
    per_kface_s: Mapping[str, float] = field(default_factory=lambda: STAGE_S_PER_KFACE)

    def seconds(self, stage: str | None, faces: int) -> float:
        """``max(floor_s, per_kface_s[stage] * faces / 1000)``."""
        return max(self.floor_s, self.per_kface_s.get(stage or "", 0.0) * faces / 1000.0)


class Watch:
    """The computation's last progress and when it last changed.

    The supervising loop updates it; the heartbeat thread reads it and renews
    the lease only while :meth:`stalled` is ``None``.
    """

    def __init__(self, bound: StallBound) -> None:
        self.bound = bound
        self.faces = 0
        self.last: tuple[str, float, str] | None = None
        self.changed = time.monotonic()

    def update(self, stage: str, fraction: float, message: str) -> None:
        if (stage, fraction, message) != self.last:
            self.last = (stage, fraction, message)
            self.changed = time.monotonic()

    @property
    def stage(self) -> str | None:
        return self.last[0] if self.last else None

    def stalled(self) -> str | None:
        """Why the computation counts as stuck, or ``None`` while it moves."""
        idle = time.monotonic() - self.changed
        bound = self.bound.seconds(self.stage, self.faces)
        if idle <= bound:
            return None
        where = (f"in stage '{self.last[0]}' at {self.last[1]:.0%} ({self.last[2] or 'no message'})"
                 if self.last else "before its first stage")
        return (f"The computation made no progress for {idle:.0f} s {where}; the bound for this stage "
                f"is {bound:.0f} s (docs/jobs.md, compute watchdog).")


def describe(exc: BaseException) -> str:
    """The message a job's failure records for ``exc``."""
    if isinstance(exc, EmbroFormError):
        return f"{exc.message} {exc.hint}".strip()
    return f"{type(exc).__name__}: {exc}"


def _count_faces(mesh_path: Path) -> int:
    import trimesh

    try:
        return int(len(trimesh.load(mesh_path, process=False, force="mesh").faces))
    except Exception:  # noqa: BLE001 - an unreadable file is the pipeline's to report; the floor applies
        return 0


def _watch_parent(parent: int) -> None:
    def run() -> None:
        while os.getppid() == parent:
            time.sleep(ORPHAN_POLL_S)
        procpool.kill_children()
        os._exit(1)

    threading.Thread(target=run, daemon=True, name="orphan-watch").start()


def _compute_main(conn: Connection, runner: Any, mesh_path: Path, out_dir: Path, params: Params,
                  options: dict[str, Any]) -> None:
    os.setpgid(0, 0)
    _watch_parent(os.getppid())
    lock = threading.Lock()
    current: dict[str, str | None] = {"stage": None}

    def send(*message: Any) -> None:
        with lock:
            conn.send(message)

    def progress(stage: str, fraction: float, message: str = "") -> None:
        current["stage"] = stage
        send(PROGRESS, stage, float(fraction), str(message))

    def stage_done(stage: str, files: list[Path]) -> None:
        send(STAGE, stage, [str(f) for f in files])

    send(FACES, _count_faces(mesh_path))
    try:
        result = runner(mesh_path, out_dir, params, progress=progress, cancel=NEVER, on_stage_done=stage_done,
                        **options)
    except procpool.ProcessDied as exc:
        send(CRASHED, current["stage"] or exc.stage, describe(exc), traceback.format_exc())
    except Exception as exc:  # noqa: BLE001 - any pipeline failure is recorded on the job
        send(FAILED, current["stage"] or getattr(exc, "stage", None), describe(exc), traceback.format_exc())
    else:
        send(DONE, dict(getattr(result, "metrics", {}) or {}), [str(f) for f in getattr(result, "files", ())])
    conn.close()


class Compute:
    """A running compute process, as its worker sees it.

    Parameters
    ----------
    runner : callable
        ``run_pipeline`` or a stand-in with its signature.
    mesh_path, out_dir : Path
        The job's mesh; the attempt folder the run writes into.
    params : Params
    options : dict
        ``until`` and ``repair`` for the runner.
    """

    def __init__(self, runner: Any, mesh_path: Path, out_dir: Path, params: Params, options: dict[str, Any]) -> None:
        self.conn, theirs = procpool.context().Pipe(duplex=False)
        self.process = procpool.start_process(_compute_main, (theirs, runner, mesh_path, out_dir, params, options),
                                              name="embroform-compute", daemon=False)
        theirs.close()
        self.pid = int(self.process.pid)
        try:
            os.setpgid(self.pid, self.pid)  # also here: no killpg may come before the child's own call
        except OSError:
            pass  # it did so already, or is gone
        _GROUPS.add(self.pid)
        self._eof = self._killed = False

    def receive(self, timeout: float) -> list[tuple]:
        """Messages that arrived within ``timeout`` seconds.

        Ends with a ``died`` message when the process ended (or closed its
        pipe) without a final one.
        """
        wait([self.process.sentinel] if self._eof else [self.conn, self.process.sentinel], timeout)
        messages: list[tuple] = []
        while not self._eof and self.conn.poll(0):
            try:
                messages.append(self.conn.recv())
            except (EOFError, OSError):
                self._eof = True
                break
            if messages[-1][0] in FINAL:
                return messages
        if self._eof or self.process.exitcode is not None:
            self.process.join(procpool.JOIN_S)
            messages.append((DIED, self.process.exitcode))
        return messages

    def kill(self) -> None:
        """SIGKILL the compute process's group (its pool included) and reap it; once, however often called."""
        if self._killed:
            return
        self._killed = True
        kill_group(self.pid)
        self.process.join(procpool.JOIN_S)
        procpool.reap([self.process])
        self.conn.close()


def kill_group(pgid: int) -> None:
    """SIGKILL one compute process group (gone already is fine)."""
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    _GROUPS.discard(pgid)


def kill_all() -> None:
    """SIGKILL every compute process group this worker started (its hard stop)."""
    for pgid in list(_GROUPS):
        kill_group(pgid)
