"""Fakes shared by the job tests: a pipeline stand-in and a machine that logs what it receives."""

from __future__ import annotations

import os
import time
from pathlib import Path

from embroform.progress import CancelToken
from jobs import queue
from jobs.db import JobDB
from jobs.states import StepName


def alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, waiting only for its parent to reap it, does not)."""
    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (ProcessLookupError, FileNotFoundError):
        return False


FAKE_GCODE = "G21\nG90\nM4 S0\nG0 X5 Y5\nG1 X40 Y5 F1200 S300\nG1 X40 Y30\nM5\nG0 X0 Y0\n"
"""A short laser program the GRBL simulator runs (the fake pipeline's ``cut.gcode``)."""


def wait_until(predicate, timeout: float = 20.0) -> None:
    """Poll ``predicate`` until it holds; fail the test after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError("timed out waiting")


def fake_runner(delay: float = 0.0, fail_at: str | None = None, stages=("mesh", "segment"), outputs=()):
    """A stand-in for run_pipeline: writes one file per stage (and the files named in ``outputs``,
    such as ``cut.gcode``, with the last stage), polls the cancel token."""

    def run(mesh_path, out_dir, params, *, until=None, repair=False, progress, cancel: CancelToken,
            on_stage_done, labels_path=None):
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        done = []
        for stage in stages:
            progress(stage, 0.0, "starting")
            end = time.monotonic() + delay
            while True:
                cancel.check()
                if time.monotonic() >= end:
                    break
                time.sleep(0.002)
            if stage == fail_at:
                raise ValueError(f"boom in {stage}")
            f = out / f"{stage}.json"
            f.write_text(f'{{"stage": "{stage}", "mesh": "{Path(mesh_path).name}"}}\n')
            made = [f]
            if stage == stages[-1]:
                for name in outputs:
                    made.append(out / name)
                    made[-1].write_text(f"; {name} of {Path(mesh_path).name}\n{FAKE_GCODE}")
            on_stage_done(stage, made)
            done.append(stage)
        return type("R", (), {"metrics": {"stages": done}, "files": ()})()

    return run


def computed(db: JobDB, job_id: int, outputs=()) -> None:
    """Run the job's compute step with the fake runner (to reach 'ready' quickly)."""
    from jobs.worker import run_job

    lease = queue.claim(db, "test-worker")
    assert lease is not None and lease.job_id == job_id
    assert run_job(db, lease, runner=fake_runner(outputs=outputs)) == "ready"


class FakeMachine:
    """A machine adapter that logs every job it receives to a file (one line per send)."""

    def __init__(self, kind: str, log: Path, *, seconds: float = 0.0, fault: str | None = None) -> None:
        self.name = f"fake-{kind}"
        self.kind = kind
        self.model = "fake"
        self.log, self.seconds, self.fault = log, seconds, fault

    def run(self, step: StepName, files, settings, progress, cancel: CancelToken) -> str:
        with open(self.log, "a") as fh:
            fh.write(f"{step} {os.getpid()}\n")
        end = time.monotonic() + self.seconds
        while time.monotonic() < end:
            cancel.check()
            time.sleep(0.01)
        if self.fault:
            from embroform.errors import EmbroFormError

            raise EmbroFormError(self.fault)
        return f"{step} finished"

    def sends(self) -> list[str]:
        return self.log.read_text().splitlines() if self.log.exists() else []
