"""The operator's dashboard: ``embroform dashboard``.

One Textual app over a :class:`~tui.backend.Backend`. The event loop only
draws: every backend call runs in a thread worker, and the state shown comes
from a poll (a thread worker every ``poll_interval`` seconds reads the jobs,
the selected job, the devices and the new events and posts a
:class:`Snapshot`). Nothing the operator relies on lives only in the app: a
restart shows the same jobs, steps and events from the database.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from datetime import timezone
from pathlib import Path
from typing import Any

from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.css.query import NoMatches
from textual.message import Message
from textual.screen import Screen
from textual.widgets import Footer, TabbedContent, TabPane

from embroform.errors import EmbroFormError

from .backend import Backend, DeviceInfo, EventInfo, JobDetail, JobSummary, any_busy
from .preview_data import Preview
from .screens.devices import DevicePanel, DevicesPane
from .screens.job import JobPane
from .screens.log import LogPane
from .screens.modals import AskScreen, ConfirmScreen, HelpScreen, SubmitRequest, SubmitScreen
from .screens.queue import STATE_FILTERS, QueuePane
from .widgets.checklist import Checklist
from .widgets.line import Line

TABS = ("queue", "job", "devices", "log")


class Snapshot(Message):
    """What the poll read from the backend (posted from a worker thread)."""

    def __init__(self, jobs: list[JobSummary], detail: JobDetail | None, preview: Preview | None,
                 devices: list[DeviceInfo], events: list[EventInfo], error: str = "") -> None:
        super().__init__()
        self.jobs, self.detail, self.preview = jobs, detail, preview
        self.devices, self.events, self.error = devices, events, error


class Outcome(Message):
    """A backend call finished (``ok``) or was refused (message and hint)."""

    def __init__(self, label: str, ok: bool, text: str) -> None:
        super().__init__()
        self.label, self.ok, self.text = label, ok, text


def error_text(exc: BaseException) -> str:
    """The operator's paragraph for an error: message and hint for ours, the type otherwise."""
    if isinstance(exc, EmbroFormError):
        return f"{exc.message} {exc.hint}".strip()
    return f"Internal error ({type(exc).__name__}: {exc}). Report it; the machines were not told anything new."


class DashboardApp(App[None]):
    """The EmbroForm dashboard.

    Parameters
    ----------
    backend : Backend
        The job system and machines (``tui.adapters`` for the real ones).
    poll_interval : float
        Seconds between reads of the backend.
    tz : timezone, optional
        Time zone of the log's times (default: local).
    start_dir : Path, optional
        Where the submit dialog's file picker opens (default: the working folder).
    """

    CSS_PATH = "dashboard.tcss"
    TITLE = "EmbroForm"
    ENABLE_COMMAND_PALETTE = True
    BINDINGS = [
        Binding("q", "request_quit", "Quit"),
        Binding("question_mark,f1", "help", "Help", key_display="?"),
        Binding("1", "show_tab('queue')", "Queue", show=False),
        Binding("2", "show_tab('job')", "Job", show=False),
        Binding("3", "show_tab('devices')", "Devices", show=False),
        Binding("4", "show_tab('log')", "Log", show=False),
    ]

    def __init__(self, backend: Backend, *, poll_interval: float = 0.25, tz: timezone | None = None,
                 start_dir: Path | None = None) -> None:
        super().__init__()
        self.backend = backend
        self.poll_interval = poll_interval
        self.tz = tz
        self.start_dir = Path(start_dir or Path.cwd())
        self.state_filter: str | None = None
        self.batch_filter: str | None = None
        self.selected_job: int | None = None
        self.jobs_seen: list[JobSummary] = []
        self.detail: JobDetail | None = None
        self.devices_seen: list[DeviceInfo] = []
        self.material_keys: list[str] = []
        self.hoop_names: list[str] = []
        self.started = False
        self.snapshots = 0
        self._last_event_id = 0
        self._preview_key: tuple[Any, ...] | None = None
        self._preview: Preview | None = None
        self._last_error = ""
        self._shown: dict[str, Any] = {}
        self.reports: list[tuple[bool, str]] = []
        """Everything told to the operator, in order: ``(ok, text)``."""

    # ------------------------------------------------------------------ layout
    def compose(self) -> ComposeResult:
        yield Line("EmbroForm: starting…", id="status")
        with TabbedContent(initial="queue", id="tabs"):
            with TabPane("1 Queue", id="queue"):
                yield QueuePane(id="queue-pane")
            with TabPane("2 Job", id="job"):
                yield JobPane(id="job-pane")
            with TabPane("3 Devices", id="devices"):
                yield DevicesPane(id="devices-pane")
            with TabPane("4 Log", id="log"):
                yield LogPane(tz=self.tz, id="log-pane")
        yield Footer()

    def on_mount(self) -> None:
        # Kept as references: ``App.query_one`` searches the top screen, which is a
        # modal while a question is open.
        self.queue_pane = self.query_one(QueuePane)
        self.job_pane = self.query_one(JobPane)
        self.devices_pane = self.query_one(DevicesPane)
        self.log_pane = self.query_one(LogPane)
        self.status_bar = self.query_one("#status", Line)
        self.tabs = self.query_one(TabbedContent)
        self.run_worker(self._start, thread=True, group="start", exit_on_error=False)
        self.set_interval(self.poll_interval, self.poll)

    def _start(self) -> None:
        try:
            self.backend.start()
            materials, hoops = self.backend.materials(), self.backend.hoops()
        except Exception as exc:  # noqa: BLE001 - shown to the operator, the app stays up
            self.post_message(Outcome("start", False, error_text(exc)))
            return
        self.call_from_thread(self._started, materials, hoops)

    def _started(self, materials: list[str], hoops: list[str]) -> None:
        self.material_keys, self.hoop_names = materials, hoops
        self.started = True
        self._focus_tab(self.tabs.active or "queue")
        self.poll()

    # ------------------------------------------------------------------ polling
    def poll(self) -> None:
        """Read the backend in a worker thread (skipped until it has started)."""
        if self.started:
            self.run_worker(self._poll, thread=True, group="poll", exclusive=True, exit_on_error=False)

    def _poll(self) -> None:
        try:
            jobs = self.backend.jobs(self.state_filter, self.batch_filter)
            selected = self.selected_job
            detail = self.backend.job(selected) if selected is not None else None
            devices = self.backend.devices()
            events = self.backend.events(self._last_event_id)
        except Exception as exc:  # noqa: BLE001 - a poll failure is shown, the next poll retries
            self.post_message(Snapshot([], None, None, [], [], error=error_text(exc)))
            return
        preview = None
        if detail is not None:
            key = (detail.job.id, str(detail.folder), tuple((f.path, f.size) for f in detail.files))
            if key != self._preview_key:
                self._preview_key, self._preview = key, self.backend.preview(detail)
            preview = self._preview
        self.post_message(Snapshot(jobs, detail, preview, devices, events))

    def on_snapshot(self, snap: Snapshot) -> None:
        try:
            self._apply(snap)
        except NoMatches:  # a snapshot that arrives while the app is closing
            if self.is_running and self.queue_pane.is_attached:
                raise

    def _apply(self, snap: Snapshot) -> None:
        if snap.error:
            self.status_bar.set(f"EmbroForm: cannot read the job system: {snap.error}")
            if snap.error != self._last_error:
                self._last_error = snap.error
                self._report(False, snap.error)
            return
        self._last_error = ""
        self.snapshots += 1
        self._warn_disconnects(snap.devices)
        self.jobs_seen, self.devices_seen = snap.jobs, snap.devices
        if snap.detail is not None and snap.detail.job.id == self.selected_job:
            self.detail = snap.detail
        # Only what changed is redrawn: a quiet poll costs no layout.
        shown = (snap.jobs, self.state_filter, self.batch_filter)
        if shown != self._shown.get("queue"):
            self._shown["queue"] = shown
            self.queue_pane.show(snap.jobs, self.state_filter, self.batch_filter)
        shown_job = (self.detail, id(snap.preview), snap.devices)
        if shown_job != self._shown.get("job"):
            self._shown["job"] = shown_job
            self.job_pane.show(self.detail, snap.preview, snap.devices)
        if snap.devices != self._shown.get("devices"):
            self._shown["devices"] = snap.devices
            self.devices_pane.show(snap.devices)
        log = self.log_pane
        log.add(snap.events)
        self._last_event_id = max(self._last_event_id, log.last_id)
        self.status_bar.set(self.status_text())

    def _warn_disconnects(self, devices: Sequence[DeviceInfo]) -> None:
        before = {d.name: d.connected for d in self.devices_seen}
        for dev in devices:
            if before.get(dev.name) and not dev.connected:
                self._report(False, f"The {dev.name} machine is disconnected. {dev.message}".strip())

    def status_text(self) -> str:
        """One line: job counts and each machine's state."""
        counts: dict[str, int] = {}
        for job in self.jobs_seen:
            counts[job.state] = counts.get(job.state, 0) + 1
        attention = counts.get("needs_attention", 0)
        parts = [f"{len(self.jobs_seen)} jobs"]
        if attention:
            parts.append(f"{attention} NEED ATTENTION")
        for dev in self.devices_seen:
            state = dev.state if dev.connected else "DISCONNECTED"
            pct = f" {dev.progress * 100:.0f}%" if dev.busy and dev.progress is not None else ""
            parts.append(f"{dev.name} {state}{pct}")
        return "EmbroForm | " + " | ".join(parts) + " | ? help"

    # ------------------------------------------------------------ backend calls
    def call_backend(self, label: str, fn: Callable[..., Any], *args: Any,
                     done: Callable[[Any], str] | None = None, group: str = "action") -> None:
        """Run ``fn(*args)`` in a worker thread; report its result or its error."""

        def work() -> None:
            try:
                result = fn(*args)
            except Exception as exc:  # noqa: BLE001 - every refusal is shown to the operator
                self.post_message(Outcome(label, False, error_text(exc)))
                return
            self.post_message(Outcome(label, True, done(result) if done else ""))

        self.run_worker(work, thread=True, group=group, exit_on_error=False, name=label)

    def ask_then_call(self, question: str, yes: str, no: str, label: str, fn: Callable[..., Any], *args: Any,
                      done: Callable[[Any], str] | None = None, group: str = "action",
                      danger: bool = True) -> None:
        """Ask ``question``; on yes, :meth:`call_backend` ``fn(*args)``."""

        def answer(ok: bool | None) -> None:
            if ok:
                self.call_backend(label, fn, *args, done=done, group=group)

        self.push_screen(ConfirmScreen(question, yes, no, danger=danger), answer)

    def on_outcome(self, outcome: Outcome) -> None:
        if outcome.text or not outcome.ok:
            self._report(outcome.ok, outcome.text or f"{outcome.label} failed.")
        self.poll()

    def _report(self, ok: bool, text: str) -> None:
        self.reports.append((ok, text))
        self.notify(text, severity="information" if ok else "error", timeout=6 if ok else 12)
        self.log_pane.note(("" if ok else "error: ") + text)

    # ----------------------------------------------------------------- actions
    def action_show_tab(self, tab: str) -> None:
        self.tabs.active = tab
        self._focus_tab(tab)

    def on_tabbed_content_tab_activated(self, event: TabbedContent.TabActivated) -> None:
        if event.pane.id:
            self._focus_tab(event.pane.id)

    def _focus_tab(self, tab: str) -> None:
        """Put the focus inside the tab at once, so its key bindings are live (and in the
        Footer), and so no focus left behind in a hidden tab brings that tab back."""
        if self.tabs.active != tab:
            return  # the operator has moved on
        selector = {"queue": "#queue-table", "job": "#checklist, #job-buttons Button",
                    "devices": ".device Button", "log": "#event-log"}[tab]
        pane = self.tabs.query_one(f"TabPane#{tab}")
        focused = pane.screen.focused
        if focused is not None and pane in focused.ancestors:
            return
        for widget in pane.query(selector):
            if widget.focusable and widget.display:
                pane.screen.set_focus(widget)
                return

    def action_help(self) -> None:
        self.push_screen(HelpScreen())

    def on_queue_pane_open_job(self, message: QueuePane.OpenJob) -> None:
        self.open_job(message.job_id)

    def open_job(self, job_id: int) -> None:
        """Show ``job_id`` on the job tab."""
        if job_id != self.selected_job:
            self.detail = None
        self.selected_job = job_id
        self.action_show_tab("job")
        self.poll()

    def _queue_job(self) -> JobSummary | None:
        job_id = self.queue_pane.selected_job_id()
        if job_id is None and self.tabs.active == "job":
            job_id = self.selected_job
        job = next((j for j in self.jobs_seen if j.id == job_id), None)
        if job is None:
            self._report(False, "No job selected: pick one in the queue first.")
        return job

    def action_submit(self) -> None:
        def submitted(req: SubmitRequest | None) -> None:
            if req is not None:
                self.call_backend("submit", self.backend.submit, list(req.paths), req.material, req.hoop,
                                  req.priority, req.recipe, done=lambda ids: "Queued job(s) " + ", ".join(map(str, ids)) + ".")

        self.push_screen(SubmitScreen(self.start_dir, self.material_keys, self.hoop_names), submitted)

    def action_cancel_job(self) -> None:
        job = self._queue_job()
        if job is not None:
            self.ask_then_call(f"Cancel job {job.id} ({job.name})? This cannot be undone.", "Cancel the job",
                               "Keep it", "cancel", self.backend.cancel, job.id,
                               done=lambda _: f"Job {job.id} cancelled.")

    def action_priority(self, delta: int) -> None:
        job = self._queue_job()
        if job is not None:
            self.call_backend("priority", self.backend.set_priority, job.id, job.priority + int(delta))

    def action_cycle_state_filter(self) -> None:
        i = STATE_FILTERS.index(self.state_filter) if self.state_filter in STATE_FILTERS else 0
        self.state_filter = STATE_FILTERS[(i + 1) % len(STATE_FILTERS)]
        self.poll()

    def action_batch_filter(self) -> None:
        def answer(value: str | None) -> None:
            if value is not None:
                self.batch_filter = value or None
                self.poll()

        self.push_screen(AskScreen("Show only the batch (empty: all batches):", self.batch_filter or ""), answer)

    def _current_step(self) -> tuple[JobDetail, str] | None:
        detail = self.detail
        step = detail.current if detail else None
        if detail is None or step is None:
            self._report(False, "No job open: choose one in the queue (1) and press enter.")
            return None
        return detail, step.name

    def action_start_step(self) -> None:
        found = self._current_step()
        if found is None:
            return
        detail, step = found
        job = detail.job
        self.ask_then_call(
            f"Start {step} of job {job.id} ({job.name}) on its machine now? The step is recorded "
            "as started first; if it is interrupted it is never resent by itself.", "Start", "Not yet",
            f"{step} of job {job.id}", self.backend.run_step, job.id, step,
            done=lambda _: f"Job {job.id}: {step} finished on its machine.",
            group="machine", danger=False)

    def action_confirm_step(self) -> None:
        found = self._current_step()
        if found is None:
            return
        detail, step = found
        ticked = self.job_pane.ticked()
        items = self.job_pane.query_one(Checklist).items
        label, args = "confirm", (self.backend.confirm_step, detail.job.id, step, ticked)
        done = lambda _: f"Job {detail.job.id}: {step} confirmed done."  # noqa: E731
        if len(ticked) < len(items):
            self.ask_then_call(f"{len(items) - len(ticked)} of {len(items)} checklist items of {step} are not "
                               "ticked. Confirm the step is done anyway?", "Confirm", "Go back", label, *args,
                               done=done)
        else:
            self.call_backend(label, *args, done=done)

    def action_redo_step(self) -> None:
        found = self._current_step()
        if found is None:
            return
        detail, step = found
        job = detail.job
        self.ask_then_call(f"Redo {step} of job {job.id}? The step runs again from its start.", "Redo",
                           "Keep it", "redo", self.backend.redo_step, job.id, step,
                           done=lambda _: f"Job {job.id}: {step} will be done again.")

    def _device(self, want: Callable[[DeviceInfo], bool] | None = None) -> DeviceInfo | None:
        name = self.devices_pane.focused_device()
        devices = self.devices_seen
        dev = next((d for d in devices if d.name == name), None)
        if dev is None:
            dev = next((d for d in devices if (want or (lambda d: d.busy))(d)), None)
        if dev is None and self.detail is not None:
            dev = next((d for d in devices if d.job_id == self.detail.job.id), None)
        if dev is None:
            self._report(False, "No machine is running: nothing to control.")
        return dev

    def on_device_panel_command(self, message: DevicePanel.Command) -> None:
        dev = next((d for d in self.devices_seen if d.name == message.device), None)
        if dev is not None:
            {"pause": self._pause, "resume": self._resume, "abort": self._abort,
             "continue": self._colour_continue}[message.action](dev)

    def action_pause(self) -> None:
        dev = self._device()
        if dev:
            self._pause(dev)

    def action_resume(self) -> None:
        dev = self._device(lambda d: d.state.lower() in ("hold", "paused"))
        if dev:
            self._resume(dev)

    def action_abort(self) -> None:
        dev = self._device()
        if dev:
            self._abort(dev)

    def action_colour_continue(self) -> None:
        dev = self._device(lambda d: d.waiting_for is not None)
        if dev:
            self._colour_continue(dev)

    def _pause(self, dev: DeviceInfo) -> None:
        self.call_backend("pause", self.backend.pause, dev.name, done=lambda _: f"{dev.name}: paused.")

    def _resume(self, dev: DeviceInfo) -> None:
        self.call_backend("resume", self.backend.resume, dev.name, done=lambda _: f"{dev.name}: resumed.")

    def _abort(self, dev: DeviceInfo) -> None:
        def said(info: DeviceInfo) -> str:
            if info.laser_off:
                return f"{info.name}: aborted. The laser is off."
            if info.laser_off is False:
                return (f"{info.name}: aborted, but the controller has NOT confirmed the laser is off: "
                        "switch the laser off at the machine now.")
            return f"{info.name}: aborted."

        job = f" job {dev.job_id}'s {dev.step}" if dev.job_id is not None else " the job"
        self.ask_then_call(
            f"Abort{job} on {dev.name}? The machine stops now"
            + (", the laser is switched off" if dev.kind == "laser" else "")
            + ", and the step will need your attention (confirm or redo).", "Abort", "Keep running",
            "abort", self.backend.abort, dev.name, done=said, group="abort")

    def _colour_continue(self, dev: DeviceInfo) -> None:
        if dev.waiting_for is None:
            self._report(False, f"The {dev.name} machine is not waiting for you.")
            return
        what = "Colour stop: have you" if dev.state == "colour_stop" else "Have you done this:"
        self.ask_then_call(
            f"{what} {dev.waiting_for}?", "Done, continue", "Not yet", f"{dev.name} {dev.state}",
            self.backend.continue_colour_stop, dev.name,
            done=lambda _: f"{dev.name}: {dev.state.replace('_', ' ')} confirmed, going on.", danger=False)

    def action_request_quit(self) -> None:
        if not any_busy(self.devices_seen):
            self._quit_safely()
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self._quit_safely()

        busy = ", ".join(d.name for d in self.devices_seen if d.busy)
        self.push_screen(ConfirmScreen(
            f"A machine is running ({busy}). Quitting stops it (the laser is switched off) and its "
            "step will need your attention next time. Quit anyway?", "Quit", "Stay"), answer)

    def _quit_safely(self) -> None:
        def work() -> None:
            try:
                self.backend.close()
            finally:
                self.call_from_thread(self.exit)

        self.run_worker(work, thread=True, group="shutdown", exit_on_error=False)

    # ---------------------------------------------------------- command palette
    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        commands = [
            ("Queue", "Show the job queue (1)", lambda: self.action_show_tab("queue")),
            ("Job", "Show the open job and its step guide (2)", lambda: self.action_show_tab("job")),
            ("Devices", "Show the machines (3)", lambda: self.action_show_tab("devices")),
            ("Log", "Show the job database's events (4)", lambda: self.action_show_tab("log")),
            ("Submit meshes", "Queue a mesh file or a folder of meshes (n)", self.action_submit),
            ("Filter by state", "Cycle the queue's state filter (f)", self.action_cycle_state_filter),
            ("Filter by batch", "Show one batch only (b)", self.action_batch_filter),
            ("Start step on machine", "Stream the open job's step to its machine (s)", self.action_start_step),
            ("Confirm step", "The open job's step is done (y)", self.action_confirm_step),
            ("Redo step", "Do the open job's step again (r)", self.action_redo_step),
            ("Pause machine", "Feed hold / stop stitching (p)", self.action_pause),
            ("Resume machine", "Continue after a pause (u)", self.action_resume),
            ("Abort machine", "Stop the running job, laser off (a)", self.action_abort),
            ("Continue machine", "Done what the machine waits for: hoop, start, colour stop, "
                                 "completion (k)", self.action_colour_continue),
            ("Dashboard help", "Keys and the step order (?)", self.action_help),
        ]
        for title, help_text, callback in commands:
            yield SystemCommand(title, help_text, callback)

    def action_quit(self) -> None:  # the palette's and ctrl+q's quit go through the same question
        self.action_request_quit()


def run_dashboard(backend: Backend, **kwargs: Any) -> None:
    """Run the dashboard in the terminal until the operator quits."""
    DashboardApp(backend, **kwargs).run()


__all__ = ["DashboardApp", "Outcome", "Snapshot", "run_dashboard", "TABS"]
