"""The devices screen: each machine's state, progress with ETA, controls, and log."""

from __future__ import annotations

import re
from collections.abc import Sequence

from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.message import Message
from textual.widgets import Button, ProgressBar, RichLog

from ..backend import DeviceInfo
from ..widgets.line import Line


def format_eta(seconds: float | None) -> str:
    """``1:05:09``, ``4:07`` or ``--`` when unknown."""
    if seconds is None or seconds < 0:
        return "--"
    s = int(round(seconds))
    h, rest = divmod(s, 3600)
    m, sec = divmod(rest, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m}:{sec:02d}"


def laser_text(dev: DeviceInfo) -> str:
    if dev.laser_off is None:
        return ""
    return "laser: OFF" if dev.laser_off else "laser: ON (may fire)"


def device_text(dev: DeviceInfo) -> str:
    """The panel's status lines (plain text: readable without colour)."""
    link = "connected" if dev.connected else "DISCONNECTED"
    lines = [f"{dev.name} ({dev.kind}): {link}", f"state: {dev.state}"]
    if dev.kind == "laser":
        pos = "--" if dev.position is None else " ".join(f"{v:.2f}" for v in dev.position)
        fill = "--" if dev.buffer_fill is None else f"{dev.buffer_fill * 100:.0f}%"
        lines.append(f"pos: {pos}  buffer: {fill}")
        lines.append(laser_text(dev))
    job = f"job {dev.job_id} {dev.step}" if dev.job_id is not None else "no job"
    pct = "--" if dev.progress is None else f"{dev.progress * 100:.0f}%"
    lines.append(f"{job}  {pct}  ETA {format_eta(dev.eta_s)}")
    return "\n".join(lines)


def css_id(name: str) -> str:
    """A widget id made from a device name."""
    return "dev-" + re.sub(r"[^A-Za-z0-9_-]", "_", name)


class DevicePanel(Vertical):
    """One machine: status lines, progress bar, message, buttons."""

    class Command(Message):
        """A button of the panel was pressed (``action``: pause, resume, abort, continue)."""

        def __init__(self, device: str, action: str) -> None:
            super().__init__()
            self.device, self.action = device, action

    def __init__(self, device: DeviceInfo) -> None:
        super().__init__(id=css_id(device.name), classes="device")
        self.device = device
        self._ready = False

    def compose(self) -> ComposeResult:
        yield Line(device_text(self.device), classes="device-status")
        yield ProgressBar(total=100, show_eta=False, classes="device-progress")
        yield Line("", classes="device-message banner")
        with Horizontal(classes="buttons"):
            yield Button("Pause", id="pause", compact=True)
            yield Button("Resume", id="resume", compact=True)
            yield Button("Abort", id="abort", variant="error", compact=True)
            yield Button("Continue", id="continue", variant="primary", compact=True)

    def on_mount(self) -> None:
        self._ready = True
        self.show(self.device)

    def show(self, dev: DeviceInfo) -> None:
        self.device = dev
        if not self._ready:
            return  # drawn by on_mount once the panel's widgets exist
        self.query_one(".device-status", Line).set(device_text(dev))
        bar = self.query_one(ProgressBar)
        bar.update(progress=0 if dev.progress is None else round(dev.progress * 100, 1))
        message = self.query_one(".device-message", Line)
        text = dev.message
        if dev.waiting_for and dev.waiting_for not in text:
            text = (text + "\n" if text else "") + f"Waiting for you: {dev.waiting_for}."
        message.set(text)
        message.display = bool(text)
        self.set_class(not dev.connected, "-disconnected")
        self.set_class(dev.busy, "-busy")
        self.query_one("#continue").display = dev.waiting_for is not None

    def on_button_pressed(self, event: Button.Pressed) -> None:
        event.stop()
        if event.button.id:
            self.post_message(self.Command(self.device.name, event.button.id))


class DevicesPane(Vertical):
    """Every machine side by side, the device log below."""

    BINDINGS = [
        Binding("p", "app.pause", "Pause"),
        Binding("u", "app.resume", "Resume"),
        Binding("a", "app.abort", "Abort"),
        Binding("k", "app.colour_continue", "Continue"),
    ]

    def compose(self) -> ComposeResult:
        yield Horizontal(id="device-panels")
        yield RichLog(id="device-log", max_lines=500, wrap=False)

    def on_mount(self) -> None:
        self._log_lines: tuple[str, ...] = ()

    def show(self, devices: Sequence[DeviceInfo]) -> None:
        box = self.query_one("#device-panels", Horizontal)
        for dev in devices:
            found = box.query(f"#{css_id(dev.name)}")
            if found:
                found.first(DevicePanel).show(dev)
            else:
                box.mount(DevicePanel(dev))
        lines = tuple(f"{d.name}: {line}" for d in devices for line in d.log[-12:])
        if lines != self._log_lines:
            self._log_lines = lines
            log = self.query_one("#device-log", RichLog)
            log.clear()
            for line in lines:
                log.write(line)

    def focused_device(self) -> str | None:
        """The device whose panel holds the focus, if any."""
        node = self.app.focused
        while node is not None and node is not self:
            if isinstance(node, DevicePanel):
                return node.device.name
            node = node.parent
        return None
