"""The physical step machine: start, finish, confirm, redo, note, recover.

Physical steps run at most once. :func:`start_step` commits the step as
``started`` (with ``synchronous=FULL``) *before* the caller sends anything to a
machine. A machine step started by a process that drives the machine holds a
lease that the process renews; if the process dies (crash, power loss) the
lease expires and :func:`recover` turns the step into ``needs_attention``. Such
a step is never started again by itself: the operator either confirms it
finished (:func:`confirm`) or asks for it again (:func:`redo`), and only then
can it be started once more.

A step started without a lease (the operator runs a machine by hand, or a
manual step) stays ``started`` until the operator confirms it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from . import states
from .db import JobDB, now
from .errors import LeaseLost, TransitionError
from .queue import requeue
from .states import PHYSICAL_STEPS, STEP_KIND, JobState, StepKind, StepName


@dataclass(frozen=True)
class StepLease:
    """A process's hold on a started machine step.

    Attributes
    ----------
    job_id : int
    step : StepName
    token : int
        Fencing token of the step row.
    owner : str
    expires : float or None
        Epoch seconds; ``None`` for an operator-held step without a lease.
    """

    job_id: int
    step: StepName
    token: int
    owner: str
    expires: float | None


def _physical(step: StepName | str) -> StepName:
    try:
        s = StepName(str(step))
    except ValueError:
        s = None
    if s not in PHYSICAL_STEPS:
        raise TransitionError(f"'{step}' is not a physical step.", f"Physical steps: {', '.join(PHYSICAL_STEPS)}.")
    return s


def next_step(db: JobDB, job_id: int) -> StepName | None:
    """The physical step the operator can start now, or ``None``."""
    job = db.job(job_id)
    if job["state"] == JobState.READY:
        return StepName.LASER_CUT
    cur = states.step_of_state(job["state"])
    if cur is None:
        return None
    row = db.step(job_id, cur)
    if row["state"] == "pending":
        return cur
    if row["state"] == "done":
        i = states.physical_index(cur)
        return PHYSICAL_STEPS[i + 1] if i + 1 < len(PHYSICAL_STEPS) else None
    return None


def start_step(db: JobDB, job_id: int, step: StepName | str, *, operator: str | None = None,
               device_id: int | None = None, lease_s: float | None = None) -> StepLease:
    """Record a physical step as started; the caller may then send it to a machine.

    Parameters
    ----------
    lease_s : float, optional
        For a process that drives the machine: the lease it renews with
        :func:`renew_step`. ``None``: the operator holds the step until confirming it.

    Raises
    ------
    TransitionError
        If the step is not the next one, or it is started, needs attention, or done.
    """
    step = _physical(step)
    actor = operator or db.actor
    with db.write("start a step") as conn:
        job = db.job(job_id)
        row = db.step(job_id, step)
        i = states.physical_index(step)
        prev_state = JobState.READY if i == 0 else JobState(PHYSICAL_STEPS[i - 1].value)
        at_prev = job["state"] == prev_state and (i == 0 or db.step(job_id, PHYSICAL_STEPS[i - 1])["state"] == "done")
        at_self = job["state"] == step.value and row["state"] == "pending"
        if not (at_prev or at_self):
            if row["state"] in ("started", "needs_attention"):
                raise TransitionError(
                    f"Step '{step}' of job {job_id} is {row['state'].replace('_', ' ')}; it is never sent twice by itself.",
                    f"If it finished, confirm it (embroform step {job_id} confirm {step}); to do it again, "
                    f"redo it (embroform step {job_id} redo {step}).")
            states.check(job["state"], step.value, job_id=job_id)
            raise TransitionError(f"Step '{step}' of job {job_id} cannot start: the job is '{job['state']}' "
                                  f"and the step is '{row['state']}'.", "Finish the steps before it first.")
        t = now()
        token = int(row["token"]) + 1
        expires = t + lease_s if lease_s is not None else None
        conn.execute(
            "UPDATE steps SET state = 'started', attempts = attempts + 1, started_at = ?, finished_at = NULL, "
            "device_id = ?, operator = ?, token = ?, lease_owner = ?, lease_expires = ?, message = NULL "
            "WHERE id = ?", (t, device_id, operator, token, actor, expires, row["id"]))
        conn.execute("UPDATE jobs SET state = ?, step = ?, updated_at = ? WHERE id = ?",
                     (step.value, step.value, t, job_id))
        db.event(job_id, "step_started", step=step.value, actor=actor, from_state=job["state"],
                 to_state=step.value, attempt=int(row["attempts"]) + 1, device_id=device_id, token=token)
    return StepLease(job_id, step, token, actor, expires)


def _fence_step(db: JobDB, lease: StepLease) -> dict[str, Any]:
    row = db.step(lease.job_id, lease.step)
    if row["state"] != "started" or int(row["token"]) != lease.token:
        raise LeaseLost(
            f"Step '{lease.step}' of job {lease.job_id} is no longer held by {lease.owner} "
            f"(token {lease.token}); it is '{row['state']}' with token {row['token']}. The write was rejected.",
            "The step's lease expired (it now needs the operator's attention) or it was cancelled.")
    return row


def renew_step(db: JobDB, lease: StepLease, lease_s: float) -> StepLease:
    """Extend a machine step's lease; raises :class:`LeaseLost`."""
    t = now()
    with db.write("renew a step lease") as conn:
        row = _fence_step(db, lease)
        conn.execute("UPDATE steps SET lease_expires = ? WHERE id = ?", (t + lease_s, row["id"]))
    return StepLease(lease.job_id, lease.step, lease.token, lease.owner, t + lease_s)


def _finish(db: JobDB, job_id: int, step: StepName, row: dict[str, Any], *, kind: str, actor: str,
            operator: str | None, note: str | None, from_state: str, **detail: Any) -> None:
    t = now()
    last = step == PHYSICAL_STEPS[-1]
    new_job_state = JobState.DONE if last else JobState(step.value)
    db.conn.execute(
        "UPDATE steps SET state = 'done', finished_at = ?, lease_owner = NULL, lease_expires = NULL, "
        "operator = COALESCE(?, operator), note = COALESCE(?, note) WHERE id = ?", (t, operator, note, row["id"]))
    db.conn.execute("UPDATE jobs SET state = ?, step = ?, updated_at = ?, finished_at = ? WHERE id = ?",
                    (new_job_state.value, step.value, t, t if last else None, job_id))
    db.event(job_id, kind, step=step.value, actor=actor, from_state=from_state, to_state=new_job_state.value,
             operator=operator, note=note, **detail)


def finish_step(db: JobDB, lease: StepLease, *, message: str | None = None) -> None:
    """A machine reported the step complete (checked against the lease's token)."""
    with db.write("finish a step"):
        row = _fence_step(db, lease)
        job = db.job(lease.job_id)
        _finish(db, lease.job_id, lease.step, row, kind="step_finished", actor=lease.owner, operator=None,
                note=None, from_state=job["state"], message=message)


def attention(db: JobDB, lease: StepLease, message: str) -> None:
    """The machine reported a fault or the link was lost: the step needs the operator."""
    with db.write("flag a step for attention"):
        row = _fence_step(db, lease)
        _to_attention(db, lease.job_id, lease.step, row, message, actor=lease.owner)


def _to_attention(db: JobDB, job_id: int, step: StepName, row: dict[str, Any], message: str, actor: str) -> None:
    job = db.job(job_id)
    states.check(job["state"], JobState.NEEDS_ATTENTION, job_id=job_id)
    db.conn.execute("UPDATE steps SET state = 'needs_attention', lease_expires = NULL, message = ? WHERE id = ?",
                    (message, row["id"]))
    db.conn.execute("UPDATE jobs SET state = 'needs_attention', step = ?, updated_at = ? WHERE id = ?",
                    (step.value, now(), job_id))
    db.event(job_id, "needs_attention", step=step.value, actor=actor, from_state=job["state"],
             to_state="needs_attention", message=message)


def recover(db: JobDB) -> list[tuple[int, str]]:
    """Started machine steps whose lease expired become ``needs_attention``.

    Run by every worker between claims and before any step is started.
    Returns the (job id, step) pairs it flagged.
    """
    t = now()
    flagged: list[tuple[int, str]] = []
    stale = db.query("SELECT job_id, name FROM steps WHERE state = 'started' AND kind != 'compute' "
                     "AND lease_expires IS NOT NULL AND lease_expires < ?", (t,))
    for s in stale:
        with db.write("recover a step"):
            row = db.step(s["job_id"], s["name"])
            if row["state"] != "started" or row["lease_expires"] is None or row["lease_expires"] >= t:
                continue
            _to_attention(db, s["job_id"], StepName(s["name"]), row,
                          f"The process that ran this step ({row['lease_owner']}) stopped answering "
                          f"before the machine reported the end; the step was not resent.",
                          actor=db.actor)
            flagged.append((s["job_id"], s["name"]))
    return flagged


def confirm(db: JobDB, job_id: int, step: StepName | str, *, operator: str | None = None,
            note: str | None = None, ticked: list[int] | None = None) -> None:
    """The operator says the step is finished (a started manual step, or one needing attention).

    ``ticked`` lists the checklist items the operator ticked (recorded on the event).
    """
    step = _physical(step)
    with db.write("confirm a step"):
        job = db.job(job_id)
        row = db.step(job_id, step)
        held = row["state"] == "started" and row["lease_expires"] is not None and row["lease_expires"] >= now()
        if row["state"] not in ("started", "needs_attention") or held:
            why = "a machine is running it" if held else f"it is '{row['state']}'"
            raise TransitionError(f"Step '{step}' of job {job_id} cannot be confirmed: {why}.",
                                  "Only a started step or one needing attention can be confirmed.")
        _finish(db, job_id, step, row, kind="step_confirmed", actor=operator or db.actor, operator=operator,
                note=note, from_state=job["state"], was=row["state"], ticked=list(ticked or []))


def redo(db: JobDB, job_id: int, step: StepName | str, *, operator: str | None = None,
         note: str | None = None) -> None:
    """Do a step again: it and every later step go back to ``pending``.

    ``step`` may be ``compute`` (recompute the job). Refused while a machine
    holds a later step.
    """
    if str(step) == StepName.COMPUTE:
        requeue(db, job_id, reason=note or "redo compute", actor=operator)
        return
    step = _physical(step)
    with db.write("redo a step") as conn:
        job = db.job(job_id)
        row = db.step(job_id, step)
        if row["state"] == "pending" and job["state"] != JobState.NEEDS_ATTENTION:
            raise TransitionError(f"Step '{step}' of job {job_id} has not been started; there is nothing to redo.",
                                  f"Start it: embroform step {job_id} start {step}.")
        states.check(job["state"], step.value, redo=True, job_id=job_id)
        i = states.physical_index(step)
        later = [s.value for s in PHYSICAL_STEPS[i:]]
        marks = ", ".join("?" * len(later))
        busy = conn.execute(f"SELECT name FROM steps WHERE job_id = ? AND name IN ({marks}) AND state = 'started' "
                            "AND lease_expires IS NOT NULL AND lease_expires >= ?", (job_id, *later, now())).fetchone()
        if busy:
            raise TransitionError(f"Step '{busy[0]}' of job {job_id} is running on a machine.",
                                  "Abort it on the machine (or wait for it) before redoing.")
        conn.execute(f"UPDATE steps SET state = 'pending', lease_owner = NULL, lease_expires = NULL, "
                     f"finished_at = NULL WHERE job_id = ? AND name IN ({marks})", (job_id, *later))
        conn.execute("UPDATE jobs SET state = ?, step = ?, updated_at = ?, finished_at = NULL WHERE id = ?",
                     (step.value, step.value, now(), job_id))
        db.event(job_id, "step_redo", step=step.value, actor=operator or db.actor, from_state=job["state"],
                 to_state=step.value, operator=operator, note=note, reset=later)


def add_note(db: JobDB, job_id: int, step: StepName | str, text: str, *, operator: str | None = None) -> None:
    """Append an operator's note to a step (kept in the step row and as an event)."""
    name = str(step)
    with db.write("add a note") as conn:
        row = db.step(job_id, name)
        joined = f"{row['note']}\n{text}" if row["note"] else text
        conn.execute("UPDATE steps SET note = ? WHERE id = ?", (joined, row["id"]))
        db.event(job_id, "note", step=name, actor=operator or db.actor, operator=operator, text=text)


def is_machine(step: StepName | str) -> bool:
    """Whether a step is sent to a machine."""
    return STEP_KIND[StepName(str(step))] == StepKind.MACHINE
