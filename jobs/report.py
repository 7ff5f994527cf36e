"""Plain views of jobs for the command line, the dashboard and ``--json`` output."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from .db import JobDB
from .queue import current_artifacts
from .steps import next_step


def iso(t: float | None) -> str | None:
    """Epoch seconds as ``2026-12-13T16:40:00Z`` (``None`` stays ``None``)."""
    if t is None:
        return None
    return datetime.fromtimestamp(t, UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


_TIME_KEYS = ("created_at", "updated_at", "finished_at", "started_at", "lease_expires", "at")


def _times(row: dict[str, Any]) -> dict[str, Any]:
    return {k: (iso(v) if k in _TIME_KEYS and isinstance(v, int | float) else v) for k, v in row.items()}


def job_summary(job: dict[str, Any]) -> dict[str, Any]:
    """The fields of a job row shown in listings."""
    keys = ("id", "name", "state", "step", "material", "hoop", "priority", "batch_id", "attempts",
            "progress_stage", "progress", "error_stage", "error_message", "created_at", "updated_at")
    return _times({k: job[k] for k in keys})


def job_report(db: JobDB, job_id: int) -> dict[str, Any]:
    """Everything about one job: row, steps (with instructions), events, current files."""
    job = db.job(job_id)
    nxt = next_step(db, job_id)
    out = _times(dict(job))
    out["next_step"] = nxt.value if nxt else None
    names = {d["id"]: d["name"] for d in db.devices()}
    out["steps"] = [{**_times(s), "device": names.get(s["device_id"])} for s in db.steps(job_id)]
    out["events"] = [_times(e) for e in db.events(job_id)]
    out["files"] = [_times(a) for a in current_artifacts(db, job_id)]
    return out
