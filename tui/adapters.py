"""The dashboard's :class:`~tui.backend.Backend` over the real ``jobs`` and ``controller``.

:class:`JobsBackend` reads and changes the job database only through ``jobs``'
functions (``queue.submit``, ``queue.cancel``, ``steps.confirm``,
``steps.redo``, ``machine.run_machine_step``...), so every rule of the step
machine applies and every change is one event. Machine steps go to the
machines given (:mod:`tui.machines`); compute runs in ``embroform worker``
processes that the backend starts and stops, so the pipeline never shares the
dashboard's interpreter.

SQLite connections are not shared between threads: each thread that calls
the backend gets its own :class:`jobs.db.JobDB`.

:func:`open_backend` builds the backend for ``embroform dashboard``
(``--mock``: the GRBL simulator and a simulated embroidery machine).
"""

from __future__ import annotations

import atexit
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from embroform.errors import EmbroFormError, InputError
from embroform.params import HOOPS
from jobs import machine as jobs_machine
from jobs import queue, stations, steps
from jobs.db import JobDB
from jobs.states import DEVICE_KIND, STEP_KIND, StepKind, StepName

from .backend import DeviceInfo, EventInfo, FileInfo, JobDetail, JobSummary, StepInfo
from .preview_data import Preview, job_preview

OPERATOR = "dashboard"
RECOVER_EVERY_S = 2.0
"""How often reading the queue also flags machine steps whose driving process died."""


class StepOutcomeError(EmbroFormError):
    """A machine step ended without finishing (it now needs the operator's attention)."""


def _summary(row: dict[str, Any], step: str | None = None, error: str | None = None) -> JobSummary:
    return JobSummary(
        id=int(row["id"]), name=row["name"], state=row["state"], material=row["material"], hoop=row["hoop"],
        priority=int(row["priority"]), batch_id=row["batch_id"], step=step or row["step"],
        progress=row["progress"], progress_stage=row["progress_stage"],
        error=error or row["error_message"],
    )


class JobsBackend:
    """The job database in ``data_dir`` and a set of machines.

    Parameters
    ----------
    data_dir : Path
    database : str, optional
        A PostgreSQL URL (default: the data folder's SQLite file).
    machines : sequence
        Objects with ``name``, ``kind`` (``laser``/``embroidery``), ``model``,
        ``run(...)`` (a ``jobs.machine.MachineAdapter``), ``info()``, ``pause()``,
        ``resume()``, ``abort()``, ``continue_colour_stop()``, ``connect()``, ``close()``.
    workers : int
        ``embroform worker`` processes to run while the backend is started (0: none).
    until : str, optional
        Last pipeline stage of jobs submitted from the dashboard (a cheap stage for tests).
    mesh_roots : list of Path, optional
        Folders meshes may be submitted from (default: ``jobs``' own rule).
    worker_poll_s : float
        How often an idle worker looks for queued jobs.
    step_lease_s : float
        Lease of a machine step this process drives (renewed while it runs).
    """

    def __init__(self, data_dir: Path | str, machines: Sequence[Any] = (), *, workers: int = 1,
                 until: str | None = None, mesh_roots: list[Path] | None = None, worker_poll_s: float = 0.5,
                 step_lease_s: float = jobs_machine.DEFAULT_STEP_LEASE_S, database: str | None = None) -> None:
        self.data_dir = Path(data_dir)
        self.database = database
        self.machines = {m.name: m for m in machines}
        self.workers = workers
        self.until = until
        self.mesh_roots = mesh_roots
        self.worker_poll_s = worker_poll_s
        self.step_lease_s = step_lease_s
        self._local = threading.local()
        self._dbs: list[JobDB] = []
        self._dbs_lock = threading.Lock()
        self._procs: list[subprocess.Popen[bytes]] = []
        self._recovered_at = 0.0
        JobDB.in_folder(self.data_dir, database=database).close()  # create and migrate once, with a clear error if it cannot

    # ---------------------------------------------------------------- plumbing
    @property
    def db(self) -> JobDB:
        """This thread's connection to the job database."""
        db = getattr(self._local, "db", None)
        if db is None:
            db = JobDB.in_folder(self.data_dir, actor=f"{OPERATOR}:{os.getpid()}", database=self.database)
            self._local.db = db
            with self._dbs_lock:
                self._dbs.append(db)
        return db

    def _machine_for(self, step: str) -> Any:
        kind = DEVICE_KIND.get(StepName(step))
        found = [m for m in self.machines.values() if m.kind == kind]
        if not found:
            raise InputError(f"No {kind} machine is set up for step '{step}'.",
                             "Start the dashboard with --mock, or configure the machine.")
        return found[0]

    # ----------------------------------------------------------------- reading
    def jobs(self, state: str | None = None, batch_id: str | None = None) -> list[JobSummary]:
        now = time.monotonic()
        if now - self._recovered_at > RECOVER_EVERY_S:
            # A step left started by a process that died shows as needs_attention as soon
            # as its lease runs out, not only when the dashboard starts.
            self._recovered_at = now
            steps.recover(self.db)
        rows = self.db.jobs(state=state, batch_id=batch_id)
        rows.sort(key=lambda r: (-int(r["priority"]), int(r["id"])))
        attention = {(r["job_id"]): r["message"] for r in self.db.query(
            "SELECT job_id, message FROM steps WHERE state = 'needs_attention'")}
        return [_summary(r, error=attention.get(r["id"])) for r in rows]

    def job(self, job_id: int) -> JobDetail:
        db = self.db
        row = db.job(job_id)
        nxt = steps.next_step(db, job_id)
        step_rows = db.steps(job_id)
        attention = next((s["message"] for s in step_rows if s["state"] == "needs_attention"), None)
        devices = {d["id"]: d["name"] for d in db.devices()}
        step_infos = tuple(
            StepInfo(s["name"], s["kind"], s["state"], int(s["attempts"]), s["instructions"] or {},
                     s["message"] or "", devices.get(s["device_id"]))
            for s in step_rows
        )
        files = tuple(FileInfo(a["path"], a["kind"], int(a["size"]), a["stage"])
                      for a in queue.current_artifacts(db, job_id))
        out = self.data_dir / row["folder"] / "out" if row["folder"] else None
        figures: dict[str, Any] = {}
        if out is not None and (out / "metrics.json").is_file():
            try:
                figures = json.loads((out / "metrics.json").read_text("utf-8"))
            except (OSError, ValueError):
                figures = {}
        summary = _summary(row, step=nxt.value if nxt else None, error=attention)
        return JobDetail(summary, step_infos, files, figures, out)

    def events(self, after_id: int = 0, limit: int = 500) -> list[EventInfo]:
        rows = self.db.query("SELECT * FROM events WHERE id > ? ORDER BY id LIMIT ?", (int(after_id), int(limit)))
        return [EventInfo(int(r["id"]), float(r["at"]), r["kind"], r["job_id"], r["step"], r["from_state"],
                          r["to_state"], r["actor"] or "", r["detail"] if isinstance(r["detail"], dict) else {})
                for r in rows]

    def devices(self) -> list[DeviceInfo]:
        return [m.info() for m in self.machines.values()]

    def materials(self) -> list[str]:
        return [m["key"] for m in self.db.materials()]

    def hoops(self) -> list[str]:
        return list(HOOPS)

    def preview(self, detail: JobDetail) -> Preview:
        return job_preview(detail.folder)

    # ---------------------------------------------------------------- changing
    def submit(self, paths: Sequence[Path], material: str, hoop: str, priority: int = 0,
               recipe: dict | None = None) -> list[int]:
        sub = queue.submit(self.db, [Path(p) for p in paths], material=material, hoop=hoop,
                           priority=int(priority), until=self.until, recipe=recipe, roots=self.mesh_roots)
        return list(sub.job_ids)

    def cancel(self, job_id: int) -> None:
        queue.cancel(self.db, job_id, reason="cancelled from the dashboard", actor=OPERATOR)

    def set_priority(self, job_id: int, priority: int) -> None:
        queue.set_priority(self.db, job_id, priority, actor=OPERATOR)

    def run_step(self, job_id: int, step: str) -> None:
        if STEP_KIND[StepName(step)] != StepKind.MACHINE:
            steps.start_step(self.db, job_id, step, operator=OPERATOR)
            return
        machine = self._machine_for(step)
        machine.job_id, machine.step = job_id, step
        end = jobs_machine.run_machine_step(self.db, job_id, step, machine, operator=OPERATOR,
                                            lease_s=self.step_lease_s)
        if end != "done":
            row = self.db.step(job_id, step)
            raise StepOutcomeError(f"Job {job_id}'s {step} ended {end.replace('_', ' ')}: {row['message'] or ''}".strip(),
                                   "Check the work at the machine, then confirm it finished or redo it.")

    def confirm_step(self, job_id: int, step: str, ticked: Sequence[int] = (), note: str = "") -> None:
        db = self.db
        if STEP_KIND[StepName(step)] == StepKind.MANUAL and db.step(job_id, step)["state"] == "pending":
            steps.start_step(db, job_id, step, operator=OPERATOR)
        steps.confirm(db, job_id, step, operator=OPERATOR, note=note or None, ticked=list(ticked))

    def redo_step(self, job_id: int, step: str) -> None:
        steps.redo(self.db, job_id, step, operator=OPERATOR, note="redo from the dashboard")

    def _machine(self, name: str) -> Any:
        try:
            return self.machines[name]
        except KeyError:
            raise InputError(f"There is no machine called '{name}'.",
                             f"Machines: {', '.join(self.machines) or 'none'}.") from None

    def pause(self, device: str) -> None:
        self._machine(device).pause()

    def resume(self, device: str) -> None:
        self._machine(device).resume()

    def abort(self, device: str) -> DeviceInfo:
        return self._machine(device).abort()

    def continue_colour_stop(self, device: str) -> None:
        self._machine(device).continue_colour_stop()

    # --------------------------------------------------------------- lifetime
    def start(self) -> None:
        """Flag interrupted steps, connect the machines, start the compute workers."""
        steps.recover(self.db)
        for m in self.machines.values():
            try:
                m.connect()
            except EmbroFormError as exc:
                m.message = f"Cannot connect: {exc.message} {exc.hint}".strip()
        if self.workers > 0 and not self._procs:
            cmd = [sys.executable, "-m", "tui", "--data-dir", str(self.data_dir), "-q", "worker",
                   "-j", str(self.workers), "--poll", str(self.worker_poll_s)]
            # Own session: the terminal's keys reach the dashboard, not the workers. If the
            # dashboard exits without close(), atexit still stops them (they hand their job back).
            env = dict(os.environ, EMBROFORM_DATABASE=self.database) if self.database else None  # not in ps
            self._procs.append(subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                                stderr=subprocess.DEVNULL, start_new_session=True, env=env))
            atexit.register(self._stop_workers)

    def recover(self) -> list[tuple[int, str]]:
        """Flag machine steps whose driving process died (``jobs.steps.recover``)."""
        return steps.recover(self.db)

    def _stop_workers(self, wait: bool = True) -> None:
        for p in self._procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self._procs if wait else ():
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)  # the worker and its children
        self._procs.clear()

    def close(self) -> None:
        """Stop the workers (they hand their jobs back), leave the machines safe, close the database."""
        for p in self._procs:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for m in self.machines.values():
            m.close()
        self._stop_workers()
        with self._dbs_lock:
            for db in self._dbs:
                try:
                    db.close()
                except Exception:  # noqa: BLE001 - a connection of a finished thread
                    pass
            self._dbs.clear()


def mock_machines(data_dir: Path, *, time_scale: float = 20.0, embroidery_time_scale: float = 400.0,
                  stand_in_gcode: str | None = None) -> list[Any]:
    """controller's mock machines: the GRBL simulator (in process, behind the real
    LaserService) and the mock embroidery machine on a folder (behind the real
    EmbroideryService and ``jobs``' embroidery adapter).

    ``stand_in_gcode``: what the mock laser streams for a step without a G-code file.
    """
    from controller.embroidery import EmbroideryService
    from controller.laser import LaserService
    from controller.mock.embroidery_machine import MockEmbroideryMachine
    from controller.mock.grbl_sim import GrblSimulator
    from jobs.devices import STAND_IN_GCODE

    from .machines import EmbroideryMachine, LaserMachine

    sim = GrblSimulator(time_scale=time_scale)
    laser = LaserMachine("laser", LaserService(sim.attach_pipe()), model="GRBL simulator",
                         stand_in_gcode=stand_in_gcode or STAND_IN_GCODE)
    laser.simulator = sim
    volume = Path(data_dir) / "mock-embroidery-usb"
    volume.mkdir(parents=True, exist_ok=True)
    mock = MockEmbroideryMachine(volume, time_scale=embroidery_time_scale)
    embroidery = EmbroideryMachine("embroidery", EmbroideryService(volume, machine=mock),
                                   model="mock embroidery machine (controller)",
                                   placeholder_dir=Path(data_dir) / "mock-placeholders")
    embroidery.mock = mock
    return [laser, embroidery]


def station_machines(st: Any) -> list[Any]:
    """A station's real machines (:mod:`jobs.stations`): its laser on the serial port, behind
    the real LaserService, and its embroidery volume behind the EmbroideryService (a machine
    that reports nothing: the operator confirms each wait on the dashboard)."""
    from controller.embroidery import EmbroideryService
    from controller.laser import LaserService
    from controller.transports import SerialTransport

    from .machines import EmbroideryMachine, LaserMachine

    laser = LaserMachine(f"{st.name}-laser", LaserService(SerialTransport(st.laser_port, st.baud)),
                         model=f"GRBL on {st.laser_port}")
    volume = stations.find_volume(st.embroidery)
    embroidery = EmbroideryMachine(f"{st.name}-embroidery", EmbroideryService(volume), model=f"USB volume {volume}")
    return [laser, embroidery]


def open_backend(data_dir: Path, *, mock: bool, workers: int = 1, station: str | None = None,
                 database: str | None = None) -> JobsBackend:
    """The backend of ``embroform dashboard``: the mock machines, or a station's real ones."""
    if mock:
        return JobsBackend(data_dir, mock_machines(data_dir), workers=workers, database=database)
    if station is None:
        with JobDB.in_folder(data_dir, database=database) as db:
            known = [s.name for s in stations.stations(db)]
        raise InputError(
            "Name the station whose machines the dashboard drives, or use the mock machines.",
            f"Run 'embroform dashboard --station NAME' (stations: {', '.join(known) or 'none yet; add one with embroform station add'}), "
            "or 'embroform dashboard --mock'.")
    with JobDB.in_folder(data_dir, database=database) as db:
        st = stations.station(db, station)
    return JobsBackend(data_dir, station_machines(st), workers=workers, database=database)
