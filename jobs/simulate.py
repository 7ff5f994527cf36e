"""``embroform simulate``: one job from submission to ``done`` on mock machines.

The job is submitted and computed like any other (same database, same worker
code), then walked through every physical step: machine steps go through the
device adapters (:mod:`jobs.devices`: controller's GRBL simulator and mock
embroidery machine) with :func:`jobs.machine.run_machine_step`; manual steps,
the embroidery session's waits (hoop and calibration, start, colour stop,
completion) are confirmed automatically and say so in the audit log. The timeline is the job's own event log.

When the pipeline run stopped before the ``export`` stage there is no laser or
embroidery file; the simulator then writes clearly named placeholder files in
the job's ``sim/`` folder and records that in the step's note.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import queue, steps
from .db import JobDB
from .devices import DESIGN_SUFFIXES, GCODE_SUFFIXES, placeholder_design, placeholder_program
from .machine import MachineAdapter, run_machine_step, step_files
from .states import DEVICE_KIND, PHYSICAL_STEPS, StepName
from .worker import Runner, work

OPERATOR = "simulator"


@dataclass(frozen=True)
class Simulation:
    """How a simulated job went.

    Attributes
    ----------
    job_id : int
    state : str
        The job's final state (``done`` when every step went through).
    timeline : list of dict
        The job's events: ``t_s`` (seconds since submission), ``kind``, ``step``,
        ``to_state``, ``actor``, ``what``.
    placeholders : list of str
        Machine files the simulator had to make up (paths relative to the data folder).
    """

    job_id: int
    state: str
    timeline: list[dict[str, Any]] = field(default_factory=list)
    placeholders: list[str] = field(default_factory=list)


class AutoOperator:
    """The simulator's operator: answers every wait of a machine session at once, with a note.

    Pass it as the ``operator`` of :func:`jobs.devices.mock_embroidery`;
    :func:`simulate` binds it to the job it runs.
    """

    def __init__(self) -> None:
        self.db: JobDB | None = None
        self.job_id: int | None = None
        self.answered: list[tuple[str, str]] = []

    def __call__(self, stage: str, text: str) -> None:
        self.answered.append((stage, text))
        if self.db is not None and self.job_id is not None:
            steps.add_note(self.db, self.job_id, StepName.EMBROIDER, f"{text} (done by the simulator)",
                           operator=OPERATOR)


def timeline(db: JobDB, job_id: int) -> list[dict[str, Any]]:
    """The job's events with times relative to its first event."""
    events = db.events(job_id)
    t0 = events[0]["at"] if events else 0.0
    out = []
    for e in events:
        d = e["detail"] or {}
        what = d.get("stage") or d.get("message") or d.get("note") or d.get("text") or ""
        out.append({"t_s": round(e["at"] - t0, 3), "kind": e["kind"], "step": e["step"],
                    "to_state": e["to_state"], "actor": e["actor"], "what": what})
    return out


def _files_for(db: JobDB, job_id: int, step: StepName, placeholders: list[str]) -> list[Path]:
    files = step_files(db, job_id, step)
    wanted = DESIGN_SUFFIXES if step == StepName.EMBROIDER else GCODE_SUFFIXES
    if any(f.suffix.lower() in wanted for f in files):
        return files
    folder = db.data_dir / db.job(job_id)["folder"] / "sim"
    if step == StepName.EMBROIDER:
        made = placeholder_design(folder)
    else:
        settings = db.step(job_id, step)["instructions"].get("settings", {})
        made = placeholder_program(folder, step, settings.get("cut") or settings.get("engrave") or {})
    rel = made.relative_to(db.data_dir).as_posix()
    placeholders.append(rel)
    steps.add_note(db, job_id, step, f"simulator: the pipeline wrote no machine file for this step; sent the placeholder {rel}",
                   operator=OPERATOR)
    return [made]


def simulate(
    db: JobDB,
    mesh: str | Path,
    *,
    laser: MachineAdapter,
    embroidery: MachineAdapter,
    until: str | None = None,
    material: str = "felt",
    hoop: str = "bernina-jumbo",
    roots: list[Path] | None = None,
    runner: Runner | None = None,
    operator: AutoOperator | None = None,
    log: Callable[[str], None] | None = None,
) -> Simulation:
    """Submit ``mesh``, compute it, and walk it through every physical step on the given machines.

    ``operator`` (the embroidery adapter's) is bound to the job so its answers are noted on it.
    """
    say = log or (lambda _m: None)
    job_id = queue.submit(db, [mesh], material=material, hoop=hoop, until=until, roots=roots).job_ids[0]
    if operator is not None:
        operator.db, operator.job_id = db, job_id
    say(f"job {job_id} submitted")
    work(db.data_dir, burst=True, job_id=job_id, runner=runner)
    placeholders: list[str] = []
    job = db.job(job_id)
    say(f"job {job_id} {job['state']}" + (f": {job['error_message']}" if job["error_message"] else ""))
    if job["state"] != "ready":
        return Simulation(job_id, job["state"], timeline(db, job_id), placeholders)
    machines = {"laser": laser, "embroidery": embroidery}
    for step in PHYSICAL_STEPS:
        kind = DEVICE_KIND.get(step)
        if kind is None:
            steps.start_step(db, job_id, step, operator=OPERATOR)
            steps.confirm(db, job_id, step, operator=OPERATOR, note="confirmed automatically by the simulator")
            say(f"job {job_id} {step}: confirmed")
            continue
        files = _files_for(db, job_id, step, placeholders)
        end = run_machine_step(db, job_id, step, machines[kind], operator=OPERATOR, files=files)
        say(f"job {job_id} {step}: {end}")
        if end != "done":
            break
    return Simulation(job_id, db.job(job_id)["state"], timeline(db, job_id), placeholders)
