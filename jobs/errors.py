"""Errors of the job database, the queue and the step machine.

::

    EmbroFormError
    └── JobError                 anything the job system refuses or cannot do
        ├── DatabaseError        the database file is corrupted, locked, or too new
        ├── JobNotFound          no job (or step) with that id
        ├── TransitionError      a state change the step machine does not allow
        ├── LeaseLost            a write with a stale lease / fencing token
        └── SubmitError          a submission refused before anything was queued
"""

from __future__ import annotations

from embroform.errors import EmbroFormError


class JobError(EmbroFormError):
    """Base of the job system's deliberate errors."""


class DatabaseError(JobError):
    """The job database cannot be used (corrupted, locked, newer schema)."""

    exit_code = 3


class JobNotFound(JobError):
    """No job or step with the given id or name."""


class TransitionError(JobError):
    """The step machine refuses a state change (skip, going back without redo, ...)."""


class LeaseLost(JobError):
    """A worker's lease expired or its fencing token is stale; its write is rejected."""


class SubmitError(JobError):
    """A submission was refused; nothing was queued."""
