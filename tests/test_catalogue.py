"""The fabrication catalogue is the one source of the steps.

A step added to ``embroform.fabrication.STEPS`` (before anything else is
imported, in a fresh interpreter) must appear in the job states and their
rules, the database schema and a job's step rows, the operator instructions,
report.pdf and the dashboard.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

SCRIPT = textwrap.dedent('''
    import dataclasses, sys
    from pathlib import Path
    from embroform import fabrication as fab

    def _quilt(ctx):
        return ("Quilt the sheet along the seams.", ("Quilt with a 3 mm running stitch.",),
                (("Stitch", "3 mm running stitch"),))

    quilt = fab.FabricationStep("quilt", fab.StepKind.MANUAL, None, "Quilt the seams", (), None, _quilt)
    names = [s.name for s in fab.STEPS]
    fab.STEPS = fab.STEPS[:names.index("wash")] + (quilt,) + fab.STEPS[names.index("wash"):]

    import trimesh
    from embroform.export.report import fabrication_steps, report_pdf
    from embroform.params import HOOPS, MATERIALS
    from jobs import queue, states, steps
    from jobs.db import JobDB
    from tui import fake
    from tui.screens.modals import HELP_TEXT
    from tui.screens.queue import STATE_FILTERS

    # the state machine
    assert "quilt" in [s.value for s in states.PHYSICAL_STEPS]
    assert states.allowed("embroider", "quilt") and states.allowed("quilt", "wash")
    assert not states.allowed("embroider", "wash")
    assert states.STEP_KIND[states.StepName("quilt")] is fab.StepKind.MANUAL

    # the database and a job walked through every step, quilt included
    tmp = Path(sys.argv[1])
    trimesh.creation.icosphere(subdivisions=1).export(tmp / "ball.obj")
    with JobDB.in_folder(tmp / "data") as db:
        job = queue.submit(db, [tmp / "ball.obj"], roots=[tmp]).job_ids[0]
        lease = queue.claim(db, "test")
        queue.complete(db, lease, {})
        walked = []
        for step in states.PHYSICAL_STEPS:
            steps.start_step(db, job, step, operator="ana")
            steps.confirm(db, job, step, operator="ana")
            walked.append(db.job(job)["state"])
        assert walked == ["laser_cut", "stabiliser", "engrave", "embroider", "quilt", "done"], walked
        row = db.step(job, "quilt")
        assert row["state"] == "done" and row["kind"] == "manual"
        # the operator instructions
        assert row["instructions"]["title"] == "Quilt the seams"
        assert row["instructions"]["settings_text"] == [["Stitch", "3 mm running stitch"]]

    # the report
    titles = [title for title, _ in fabrication_steps(MATERIALS["felt"], HOOPS["bernina-jumbo"])]
    assert titles.index("Quilt the seams") == titles.index("Wash out and pull up") - 1
    assert b"Quilt with a 3 mm running stitch" in report_pdf([], {}, MATERIALS["felt"], HOOPS["bernina-jumbo"])

    # the dashboard: the fake backend's steps, the queue's state filter, the help
    assert "quilt" in fake.STEPS and fake.instructions("quilt", "felt")["title"] == "Quilt the seams"
    assert "quilt" in STATE_FILTERS and "embroider → quilt → wash" in HELP_TEXT.replace("\\n", " ")
    print("catalogue ok")
''')


def test_a_step_added_to_the_catalogue_appears_everywhere(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True,
                          timeout=120, cwd=Path(__file__).resolve().parents[1])
    assert done.returncode == 0, done.stderr[-3000:]
    assert "catalogue ok" in done.stdout
