"""The queue: every job with its state, material, priority, progress and step."""

from __future__ import annotations

from collections.abc import Sequence

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.message import Message
from textual.widgets import DataTable

from embroform import fabrication

from ..backend import JobSummary
from ..widgets.line import Line

STATE_FILTERS = (
    None, "queued", "computing", "ready", *(s.name for s in fabrication.physical_steps()),
    "needs_attention", "failed", "done", "cancelled",
)
"""What ``f`` cycles through (``None``: every state)."""

COLUMNS = ("id", "name", "state", "material", "pri", "step", "progress")


def progress_text(job: JobSummary) -> str:
    """``42% flatten`` while computing, the error for failed jobs, else blank."""
    if job.state == "computing" and job.progress is not None:
        return f"{job.progress * 100:3.0f}% {job.progress_stage or ''}".rstrip()
    if job.state in ("failed", "needs_attention") and job.error:
        return job.error
    return ""


def job_row(job: JobSummary) -> tuple[str, ...]:
    """The cells of one job's row (plain text: readable without colour)."""
    state = job.state.upper() if job.state in ("needs_attention", "failed") else job.state
    return (str(job.id), job.name, state, job.material, str(job.priority), job.step, progress_text(job))


class QueuePane(Vertical):
    """The job table with a filter line; posts :class:`QueuePane.OpenJob` on enter."""

    BINDINGS = [
        Binding("n", "app.submit", "Submit"),
        Binding("c", "app.cancel_job", "Cancel job"),
        Binding("plus,equals_sign", "app.priority(1)", "Pri+", key_display="+"),
        Binding("minus", "app.priority(-1)", "Pri-", key_display="-"),
        Binding("f", "app.cycle_state_filter", "Filter"),
        Binding("b", "app.batch_filter", "Batch", show=False),
    ]

    class OpenJob(Message):
        """The operator chose a job (enter on its row)."""

        def __init__(self, job_id: int) -> None:
            super().__init__()
            self.job_id = job_id

    def compose(self) -> ComposeResult:
        yield Line("", id="queue-filter")
        table: DataTable[str] = DataTable(id="queue-table", cursor_type="row", zebra_stripes=True)
        yield table

    def on_mount(self) -> None:
        table = self.query_one(DataTable)
        for col in COLUMNS:
            table.add_column(col, key=col)
        self._rows: tuple[tuple[str, ...], ...] = ()

    def show(self, jobs: Sequence[JobSummary], state: str | None, batch: str | None) -> None:
        """Show ``jobs``, keeping the cursor on the same job when the rows change."""
        counts = f"{len(jobs)} job(s)"
        self.query_one("#queue-filter", Line).set(
            f"Filter: state={state or 'all'} batch={batch or 'all'}   {counts}   "
            "f: state  b: batch  n: submit  enter: open"
        )
        rows = tuple(job_row(j) for j in jobs)
        if rows == self._rows:
            return
        table = self.query_one(DataTable)
        keep = self.selected_job_id()
        if [r[0] for r in rows] == [r[0] for r in self._rows]:
            for row in rows:
                for col, value in zip(COLUMNS, row, strict=True):
                    table.update_cell(row[0], col, value, update_width=True)
        else:
            table.clear()
            for row in rows:
                table.add_row(*row, key=row[0])
            if keep is not None and any(r[0] == str(keep) for r in rows):
                table.move_cursor(row=table.get_row_index(str(keep)))
        self._rows = rows

    def selected_job_id(self) -> int | None:
        """The job under the cursor, or ``None`` when the table is empty."""
        table = self.query_one(DataTable)
        if not table.row_count:
            return None
        key = table.coordinate_to_cell_key(table.cursor_coordinate).row_key
        return int(key.value) if key.value is not None else None

    def on_data_table_row_selected(self, event: DataTable.RowSelected) -> None:
        event.stop()
        if event.row_key.value is not None:
            self.post_message(self.OpenJob(int(event.row_key.value)))
