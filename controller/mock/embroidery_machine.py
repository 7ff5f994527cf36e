"""A mock embroidery machine: reads a design from its USB volume and "stitches" it.

It behaves like a Bernina-class machine from the operator's side: it sees
the files on the volume, loads one (reading its colour blocks with
pyembroidery, or taking a given stitch count), stitches at ``spm`` stitches
per minute (times ``time_scale``), stops at each colour change until the
operator continues, and stops at the end. Unlike a real machine it reports
its progress, so tests and the dashboard's demo mode can follow it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from ..embroidery.delivery import MACHINE_FORMATS
from ..embroidery.session import ColourBlock, blocks_from_counts, blocks_from_design
from ..errors import DeliveryError


class MockEmbroideryMachine:
    """A simulated embroidery machine on a folder standing for its USB volume.

    Parameters
    ----------
    volume : path
        The folder the machine reads.
    spm : float
        Stitches per minute.
    time_scale : float
        Stitching runs this many times faster than real time.
    on_event : callable, optional
        ``on_event(kind, block, stitches_done)`` with kind ``"progress"``,
        ``"colour_stop"``, ``"finished"`` or ``"stopped"``, from the machine's thread.
    """

    def __init__(
        self,
        volume: str | Path,
        *,
        spm: float = 400.0,
        time_scale: float = 1.0,
        on_event: Callable[[str, int, int], None] | None = None,
    ) -> None:
        self.volume = Path(volume)
        self.spm = spm
        self.time_scale = time_scale
        self.on_event = on_event
        self.state = "idle"
        self.design: str | None = None
        self.blocks: tuple[ColourBlock, ...] = ()
        self.block = 0
        self.stitches_done = 0
        self._continue = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def designs(self) -> list[str]:
        """Design files the machine's browser shows."""
        if not self.volume.is_dir():
            return []
        return sorted(p.name for p in self.volume.iterdir() if p.suffix.lower() in MACHINE_FORMATS - {".inf"})

    def load(self, name: str, stitch_count: int | None = None) -> tuple[ColourBlock, ...]:
        """Open a design from the volume (``stitch_count`` overrides reading the file)."""
        path = self.volume / name
        if not path.is_file():
            self.state = "error"
            raise DeliveryError(f"The machine cannot find {name} on its volume.", "Deliver the design again.")
        if stitch_count is not None:
            self.blocks = blocks_from_counts([stitch_count], spm=self.spm)
        else:
            self.blocks = blocks_from_design(path, spm=self.spm)
        self.design = name
        self.block = 0
        self.stitches_done = 0
        self.state = "loaded"
        return self.blocks

    def start(self) -> None:
        """Start stitching the loaded design."""
        if self.state != "loaded":
            raise DeliveryError(f"The machine cannot start: it is {self.state}.", "Load a design first.")
        self._stop.clear()
        self.state = "stitching"
        self._thread = threading.Thread(target=self._run, name="embroidery-mock", daemon=True)
        self._thread.start()

    def continue_(self) -> None:
        """The operator pressed start after the colour change."""
        self._continue.set()

    def stop(self) -> None:
        """Stop the machine (the operator's stop button)."""
        self._stop.set()
        self._continue.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)

    def _emit(self, kind: str) -> None:
        if self.on_event is not None:
            self.on_event(kind, self.block, self.stitches_done)

    def _run(self) -> None:
        per_stitch = 60.0 / self.spm / self.time_scale
        for index, block in enumerate(self.blocks):
            self.block = index
            self.stitches_done = 0
            start = time.monotonic()
            last_report = 0.0
            while self.stitches_done < block.stitches:
                if self._stop.is_set():
                    self.state = "stopped"
                    self._emit("stopped")
                    return
                now = time.monotonic()
                self.stitches_done = min(block.stitches, int((now - start) / per_stitch))
                if now - last_report > 0.02:
                    last_report = now
                    self._emit("progress")
                time.sleep(min(0.005, per_stitch))
            self._emit("progress")
            if index < len(self.blocks) - 1:
                self.state = "colour_stop"
                self._continue.clear()
                self._emit("colour_stop")
                self._continue.wait()
                if self._stop.is_set():
                    self.state = "stopped"
                    self._emit("stopped")
                    return
                self.state = "stitching"
        self.state = "finished"
        self._emit("finished")
