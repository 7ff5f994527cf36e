"""Plain text that redraws only when it changes."""

from __future__ import annotations

from textual.widgets import Static


class Line(Static):
    """A :class:`Static` without markup (``[x]`` stays ``[x]``) whose :meth:`set` skips
    unchanged text, so a poll that finds nothing new costs no layout."""

    def __init__(self, text: str = "", *, id: str | None = None, classes: str | None = None) -> None:
        super().__init__(text, markup=False, id=id, classes=classes)
        self.text = text

    def set(self, text: str) -> None:
        """Show ``text`` (no-op when it is already shown)."""
        if text != self.text:
            self.text = text
            self.update(text)


def pack(tokens: list[str], width: int, sep: str = "  ") -> str:
    """Join ``tokens`` into lines of at most ``width`` characters, breaking only between tokens."""
    lines: list[str] = []
    cur = ""
    for tok in tokens:
        cand = tok if not cur else cur + sep + tok
        if cur and len(cand) > width:
            lines.append(cur)
            cur = tok
        else:
            cur = cand
    if cur:
        lines.append(cur)
    return "\n".join(lines)


class Tokens(Static):
    """Short items (``[x] compute``) wrapped between items only, never inside one."""

    def __init__(self, *, id: str | None = None, classes: str | None = None) -> None:
        super().__init__("", markup=False, id=id, classes=classes)
        self.tokens: tuple[str, ...] = ()

    def set(self, tokens: list[str]) -> None:
        if tuple(tokens) != self.tokens:
            self.tokens = tuple(tokens)
            self.refresh(layout=True)

    def render(self) -> str:
        return pack(list(self.tokens), max(1, self.content_size.width or 80))

    def get_content_height(self, container, viewport, width: int) -> int:
        return max(1, pack(list(self.tokens), max(1, width)).count("\n") + 1) if self.tokens else 1
