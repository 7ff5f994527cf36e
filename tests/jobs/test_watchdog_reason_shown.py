"""The dashboard's job pane says why a computation was given back, and why it failed."""

from __future__ import annotations

from jobs import queue
from tui.adapters import JobsBackend
from tui.screens.job import guide_text


def test_job_pane_shows_the_give_back_reason_then_the_failure(db, submitted, data_dir):
    reason = "The computation made no progress for 181 s in stage 'layout' at 50% (tree 3/20 annealed)."
    backend = JobsBackend(data_dir, workers=0)
    try:
        assert queue.give_back(db, queue.claim(db, "w"), "layout", reason, limit=2) == "given_back"
        text = guide_text(backend.job(submitted), None)
        assert "given back" in text and "no progress for 181 s" in text
        assert queue.give_back(db, queue.claim(db, "w"), "layout", reason, limit=2) == "failed"
        text = guide_text(backend.job(submitted), None)
        assert text.startswith("The pipeline failed:") and "no progress for 181 s" in text
        assert "Attempt 2 of 2" in text
    finally:
        backend.close()
