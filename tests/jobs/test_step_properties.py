"""Property test of the step machine: random operator actions keep every invariant."""

from __future__ import annotations

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from jobs import queue, steps
from jobs.db import JobDB
from jobs.errors import TransitionError
from jobs.states import PHYSICAL_STEPS, JobState
from tests.jobs.jobfakes import computed

ACTIONS = st.lists(
    st.tuples(st.sampled_from(["start", "confirm", "redo", "cancel", "requeue"]),
              st.sampled_from([s.value for s in PHYSICAL_STEPS])),
    min_size=1, max_size=25,
)


def _snapshot(db: JobDB, job_id: int) -> str:
    return json.dumps([db.job(job_id)["state"], [(s["name"], s["state"], s["attempts"]) for s in db.steps(job_id)]])


def _check_invariants(db: JobDB, job_id: int) -> None:
    job = db.job(job_id)
    by = {s["name"]: s for s in db.steps(job_id)}
    started = [n for n, s in by.items() if s["state"] == "started"]
    assert len(started) <= 1
    names = [s.value for s in PHYSICAL_STEPS]
    if job["state"] in names:
        i = names.index(job["state"])
        assert all(by[n]["state"] == "done" for n in names[:i]), (job["state"], by)
        assert all(by[n]["state"] == "pending" for n in names[i + 1:])
    if job["state"] == JobState.DONE:
        assert all(by[n]["state"] == "done" for n in names)
    if job["state"] == JobState.NEEDS_ATTENTION:
        assert [n for n, s in by.items() if s["state"] == "needs_attention"] == [job["step"]]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(actions=ACTIONS)
def test_random_actions_keep_the_machine_consistent(db, meshes, actions):
    job_id = queue.submit(db, [meshes / "ball.obj"], roots=[meshes]).job_ids[0]
    computed(db, job_id)
    for action, step in actions:
        before, n_events = _snapshot(db, job_id), len(db.events(job_id))
        try:
            if action == "start":
                steps.start_step(db, job_id, step)
            elif action == "confirm":
                steps.confirm(db, job_id, step)
            elif action == "redo":
                steps.redo(db, job_id, step)
            elif action == "cancel":
                queue.cancel(db, job_id)
            else:
                queue.requeue(db, job_id)
                computed(db, job_id)
                n_events += 3  # the recomputation's claim, stage files and result
        except TransitionError:
            assert _snapshot(db, job_id) == before  # a refused action changes nothing
            assert len(db.events(job_id)) == n_events
            continue
        assert len(db.events(job_id)) >= n_events + 1  # every change has its event
        _check_invariants(db, job_id)
