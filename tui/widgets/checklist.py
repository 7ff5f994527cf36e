"""The step's checklist: items the operator ticks, drawn as ``[x]`` / ``[ ]``."""

from __future__ import annotations

from collections.abc import Sequence

from rich.text import Text
from textual.binding import Binding
from textual.widgets import OptionList


class Checklist(OptionList):
    """An option list whose items toggle between ``[ ]`` and ``[x]`` with space or enter.

    The marks are text, so ticked and unticked items differ without colour.
    """

    BINDINGS = [Binding("space", "select", "Tick", show=True)]

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self.items: tuple[str, ...] = ()
        self.ticked: set[int] = set()

    def set_items(self, items: Sequence[str]) -> None:
        """Show ``items``, all unticked."""
        self.items = tuple(items)
        self.ticked = set()
        self.set_options([self._prompt(i) for i in range(len(self.items))])
        if self.items:
            self.highlighted = 0

    def _prompt(self, i: int) -> Text:
        return Text(("[x] " if i in self.ticked else "[ ] ") + self.items[i])

    def toggle(self, i: int) -> None:
        """Tick item ``i`` or untick it."""
        self.ticked ^= {i}
        self.replace_option_prompt_at_index(i, self._prompt(i))

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        self.toggle(event.option_index)
