"""Modal screens: confirmation, help, submitting meshes, a one-line question."""

from __future__ import annotations

import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Button, DirectoryTree, Input, Label, Select, Static

from embroform import fabrication
from embroform.errors import EmbroFormError

from ..cli.pipeline_cmds import parse_recipe_options

MESH_SUFFIXES = (".obj", ".stl", ".ply", ".off", ".glb")


class ConfirmScreen(ModalScreen[bool]):
    """Ask a yes/no question; dismisses with ``True`` for yes.

    ``y``/``n`` answer from the keyboard; ``escape`` is no.
    """

    BINDINGS = [
        Binding("y", "answer(True)", "Yes"),
        Binding("n,escape", "answer(False)", "No"),
    ]

    def __init__(self, question: str, yes: str = "Yes", no: str = "No", *, danger: bool = True) -> None:
        super().__init__()
        self.question = question
        self.yes, self.no, self.danger = yes, no, danger

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog", classes="dialog"):
            yield Static(self.question, markup=False, id="question")
            with Horizontal(classes="buttons"):
                yield Button(f"{self.yes} (y)", id="yes", variant="error" if self.danger else "primary")
                yield Button(f"{self.no} (n)", id="no")

    def on_mount(self) -> None:
        self.query_one("#no", Button).focus()

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.dismiss(event.button.id == "yes")

    def action_answer(self, value: bool) -> None:
        self.dismiss(value)


HELP_TEXT = """\
EmbroForm dashboard: every job of the shop, step by step.

Tabs           1 Queue   2 Job   3 Devices   4 Log     (Tab moves between widgets)
Anywhere       ? this help   ctrl+p commands   q quit (asks first while a machine runs)

Queue          enter open the job   n submit meshes   c cancel the job
               + / - priority   f cycle the state filter   b batch filter
Job            s start the step on its machine   space tick a checklist item
               y confirm the step is done   r redo the step
               k continue a machine that waits for you (hoop and calibration,
                 start, the colour stop: thread and bobbin, completion)
Devices        p pause   u resume   a abort (asks first; says when the laser is off)
               k continue a machine that waits for you

{line}

Without colour: state names are written out; the preview draws patches dim,
merge points as small crosses and the route bold.
""".format(line=textwrap.fill(
    "A job goes: queued → computing → ready → " + " → ".join(s.name for s in fabrication.physical_steps())
    + " → done. Machine steps are recorded as started before anything is sent; a step interrupted by a "
    "crash or a lost link shows as needs_attention and is never resent by itself: confirm that it "
    "finished, or redo it.", 79))


class HelpScreen(ModalScreen[None]):
    """Key bindings and the step order."""

    BINDINGS = [Binding("escape,q,question_mark,f1", "close", "Close")]

    def compose(self) -> ComposeResult:
        with VerticalScroll(id="help", classes="dialog"):
            yield Static(HELP_TEXT, markup=False, id="help-text")
            yield Button("Close (esc)", id="close")

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        self.dismiss(None)

    def action_close(self) -> None:
        self.dismiss(None)


class MeshTree(DirectoryTree):
    """A file picker showing folders and mesh files only, with plain-text icons."""

    ICON_NODE_EXPANDED = "- "
    ICON_NODE = "+ "
    ICON_FILE = "  "

    def filter_paths(self, paths: Iterable[Path]) -> Iterable[Path]:
        return [p for p in paths if not p.name.startswith(".")
                and (p.is_dir() or p.suffix.lower() in MESH_SUFFIXES)]


@dataclass(frozen=True)
class SubmitRequest:
    """What the operator asked to submit."""

    paths: tuple[Path, ...]
    material: str
    hoop: str
    priority: int
    recipe: dict = field(default_factory=dict)
    """The recipe (:data:`embroform.params.RECIPE_KEYS`) of the options line."""


class SubmitScreen(ModalScreen[SubmitRequest | None]):
    """Pick a mesh file (or a folder: a batch), material, hoop and priority."""

    BINDINGS = [Binding("escape", "dismiss_none", "Cancel")]

    def __init__(self, start: Path, materials: Sequence[str], hoops: Sequence[str]) -> None:
        super().__init__()
        self.start = Path(start)
        self.material_keys = list(materials)
        self.hoop_names = list(hoops)

    def compose(self) -> ComposeResult:
        with Vertical(id="submit", classes="dialog"):
            yield Label("Submit meshes: pick a file, or a folder for a batch", classes="title")
            yield MeshTree(self.start, id="tree")
            yield Input(placeholder="path of a mesh file or folder", id="path", compact=True)
            with Horizontal(classes="fields labels"):
                yield Label("material", classes="field-label")
                yield Label("hoop", classes="field-label")
                yield Label("priority", classes="field-label priority-label")
            with Horizontal(classes="fields values"):
                yield Select([(m, m) for m in self.material_keys], prompt="material", id="material",
                             value=self.material_keys[0] if self.material_keys else Select.NULL,
                             allow_blank=False, compact=True)
                yield Select([(h, h) for h in self.hoop_names], prompt="hoop", id="hoop",
                             value=self.hoop_names[0] if self.hoop_names else Select.NULL,
                             allow_blank=False, compact=True)
                yield Input("0", placeholder="priority", id="priority", type="integer", compact=True)
            yield Input(placeholder="options as for 'embroform run', e.g. --criteria top10 --size-mm 90",
                        id="options", compact=True)
            yield Static("", markup=False, id="submit-error")
            with Horizontal(classes="buttons"):
                yield Button("Submit", id="ok", variant="primary")
                yield Button("Cancel (esc)", id="cancel")

    def on_directory_tree_file_selected(self, event: DirectoryTree.FileSelected) -> None:
        self.query_one("#path", Input).value = str(event.path)

    def on_directory_tree_directory_selected(self, event: DirectoryTree.DirectorySelected) -> None:
        self.query_one("#path", Input).value = str(event.path)

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id == "cancel":
            self.dismiss(None)
            return
        self.submit()

    def submit(self) -> None:
        """Check the form is filled in and dismiss with the request.

        Only the form's completeness is checked here; whether the mesh and the
        material are acceptable is for the job system to say.
        """
        text = self.query_one("#path", Input).value.strip()
        error = self.query_one("#submit-error", Static)
        if not text:
            error.update("Pick a mesh file or a folder first.")
            return
        path = Path(text).expanduser()
        if path.is_dir():
            paths = tuple(sorted(p for p in path.iterdir() if p.suffix.lower() in MESH_SUFFIXES))
            if not paths:
                error.update(f"The folder {path} holds no mesh files ({', '.join(MESH_SUFFIXES)}).")
                return
        else:
            paths = (path,)
        try:
            priority = int(self.query_one("#priority", Input).value or 0)
        except ValueError:
            error.update("The priority must be a whole number.")
            return
        try:
            recipe = parse_recipe_options(self.query_one("#options", Input).value)
        except EmbroFormError as exc:
            error.update(f"{exc.message} {exc.hint}")
            return
        material = self.query_one("#material", Select).value
        hoop = self.query_one("#hoop", Select).value
        self.dismiss(SubmitRequest(paths, str(material), str(hoop), priority, recipe))

    def action_dismiss_none(self) -> None:
        self.dismiss(None)


class AskScreen(ModalScreen[str | None]):
    """Ask for one line of text (``None`` when cancelled)."""

    BINDINGS = [Binding("escape", "dismiss_none", "Cancel")]

    def __init__(self, question: str, value: str = "", placeholder: str = "") -> None:
        super().__init__()
        self.question, self.value, self.placeholder = question, value, placeholder

    def compose(self) -> ComposeResult:
        with Vertical(classes="dialog"):
            yield Label(self.question)
            yield Input(self.value, placeholder=self.placeholder, id="answer")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        self.dismiss(event.value.strip())

    def action_dismiss_none(self) -> None:
        self.dismiss(None)
