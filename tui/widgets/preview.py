"""A widget that draws a job's stage picture with braille characters."""

from __future__ import annotations

from rich.style import Style
from rich.text import Text
from textual.widget import Widget

from ..braille import rasterise
from ..preview_data import LAYER_NAMES, Preview

# Distinct without colour too: dim patches, plain contour, bold merge points, bold route.
LAYER_STYLES = (
    Style(dim=True),
    Style(color="cyan"),
    Style(color="red", bold=True),
    Style(color="magenta", bold=True),
)


class PatternPreview(Widget):
    """Draws a :class:`~tui.preview_data.Preview` to fit the widget, with a legend line."""

    DEFAULT_CSS = """
    PatternPreview { height: 1fr; min-height: 5; }
    """

    def __init__(self, *, id: str | None = None, classes: str | None = None) -> None:
        super().__init__(id=id, classes=classes)
        self.preview = Preview((), "", "Select a job to see its pictures.")

    def show(self, preview: Preview) -> None:
        """Draw ``preview`` (redrawn only when it is a new one)."""
        if preview is not self.preview:
            self.preview = preview
            self.refresh()

    def render(self) -> Text:
        size = self.content_size
        cols, rows = max(1, size.width), max(1, size.height - 2)
        text = Text(no_wrap=True, overflow="crop")
        if not self.preview.shapes:
            text.append(self.preview.note)
            return text
        image = rasterise(self.preview.shapes, cols, rows)
        for r, line in enumerate(image.lines):
            for c, ch in enumerate(line):
                layer = int(image.layers[r, c])
                text.append(ch, LAYER_STYLES[layer % len(LAYER_STYLES)] if layer >= 0 else None)
            text.append("\n")
        used = sorted({s.layer for s in self.preview.shapes})
        text.append(self.preview.note + "\n", Style(italic=True))
        for n, i in enumerate(used):
            if i < len(LAYER_NAMES):
                text.append(("" if n == 0 else ", ") + LAYER_NAMES[i], LAYER_STYLES[i % len(LAYER_STYLES)])
        return text
