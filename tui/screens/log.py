"""The log: the job database's events, live."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime, timezone

from textual.app import ComposeResult
from textual.containers import Vertical
from textual.widgets import RichLog

from ..backend import EventInfo
from ..widgets.line import Line

_SKIP_DETAIL = {"traceback"}


def event_line(event: EventInfo, tz: timezone | None = None) -> str:
    """One event as a line: time, job, step, change, detail, actor."""
    when = datetime.fromtimestamp(event.at, tz).strftime("%H:%M:%S")
    parts = [when]
    if event.job_id is not None:
        parts.append(f"job {event.job_id}")
    if event.step:
        parts.append(event.step)
    parts.append(event.kind)
    if event.from_state or event.to_state:
        parts.append(f"{event.from_state or '-'} -> {event.to_state or '-'}")
    detail = ", ".join(f"{k}={v}" for k, v in sorted(event.detail.items()) if k not in _SKIP_DETAIL)
    if detail:
        parts.append(f"({detail})")
    if event.actor:
        parts.append(f"by {event.actor}")
    return " ".join(parts)


class LogPane(Vertical):
    """Appends new events as they arrive."""

    def __init__(self, *, tz: timezone | None = None, id: str | None = None) -> None:
        super().__init__(id=id)
        self.tz = tz
        self.last_id = 0

    def compose(self) -> ComposeResult:
        yield Line("Events of the job database, newest last.", id="log-title")
        yield RichLog(id="event-log", max_lines=2000, wrap=True)

    def add(self, events: Sequence[EventInfo]) -> None:
        """Write the events newer than the last one shown."""
        log = self.query_one("#event-log", RichLog)
        for event in events:
            if event.id > self.last_id:
                log.write(event_line(event, self.tz))
                self.last_id = event.id

    def note(self, text: str) -> None:
        """A line from the dashboard itself (an error shown to the operator)."""
        self.query_one("#event-log", RichLog).write(text)
