"""The operator's session at an embroidery machine.

A Bernina-class machine takes the design on a USB stick and reports nothing
back, so the session is what the operator confirms, step by step:

``new`` → ``delivered`` → ``ready`` (hoop and calibration confirmed) →
``stitching`` (block 0) → ``colour_stop`` (thread and bobbin change) →
``stitching`` (block 1) … → ``finished`` (machine stopped at the end) →
``done`` (completion confirmed). ``aborted`` can be reached from any stage
that is not final.

Each colour block carries its estimated stitching time (from the stitch
plan), so the session gives progress and an ETA while stitching; a machine
that does report (the mock) can feed real stitch counts instead.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

from ..errors import DeliveryError, SessionError
from ..status import EmbroideryStatus


class Stage(StrEnum):
    NEW = "new"
    DELIVERED = "delivered"
    READY = "ready"
    STITCHING = "stitching"
    COLOUR_STOP = "colour_stop"
    FINISHED = "finished"
    DONE = "done"
    ABORTED = "aborted"


@dataclass(frozen=True)
class ColourBlock:
    """One colour block of a design."""

    name: str
    """Thread, in words (``"lacing"``, ``"tunnels"``)."""
    stitches: int
    """Penetrations in the block."""
    seconds: float
    """Estimated stitching time of the block."""
    instruction: str = ""
    """What the operator does before this block starts (thread and bobbin change)."""


def blocks_from_counts(
    counts: Sequence[int], *, spm: float = 400.0, names: Sequence[str] | None = None,
    instructions: Sequence[str] | None = None,
) -> tuple[ColourBlock, ...]:
    """Colour blocks from stitch counts at ``spm`` stitches per minute."""
    names = names or [f"colour {i + 1}" for i in range(len(counts))]
    instructions = instructions or [""] * len(counts)
    return tuple(
        ColourBlock(n, int(c), c * 60.0 / spm, ins)
        for n, c, ins in zip(names, counts, instructions, strict=True)
    )


def blocks_from_design(path: str | Path, *, spm: float = 400.0, jump_s: float = 0.15,
                       trim_s: float = 3.0) -> tuple[ColourBlock, ...]:
    """Read a machine file (EXP, DST, PES, JEF... via pyembroidery) into colour blocks.

    The time of a block is its stitches at ``spm`` plus ``jump_s`` per jump
    and ``trim_s`` per trim; colour-change time is the operator's and is not
    counted.
    """
    import pyembroidery

    try:
        pattern = pyembroidery.read(str(path))
    except Exception as exc:  # noqa: BLE001 - pyembroidery raises anything on a bad file
        raise DeliveryError(f"Cannot read the design {path}: {exc}.", "Check that it is a machine file.") from exc
    if pattern is None:
        raise DeliveryError(f"Cannot read the design {path}: unknown format.", "Use EXP, DST, PES or JEF.")
    blocks: list[list[int]] = [[0, 0, 0]]
    for _, _, command in pattern.stitches:
        command &= pyembroidery.COMMAND_MASK
        if command == pyembroidery.STITCH:
            blocks[-1][0] += 1
        elif command == pyembroidery.JUMP:
            blocks[-1][1] += 1
        elif command == pyembroidery.TRIM:
            blocks[-1][2] += 1
        elif command in (pyembroidery.COLOR_CHANGE, pyembroidery.STOP):
            blocks.append([0, 0, 0])
    while len(blocks) > 1 and blocks[-1][0] == 0:
        blocks.pop()
    return tuple(
        ColourBlock(f"colour {i + 1}", s, s * 60.0 / spm + j * jump_s + t * trim_s,
                    "" if i == 0 else "Change the thread (and bobbin) for the next colour, then continue.")
        for i, (s, j, t) in enumerate(blocks)
    )


class MachineSession:
    """One design on one embroidery machine, as the operator works through it.

    Parameters
    ----------
    blocks : sequence of ColourBlock
        The design's colour blocks with their estimated times.
    design : str, optional
        File name on the machine's volume.
    clock : callable
        Monotonic clock, seconds.
    on_change : callable, optional
        Called with the new :class:`EmbroideryStatus` after every change.

    All methods are thread-safe; a confirmation out of order raises
    :class:`SessionError` naming what the session is waiting for.
    """

    def __init__(
        self,
        blocks: Sequence[ColourBlock],
        design: str | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
        on_change: Callable[[EmbroideryStatus], None] | None = None,
    ) -> None:
        if not blocks:
            raise SessionError("A session needs at least one colour block.", "Give the design's blocks.")
        self.blocks = tuple(blocks)
        self.design = design
        self.clock = clock
        self.on_change = on_change
        self._lock = threading.RLock()
        self.stage = Stage.DELIVERED if design else Stage.NEW
        self.block = 0
        self._block_started: float | None = None
        self._block_done_stitches: int | None = None
        self.error: str | None = None
        self.events: list[tuple[float, Stage, str]] = [(clock(), self.stage, "session opened")]

    @property
    def estimate_s(self) -> float:
        """Estimated stitching time of the whole design."""
        return sum(b.seconds for b in self.blocks)

    # ------------------------------------------------------------- changes
    def _go(self, allowed: tuple[Stage, ...], to: Stage, note: str) -> None:
        with self._lock:
            if self.stage not in allowed:
                raise SessionError(
                    f"Cannot {note} now: the session is at '{self.stage}'.",
                    f"Next step: {self.waiting_for() or 'none (the session is over)'}.",
                )
            self.stage = to
            self.events.append((self.clock(), to, note))
            status = self.status()
        if self.on_change is not None:
            self.on_change(status)

    def delivered(self, design: str) -> None:
        """The design is on the machine's volume (after a verified delivery)."""
        with self._lock:
            self.design = design
        self._go((Stage.NEW, Stage.DELIVERED), Stage.DELIVERED, f"deliver {design}")

    def confirm_hoop(self) -> None:
        """The operator hooped the sheet and confirmed the calibration marks line up."""
        self._go((Stage.DELIVERED,), Stage.READY, "confirm the hoop and calibration")

    def start(self) -> None:
        """The operator started the machine on the first block."""
        with self._lock:
            self._go((Stage.READY,), Stage.STITCHING, "start stitching")
            self.block = 0
            self._block_started = self.clock()
            self._block_done_stitches = None

    def reached_colour_stop(self) -> None:
        """The machine stopped at the colour change after the current block."""
        with self._lock:
            if self.block >= len(self.blocks) - 1:
                raise SessionError("The last block has no colour stop after it.", "Confirm completion instead.")
            self._go((Stage.STITCHING,), Stage.COLOUR_STOP, f"stop after block {self.block + 1}")

    def confirm_colour_change(self) -> None:
        """The operator changed thread and bobbin and restarted the machine.

        Accepted at the colour stop, or while stitching a block that has a
        colour stop after it (a machine that reports nothing).
        """
        with self._lock:
            if self.stage is Stage.STITCHING and self.block < len(self.blocks) - 1:
                self.reached_colour_stop()
            self._go((Stage.COLOUR_STOP,), Stage.STITCHING, f"change colour for block {self.block + 2}")
            self.block += 1
            self._block_started = self.clock()
            self._block_done_stitches = None

    def reached_end(self) -> None:
        """The machine finished the last block."""
        with self._lock:
            if self.block < len(self.blocks) - 1:
                raise SessionError(
                    f"Block {self.block + 1} of {len(self.blocks)} is not the last.",
                    "Confirm the colour change first.",
                )
            self._go((Stage.STITCHING,), Stage.FINISHED, "finish the last block")

    def confirm_complete(self) -> None:
        """The operator confirmed the embroidery is complete (and took the hoop off)."""
        with self._lock:
            if self.stage is Stage.STITCHING:
                self.reached_end()
            self._go((Stage.FINISHED,), Stage.DONE, "confirm completion")

    def abort(self, reason: str = "aborted by the operator") -> None:
        with self._lock:
            if self.stage in (Stage.DONE, Stage.ABORTED):
                return
            self.error = reason
            self._go(tuple(Stage), Stage.ABORTED, reason)

    def machine_progress(self, block: int, stitches_done: int) -> None:
        """Real progress from a machine that reports it (stitches done in ``block``)."""
        with self._lock:
            if self.stage is Stage.STITCHING and block == self.block:
                self._block_done_stitches = stitches_done
            status = self.status()
        if self.on_change is not None:
            self.on_change(status)

    # -------------------------------------------------------------- status
    def waiting_for(self) -> str | None:
        """What the operator must do next, in words (``None`` while the machine works)."""
        with self._lock:
            stage = self.stage
            if stage is Stage.NEW:
                return "deliver the design to the machine"
            if stage is Stage.DELIVERED:
                return "hoop the sheet, check the calibration marks, and confirm"
            if stage is Stage.READY:
                return "start the machine and confirm"
            if stage is Stage.COLOUR_STOP:
                nxt = self.blocks[self.block + 1]
                return nxt.instruction or f"change the thread for '{nxt.name}' and the bobbin, then confirm"
            if stage is Stage.FINISHED:
                return "take the hoop off, check the embroidery, and confirm completion"
            return None

    def _block_fraction(self) -> float:
        block = self.blocks[self.block]
        if self._block_done_stitches is not None and block.stitches:
            return min(1.0, self._block_done_stitches / block.stitches)
        if self.stage is Stage.STITCHING and self._block_started is not None and block.seconds > 0:
            return min(0.99, (self.clock() - self._block_started) / block.seconds)
        if self.stage in (Stage.COLOUR_STOP, Stage.FINISHED, Stage.DONE):
            return 1.0
        return 0.0

    def status(self) -> EmbroideryStatus:
        """A snapshot: stage, block, stitches, fraction and ETA."""
        with self._lock:
            total_s = self.estimate_s
            total_stitches = sum(b.stitches for b in self.blocks)
            if self.stage in (Stage.NEW, Stage.DELIVERED, Stage.READY):
                done_s, done_stitches = 0.0, 0
            elif self.stage in (Stage.FINISHED, Stage.DONE):
                done_s, done_stitches = total_s, total_stitches
            else:
                f = self._block_fraction()
                before = self.blocks[: self.block]
                done_s = sum(b.seconds for b in before) + f * self.blocks[self.block].seconds
                done_stitches = sum(b.stitches for b in before) + round(f * self.blocks[self.block].stitches)
            fraction = done_s / total_s if total_s > 0 else (1.0 if self.stage is Stage.DONE else 0.0)
            eta = None if self.stage is Stage.ABORTED else max(0.0, total_s - done_s)
            return EmbroideryStatus(
                stage=self.stage.value, design=self.design, block=self.block, blocks=len(self.blocks),
                stitches_done=done_stitches, stitches_total=total_stitches, fraction=fraction,
                eta_s=eta, waiting_for=self.waiting_for(), last_error=self.error,
            )
