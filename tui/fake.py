"""An in-memory :class:`~tui.backend.Backend` for snapshots and ``--demo``.

It keeps jobs, steps and events in dictionaries and simulates a laser and an
embroidery machine with short timed runs, so screens can be drawn with fixed,
repeatable content (snapshot tests) and the app can be tried without a job
database. It is a stand-in, not a second job system: it knows just enough of
the step order to walk a job through, and refuses the obvious mistakes with
the same kind of error the real system raises.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from embroform import fabrication
from embroform.errors import EmbroFormError
from embroform.params import DEFAULT_HOOP, DEFAULT_MATERIAL, HOOPS, MATERIALS

from .backend import DeviceInfo, EventInfo, FileInfo, JobDetail, JobSummary, StepInfo
from .braille import Shape
from .preview_data import CONTOUR, MERGE_POINTS, ROUTE, Preview

STEPS = tuple(s.name for s in fabrication.STEPS)
KIND = {s.name: s.kind.value for s in fabrication.STEPS}
DEVICE_OF = {s.name: s.device for s in fabrication.STEPS if s.device}


def sample_preview(seed: int = 1) -> Preview:
    """A made-up layout: a lobed contour in mm, merge points on it, a lacing route between them."""
    t = np.linspace(0.0, 2.0 * np.pi, 181)[:-1]
    lobes = 4 + seed % 3
    r = 60.0 + 18.0 * np.sin(lobes * t)
    contour = np.column_stack([1.6 * r * np.cos(t), r * np.sin(t)])
    picks = contour[:: 180 // (4 * lobes)]
    route = np.vstack([picks[0::2], picks[1::2][::-1]]) * 0.97
    shapes = (Shape(contour, closed=True, layer=CONTOUR), Shape(route, layer=ROUTE),
              Shape(picks, kind="points", layer=MERGE_POINTS))
    return Preview(shapes, "route", "Sample layout (mm).")


class FakeError(EmbroFormError):
    """A refusal of the fake backend (stands for the job system's errors)."""


def instructions(step: str, material: str) -> dict[str, Any]:
    """The catalogue's instructions for a physical step with a material preset (empty for compute)."""
    entry = fabrication.step(step)
    if entry.kind is fabrication.StepKind.COMPUTE:
        return {}
    preset = MATERIALS.get(material, MATERIALS[DEFAULT_MATERIAL])
    texts = entry.texts(fabrication.StepContext(preset, HOOPS[DEFAULT_HOOP]))
    return {**texts.as_record(), "settings": {"material": material}, "files": []}


class FakeBackend:
    """In-memory jobs and simulated machines.

    Parameters
    ----------
    data_dir : Path
    clock : callable, optional
        Returns the time stamped on events (default ``time.time``); pass a fixed
        one for repeatable screens.
    machine_s : float
        Seconds a simulated machine run takes (each embroidery block half of it).
    compute_s : float
        Seconds a simulated compute takes once :meth:`start` has been called.
    auto_compute : bool
        Whether :meth:`start` starts computing queued jobs (off for still screens).
    """

    def __init__(self, data_dir: Path | str = ".", *, clock: Callable[[], float] | None = None,
                 machine_s: float = 1.0, compute_s: float = 0.5, auto_compute: bool = True) -> None:
        self.auto_compute = auto_compute
        self.data_dir = Path(data_dir)
        self.clock = clock or time.time
        self.machine_s = machine_s
        self.compute_s = compute_s
        self._lock = threading.RLock()
        self._ids = itertools.count(1)
        self._event_ids = itertools.count(1)
        self._jobs: dict[int, JobSummary] = {}
        self._steps: dict[int, dict[str, StepInfo]] = {}
        self._events: list[EventInfo] = []
        self._devices = {
            "laser": DeviceInfo("laser", "laser", True, "Idle", position=(0.0, 0.0, 0.0),
                                buffer_fill=0.0, laser_off=True),
            "embroidery": DeviceInfo("embroidery", "embroidery", True, "idle"),
        }
        self._flags: dict[str, str] = {}  # device -> "pause" | "abort" | "colour_ok" | "lost"
        self._stop = threading.Event()
        self._compute_thread: threading.Thread | None = None
        self.folders: dict[int, Path] = {}

    # ----------------------------------------------------------------- helpers
    def _event(self, kind: str, job_id: int | None = None, step: str | None = None,
               from_state: str | None = None, to_state: str | None = None, **detail: Any) -> None:
        self._events.append(EventInfo(next(self._event_ids), self.clock(), kind, job_id, step,
                                      from_state, to_state, "operator@fake", detail))

    def _set_job(self, job_id: int, **changes: Any) -> None:
        old = self._jobs[job_id]
        new = replace(old, **changes)
        self._jobs[job_id] = new
        if "state" in changes and changes["state"] != old.state:
            self._event("job_state", job_id, new.step, old.state, new.state)

    def _set_step(self, job_id: int, step: str, **changes: Any) -> None:
        old = self._steps[job_id][step]
        self._steps[job_id][step] = replace(old, **changes)
        if "state" in changes and changes["state"] != old.state:
            self._event("step_state", job_id, step, old.state, changes["state"])

    def _dev(self, name: str, **changes: Any) -> None:
        self._devices[name] = replace(self._devices[name], **changes)

    def _get(self, job_id: int) -> JobSummary:
        try:
            return self._jobs[int(job_id)]
        except KeyError:
            raise FakeError(f"There is no job {job_id}.", "Pick a job from the queue.") from None

    # ----------------------------------------------------------------- reading
    def jobs(self, state: str | None = None, batch_id: str | None = None) -> list[JobSummary]:
        with self._lock:
            rows = [j for j in self._jobs.values()
                    if (not state or j.state == state) and (not batch_id or j.batch_id == batch_id)]
        return sorted(rows, key=lambda j: (-j.priority, j.id))

    def job(self, job_id: int) -> JobDetail:
        with self._lock:
            job = self._get(job_id)
            steps = tuple(self._steps[job.id][s] for s in STEPS)
            folder = self.folders.get(job.id)
            files = ()
            if job.state not in ("queued", "computing", "failed"):
                files = (FileInfo(f"jobs/{job.id}/layout.json", "result", 2048, "layout"),
                         FileInfo(f"jobs/{job.id}/lacing.exp", "embroidery", 4096, "export"))
            figures = {"patches": 4, "merge_sets": 12, "stitches": 1830} if files else {}
        return JobDetail(job, steps, files, figures, folder)

    def events(self, after_id: int = 0, limit: int = 500) -> list[EventInfo]:
        with self._lock:
            return [e for e in self._events if e.id > after_id][:limit]

    def devices(self) -> list[DeviceInfo]:
        with self._lock:
            return list(self._devices.values())

    def preview(self, detail: JobDetail) -> Preview:
        if not detail.files:
            return Preview((), "", "No pictures yet: the job has not been computed.")
        return sample_preview(detail.job.id)

    def materials(self) -> list[str]:
        return ["cotton", "felt", "leather", "neoprene", "paper"]

    def hoops(self) -> list[str]:
        return ["bernina-jumbo"]

    # ---------------------------------------------------------------- changing
    def add_job(self, name: str, *, material: str = "cotton", priority: int = 0, state: str = "queued",
                step: str | None = None, batch_id: str | None = None) -> int:
        """Put a job straight into ``state`` at ``step`` (for demos and screens): the
        steps before it are marked done; a ``needs_attention`` step is marked so too."""
        with self._lock:
            job_id = next(self._ids)
            self._jobs[job_id] = JobSummary(job_id, name, "queued", material, "bernina-jumbo",
                                            priority, batch_id)
            self._steps[job_id] = {s: StepInfo(s, KIND[s], "pending", instructions=instructions(s, material))
                                   for s in STEPS}
            self._event("submitted", job_id, material=material, priority=priority)
            if state == "queued":
                return job_id
            at = step or (state if state in STEPS else "laser_cut" if state == "ready" else
                          "wash" if state == "done" else "compute")
            upto = len(STEPS) if state == "done" else STEPS.index(at)
            for s in STEPS[:upto]:
                self._steps[job_id][s] = replace(self._steps[job_id][s], state="done", attempts=1)
            if state == "needs_attention":
                self._steps[job_id][at] = replace(self._steps[job_id][at], state="needs_attention", attempts=1,
                                                  message="interrupted: the dashboard stopped mid-step")
            self._set_job(job_id, state=state, step=at)
            return job_id

    def submit(self, paths: Sequence[Path], material: str, hoop: str, priority: int = 0,
               recipe: dict | None = None) -> list[int]:
        if material not in self.materials():
            raise FakeError(f"Unknown material '{material}'.", f"Use one of: {', '.join(self.materials())}.")
        missing = [str(p) for p in paths if not Path(p).is_file()]
        if missing:
            raise FakeError(f"Cannot read {', '.join(missing)}.", "Pick an existing mesh file.")
        return [self.add_job(Path(p).stem, material=material, priority=priority) for p in paths]

    def cancel(self, job_id: int) -> None:
        with self._lock:
            job = self._get(job_id)
            if job.state in ("done", "cancelled"):
                raise FakeError(f"Job {job_id} is already {job.state}.", "Nothing to cancel.")
            self._set_job(job.id, state="cancelled")

    def set_priority(self, job_id: int, priority: int) -> None:
        with self._lock:
            self._set_job(self._get(job_id).id, priority=int(priority))
            self._event("priority", job_id, priority=int(priority))

    def _check_at(self, job: JobSummary, step: str) -> None:
        if job.state == "needs_attention" and job.step == step:
            raise FakeError(f"Job {job.id}'s {step} was interrupted.", "Confirm it finished or redo it.")
        if job.state != step:
            raise FakeError(f"Job {job.id} is at '{job.state}', not at '{step}'.",
                            "Steps are done in order; finish the current one first.")

    def run_step(self, job_id: int, step: str) -> None:
        with self._lock:
            job = self._get(job_id)
            if job.state == "ready" and step == "laser_cut":
                self._set_job(job.id, state="laser_cut")
                job = self._get(job_id)
            self._check_at(job, step)
            if KIND.get(step) != "machine":
                raise FakeError(f"'{step}' is done by hand, not on a machine.", "Tick the checklist and confirm.")
            st = self._steps[job.id][step]
            if st.state != "pending":
                raise FakeError(f"Job {job.id}'s {step} was already {st.state}.", "Redo it explicitly to run it again.")
            name = DEVICE_OF[step]
            dev = self._devices[name]
            if not dev.connected:
                raise FakeError(f"The {name} machine is not connected.", "Check the cable and reconnect.")
            if dev.busy:
                raise FakeError(f"The {name} machine is busy with job {dev.job_id}.", "Wait for it to finish.")
            self._set_step(job.id, step, state="started", attempts=st.attempts + 1, device=name)
            self._flags.pop(name, None)
            running = "Run" if name == "laser" else "stitching"
            self._dev(name, state=running, job_id=job.id, step=step, progress=0.0, eta_s=self.machine_s,
                      laser_off=False if name == "laser" else None, message="",
                      log=(*dev.log[-20:], f"job {job.id} {step}: started"))
        self._simulate(job.id, step, name)

    def _simulate(self, job_id: int, step: str, name: str) -> None:
        tick = min(0.02, self.machine_s / 20)
        done = 0.0
        while done < 1.0:
            time.sleep(tick)
            with self._lock:
                flag = self._flags.get(name)
                dev = self._devices[name]
                if flag == "lost":
                    self._dev(name, connected=False, state="disconnected", laser_off=None,
                              message="Connection lost: the job is halted; nothing was resent.",
                              log=(*dev.log, "connection lost"))
                    self._set_step(job_id, step, state="needs_attention", message="connection lost")
                    self._set_job(job_id, state="needs_attention")
                    raise FakeError(f"The {name} machine's connection was lost during job {job_id}'s {step}.",
                                    "Check the cable, reconnect, then confirm or redo the step.")
                if flag == "abort":
                    self._dev(name, state="Alarm" if name == "laser" else "idle", progress=done, eta_s=None,
                              laser_off=True if name == "laser" else None,
                              message="Aborted by the operator." + (" The laser is off." if name == "laser" else ""),
                              log=(*dev.log, "aborted; laser off" if name == "laser" else "aborted"))
                    self._set_step(job_id, step, state="needs_attention", message="aborted by the operator")
                    self._set_job(job_id, state="needs_attention")
                    return
                if flag == "pause":
                    continue
                if name == "embroidery" and done >= 0.5 and flag != "colour_ok":
                    if dev.state != "colour_stop":
                        self._dev(name, state="colour_stop", waiting_for="change the top thread to the tunnel "
                                  "thread and the bobbin to a regular bobbin, then confirm",
                                  message="Colour stop: change the top thread to the tunnel thread and the "
                                          "bobbin to a regular bobbin, then continue.",
                                  log=(*dev.log, "colour stop after block 1"))
                    continue
                done = min(1.0, done + tick / self.machine_s)
                fill = 0.4 + 0.3 * ((done * 10) % 1.0) if name == "laser" else None
                self._dev(name, progress=done, eta_s=(1.0 - done) * self.machine_s, buffer_fill=fill,
                          position=(round(100 * done, 3), round(50 * done, 3), 0.0) if name == "laser" else None)
        with self._lock:
            dev = self._devices[name]
            self._dev(name, state="Idle" if name == "laser" else "finished", progress=1.0, eta_s=0.0,
                      laser_off=True if name == "laser" else None, message="",
                      buffer_fill=0.0 if name == "laser" else None, log=(*dev.log, f"job {job_id} {step}: finished"))
            self._set_step(job_id, step, state="done", message="machine finished")
            self._advance(job_id, step)

    def _advance(self, job_id: int, step: str) -> None:
        nxt = STEPS.index(step) + 1
        self._set_job(job_id, state=STEPS[nxt] if nxt < len(STEPS) else "done",
                      step=STEPS[nxt] if nxt < len(STEPS) else step)

    def confirm_step(self, job_id: int, step: str, ticked: Sequence[int] = (), note: str = "") -> None:
        with self._lock:
            job = self._get(job_id)
            st = self._steps[job.id].get(step)
            if st is None or st.kind == "compute":
                raise FakeError(f"'{step}' cannot be confirmed by the operator.", "Wait for compute to finish.")
            if job.state != "needs_attention":
                self._check_at(job, step)
                if st.kind == "machine":
                    raise FakeError(f"Job {job.id}'s {step} runs on its machine; it is not confirmed by hand.",
                                    "Start it on the machine (s).")
            self._set_step(job.id, step, state="done", message=note)
            self._event("step_confirmed", job.id, step, ticked=sorted(ticked))
            self._advance(job.id, step)

    def redo_step(self, job_id: int, step: str) -> None:
        with self._lock:
            job = self._get(job_id)
            if job.state in ("done", "cancelled") or step not in STEPS:
                raise FakeError(f"Job {job.id} cannot redo '{step}' from '{job.state}'.", "Submit it again.")
            st = self._steps[job.id][step]
            self._set_step(job.id, step, state="pending", message="redo")
            self._set_job(job.id, state="queued" if step == "compute" else step, step=step)
            self._event("redo", job.id, step, attempts=st.attempts)

    def pause(self, device: str) -> None:
        with self._lock:
            if not self._devices[device].busy:
                raise FakeError(f"The {device} machine is not running.", "Nothing to pause.")
            self._flags[device] = "pause"
            self._dev(device, state="Hold" if device == "laser" else "paused",
                      laser_off=True if device == "laser" else None, message="Paused.")

    def resume(self, device: str) -> None:
        with self._lock:
            if self._flags.get(device) != "pause":
                raise FakeError(f"The {device} machine is not paused.", "Nothing to resume.")
            del self._flags[device]
            self._dev(device, state="Run" if device == "laser" else "stitching", message="")

    def abort(self, device: str) -> DeviceInfo:
        with self._lock:
            self._flags[device] = "abort"
        deadline = time.monotonic() + 2.0
        while time.monotonic() < deadline:
            with self._lock:
                dev = self._devices[device]
                if not dev.busy and dev.state.lower() not in ("paused",):
                    return dev
            time.sleep(0.01)
        return self._devices[device]

    def continue_colour_stop(self, device: str) -> None:
        with self._lock:
            if self._devices[device].state != "colour_stop":
                raise FakeError(f"The {device} machine is not at a colour stop.", "Nothing to continue.")
            self._flags[device] = "colour_ok"
            self._dev(device, state="stitching", message="", waiting_for=None)

    def disconnect(self, device: str) -> None:
        """Fault injection: the machine's link drops (mid-job if one runs)."""
        with self._lock:
            if self._devices[device].busy:
                self._flags[device] = "lost"
            else:
                self._dev(device, connected=False, state="disconnected",
                          message="Connection lost.", laser_off=None)

    # --------------------------------------------------------------- lifetime
    def start(self) -> None:
        if self.auto_compute and self._compute_thread is None:
            self._compute_thread = threading.Thread(target=self._compute_loop, daemon=True, name="fake-compute")
            self._compute_thread.start()

    def _compute_loop(self) -> None:
        while not self._stop.wait(0.05):
            with self._lock:
                queued = [j for j in self.jobs(state="queued")]
                if not queued:
                    continue
                job = queued[0]
                self._set_job(job.id, state="computing", progress=0.0, progress_stage="mesh")
            for i in range(10):
                if self._stop.wait(self.compute_s / 10):
                    return
                with self._lock:
                    if self._jobs[job.id].state != "computing":
                        break
                    self._set_job(job.id, progress=(i + 1) / 10, progress_stage="flatten")
            with self._lock:
                if self._jobs[job.id].state == "computing":
                    self._set_step(job.id, "compute", state="done", attempts=1)
                    self._set_job(job.id, state="ready", step="laser_cut", progress=1.0, progress_stage=None)

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            for name, dev in self._devices.items():
                if dev.busy:
                    self._flags[name] = "abort"
