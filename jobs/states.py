"""Job and step states, and the transition rules of the step machine.

A job walks ``queued → computing → ready →`` the physical steps of
:data:`embroform.fabrication.STEPS` (``laser_cut → stabiliser → engrave →
embroider → wash``) ``→ done``. Beside that line are ``failed`` (the pipeline
raised), ``cancelled`` (terminal) and ``needs_attention`` (a physical step was
interrupted or its machine reported a fault: the operator must confirm it
finished or redo it).

A job in a physical state ``S`` is *at* step ``S``: the step's own row says
whether it is ``pending`` (after a redo), ``started`` or ``done``. Going to the
next step needs the current one ``done``; going back needs an explicit redo.
"""

from __future__ import annotations

from enum import StrEnum

from embroform import fabrication
from embroform.fabrication import StepKind

from .errors import TransitionError

_CATALOGUE = fabrication.STEPS

JobState = StrEnum("JobState", [(n.upper(), n) for n in (
    "queued", "computing", "ready", *(s.name for s in fabrication.physical_steps()),
    "done", "failed", "cancelled", "needs_attention")])
JobState.__doc__ = "Where a job is in its life: the line of the catalogue's steps, and the states beside it."

StepName = StrEnum("StepName", [(s.name.upper(), s.name) for s in _CATALOGUE])
StepName.__doc__ = "The steps of a job (embroform.fabrication.STEPS): compute, then the physical steps."


class StepState(StrEnum):
    """The state of one step row."""

    PENDING = "pending"
    STARTED = "started"
    DONE = "done"
    FAILED = "failed"
    NEEDS_ATTENTION = "needs_attention"
    CANCELLED = "cancelled"


PHYSICAL_STEPS: tuple[StepName, ...] = tuple(StepName(s.name) for s in fabrication.physical_steps())
"""The physical steps in the catalogue's order (paper section 5.2)."""

ALL_STEPS: tuple[StepName, ...] = tuple(StepName(s.name) for s in _CATALOGUE)

STEP_KIND: dict[StepName, StepKind] = {StepName(s.name): s.kind for s in _CATALOGUE}

DEVICE_KIND: dict[StepName, str] = {StepName(s.name): s.device for s in _CATALOGUE if s.device}
"""Which kind of machine a machine step runs on."""

TERMINAL: frozenset[JobState] = frozenset({JobState.DONE, JobState.CANCELLED})

_PHYSICAL_STATES = tuple(JobState(s.value) for s in PHYSICAL_STEPS)

# Forward (and sideways) job transitions; going back is only allowed through redo.
_FORWARD: dict[JobState, frozenset[JobState]] = {
    JobState.QUEUED: frozenset({JobState.COMPUTING, JobState.CANCELLED}),
    JobState.COMPUTING: frozenset(
        # computing -> computing: reclaimed by another worker after lease expiry;
        # computing -> queued: released by a worker that shuts down cleanly.
        {JobState.COMPUTING, JobState.QUEUED, JobState.READY, JobState.FAILED, JobState.CANCELLED}
    ),
    JobState.READY: frozenset({JobState.LASER_CUT, JobState.CANCELLED}),
    JobState.FAILED: frozenset({JobState.QUEUED, JobState.CANCELLED}),
    JobState.NEEDS_ATTENTION: frozenset({*_PHYSICAL_STATES, JobState.DONE, JobState.CANCELLED}),
    JobState.DONE: frozenset(),
    JobState.CANCELLED: frozenset(),
}
for _i, _s in enumerate(_PHYSICAL_STATES):
    _next = _PHYSICAL_STATES[_i + 1] if _i + 1 < len(_PHYSICAL_STATES) else JobState.DONE
    _FORWARD[_s] = frozenset({_next, JobState.NEEDS_ATTENTION, JobState.CANCELLED})


def physical_index(step: StepName | str) -> int:
    """Position of a physical step in :data:`PHYSICAL_STEPS` (0 for laser_cut)."""
    return PHYSICAL_STEPS.index(StepName(step))


def step_of_state(state: JobState | str) -> StepName | None:
    """The physical step a job state names, or ``None``."""
    try:
        step = StepName(str(state))
    except ValueError:
        return None
    return step if step in PHYSICAL_STEPS else None


def allowed(current: JobState | str, target: JobState | str, *, redo: bool = False) -> bool:
    """Whether a job may go from ``current`` to ``target``.

    With ``redo=True`` a job at or past a physical step (or failed, or needing
    attention) may also go back to an earlier physical step, to the same one,
    or to ``queued`` (recompute); ``done`` and ``cancelled`` stay terminal.
    """
    cur, tgt = JobState(current), JobState(target)
    if tgt in _FORWARD[cur]:
        return True
    if not redo or cur in TERMINAL:
        return False
    if tgt == JobState.QUEUED:
        return cur not in (JobState.QUEUED, JobState.COMPUTING)
    if tgt in _PHYSICAL_STATES:
        if cur in (JobState.NEEDS_ATTENTION,):
            return True
        if cur in _PHYSICAL_STATES:
            return _PHYSICAL_STATES.index(tgt) <= _PHYSICAL_STATES.index(cur)
    return False


def check(current: JobState | str, target: JobState | str, *, redo: bool = False, job_id: int | None = None) -> None:
    """Raise :class:`~jobs.errors.TransitionError` unless the transition is allowed."""
    if allowed(current, target, redo=redo):
        return
    who = f"Job {job_id}" if job_id is not None else "The job"
    if not redo and _is_back(current, target):
        hint = f"Going back needs an explicit redo: embroform step {job_id or 'ID'} redo {target}."
    elif JobState(current) in TERMINAL:
        hint = f"'{current}' is final."
    else:
        hint = "Steps are done in order: " + " → ".join(_LINE) + "."
    raise TransitionError(f"{who} cannot go from '{current}' to '{target}'.", hint)


_LINE = (JobState.QUEUED, JobState.COMPUTING, JobState.READY, *_PHYSICAL_STATES, JobState.DONE)


def _is_back(current: JobState | str, target: JobState | str) -> bool:
    """Whether ``target`` lies at or before ``current`` on the job's line."""
    try:
        return _LINE.index(JobState(target)) <= _LINE.index(JobState(current))
    except ValueError:
        return False
