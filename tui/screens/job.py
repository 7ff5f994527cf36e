"""The job screen: stage picture, figures, files, and the step guide."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.widgets import Button

from ..backend import DeviceInfo, JobDetail, StepInfo
from ..preview_data import Preview
from ..widgets.checklist import Checklist
from ..widgets.line import Line, Tokens
from ..widgets.preview import PatternPreview

STEP_MARK = {"done": "[x]", "started": "[>]", "needs_attention": "[!]", "failed": "[!]",
             "cancelled": "[-]", "pending": "[ ]"}
"""Step states as text marks (readable without colour)."""

FIGURE_KEYS = ("patches", "flatten_rms_edge_error", "hoop_fill", "object_max_dim_mm", "merge_sets",
               "tunnels", "lacing_length_mm", "stitches", "stitch_time_s")
"""Figures of ``metrics.json`` (docs/metrics.md) shown under the preview, when present."""


def step_marks(detail: JobDetail) -> list[str]:
    """``["[x] compute", "[>] laser_cut", "[ ] stabiliser", ...]``"""
    return [f"{STEP_MARK.get(s.state, '[?]')} {s.name}" for s in detail.steps]


def settings_text(pairs: Sequence[Sequence[str]]) -> str:
    """The step's settings as ``Label: value`` lines (the catalogue's words and units)."""
    return "\n".join(f"{label}: {value}" for label, value in pairs)


def figures_text(detail: JobDetail) -> str:
    """A few of the pipeline's figures and the file list."""
    figs = [f"{k} {detail.figures[k]}" for k in FIGURE_KEYS if k in detail.figures]
    files = [f.path.rsplit("/", 1)[-1] for f in detail.files]
    text = "Figures: " + (", ".join(figs) if figs else "none yet")
    text += "\nFiles: " + (", ".join(files[:8]) + (" …" if len(files) > 8 else "") if files else "none yet")
    return text


def waiting_text(dev: DeviceInfo) -> str:
    """The banner for a machine that waits for the operator (the colour stop in capitals)."""
    head = "COLOUR STOP" if dev.state == "colour_stop" else f"THE {dev.name.upper()} MACHINE WAITS FOR YOU"
    return f"{head}: {dev.waiting_for}. Then press Continue (k)."


def guide_text(detail: JobDetail, step: StepInfo | None) -> str:
    """What to do now, for the step the job is at."""
    job = detail.job
    if job.state in ("queued", "computing"):
        text = "Computing the pattern. The steps at the machines start when the job is ready."
        compute = detail.step("compute")
        if compute is not None and compute.message:
            text += f"\nThe last attempt was given back: {compute.message}"
        return text
    if job.state == "failed":
        return f"The pipeline failed: {job.error or 'see the log'}.\nRedo (r) recomputes it."
    if job.state == "done":
        return "All steps are done. Pull the lacing string to form the object."
    if job.state == "cancelled":
        return "This job was cancelled."
    if step is None:
        return ""
    ins = step.instructions or {}
    text = f"{ins.get('title', step.name)}  ({step.kind} step, {step.state})"
    if ins.get("summary"):
        text += f"\n{ins['summary']}"
    if ins.get("settings_text"):
        text += "\n" + settings_text(ins["settings_text"])
    if ins.get("files"):
        text += "\nFiles: " + ", ".join(str(f).rsplit("/", 1)[-1] for f in ins["files"])
    if step.message:
        text += f"\nLast note: {step.message}"
    return text


class JobPane(Horizontal):
    """One job: the preview and figures on the left, the step guide on the right."""

    BINDINGS = [
        Binding("s", "app.start_step", "Start on machine"),
        Binding("y", "app.confirm_step", "Confirm"),
        Binding("r", "app.redo_step", "Redo"),
        Binding("k", "app.colour_continue", "Continue machine", show=False),
    ]

    def compose(self) -> ComposeResult:
        with Vertical(id="job-left"):
            yield PatternPreview(id="preview")
            yield Line("", id="job-figures")
        with VerticalScroll(id="job-guide"):
            yield Line("No job selected: choose one in the queue (1) with enter.", id="job-title")
            yield Tokens(id="job-steps")
            yield Line("", id="job-attention", classes="banner")
            yield Line("", id="job-colour-stop", classes="banner")
            yield Line("", id="job-step-text")
            yield Checklist(id="checklist")
            with Horizontal(id="job-buttons", classes="buttons"):
                yield Button("Start (s)", id="start", variant="primary", compact=True)
                yield Button("Confirm (y)", id="confirm", variant="success", compact=True)
                yield Button("Redo (r)", id="redo", variant="warning", compact=True)
                yield Button("Continue (k)", id="colour-continue", variant="primary", compact=True)

    def on_mount(self) -> None:
        self._checklist_key: tuple[Any, ...] | None = None
        self.detail: JobDetail | None = None
        self._show_banner("#job-attention", "")
        self._show_banner("#job-colour-stop", "")
        self.query_one("#colour-continue").display = False

    def _show_banner(self, selector: str, text: str) -> None:
        widget = self.query_one(selector, Line)
        widget.set(text)
        widget.display = bool(text)

    def ticked(self) -> list[int]:
        """Indices of the checklist items the operator has ticked."""
        return sorted(self.query_one(Checklist).ticked)

    def show(self, detail: JobDetail | None, preview: Preview | None, devices: Sequence[DeviceInfo]) -> None:
        """Show ``detail`` (``None``: no job selected)."""
        self.detail = detail
        if preview is not None:
            self.query_one(PatternPreview).show(preview)
        if detail is None:
            return
        job = detail.job
        step = detail.current
        self.query_one("#job-title", Line).set(
            f"Job {job.id}  {job.name}  material {job.material}  hoop {job.hoop}  state {job.state}"
        )
        self.query_one("#job-steps", Tokens).set(step_marks(detail))
        self.query_one("#job-figures", Line).set(figures_text(detail))
        self.query_one("#job-step-text", Line).set(guide_text(detail, step))
        physical = step is not None and step.kind != "compute" and job.state not in ("done", "cancelled")
        attention = ""
        if job.state == "needs_attention" or (step is not None and step.state == "needs_attention"):
            attention = (f"NEEDS ATTENTION: {step.name if step else 'the step'} was interrupted"
                         f"{': ' + step.message if step and step.message else ''}. It is never resent by "
                         "itself. Confirm (y) if it finished, or redo (r) to run it again.")
        self._show_banner("#job-attention", attention)
        waits = next((d for d in devices if d.job_id == job.id and d.waiting_for), None)
        self._show_banner("#job-colour-stop", waiting_text(waits) if waits else "")
        self.query_one("#colour-continue").display = waits is not None
        self.query_one("#start").display = physical and step is not None and step.kind == "machine"
        self.query_one("#confirm").display = physical
        self.query_one("#redo").display = job.state not in ("queued", "computing", "done", "cancelled")
        checklist = self.query_one(Checklist)
        items = list((step.instructions or {}).get("checklist", [])) if physical and step else []
        key = (job.id, step.name if step else None, step.attempts if step else 0, tuple(items))
        if key != self._checklist_key:
            self._checklist_key = key
            checklist.set_items(items)
        checklist.display = bool(items)

    async def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        action = {"start": "start_step", "confirm": "confirm_step", "redo": "redo_step",
                  "colour-continue": "colour_continue"}.get(event.button.id or "")
        if action:
            await self.run_action(f"app.{action}")
