"""The embroidery device service: delivery in the background, then the operator's session.

:class:`EmbroideryService` is the embroidery counterpart of
:class:`controller.laser.LaserService`: one object per machine, a small
immutable status (:class:`~controller.status.EmbroideryStatus`), progress
through a callback, and thread-safe operator actions. With a machine that
reports (the mock) it follows the machine; with a real Bernina-class machine
it follows the operator's confirmations and the time estimate.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from embroform.errors import EmbroFormError
from embroform.progress import NEVER, CancelToken

from ..errors import DeviceError, SessionError
from ..status import EmbroideryStatus
from ..transports import FolderTransport
from .delivery import DeliveryReceipt, deliver
from .session import ColourBlock, MachineSession, Stage, blocks_from_design


class EmbroideryService:
    """An embroidery machine reached through its USB volume.

    Parameters
    ----------
    volume : FolderTransport or path
        The machine's volume (a stick or the machine's own storage).
    machine : MockEmbroideryMachine, optional
        A machine that reports progress (the mock); ``None`` for a real one.
    on_status : callable, optional
        Called with each new :class:`EmbroideryStatus` (from whichever thread
        made the change: the delivery thread, the machine, or the caller).
    spm : float
        Machine speed for the time estimate when blocks are read from the file.
    """

    def __init__(
        self,
        volume: FolderTransport | str | Path,
        *,
        machine=None,
        on_status: Callable[[EmbroideryStatus], None] | None = None,
        spm: float = 400.0,
    ) -> None:
        self.volume = volume if isinstance(volume, FolderTransport) else FolderTransport(volume)
        self.machine = machine
        self.on_status = on_status
        self.spm = spm
        self._lock = threading.Lock()
        self._status = EmbroideryStatus()
        self._session: MachineSession | None = None
        self._receipt: DeliveryReceipt | None = None
        self._thread: threading.Thread | None = None
        self._machine_error: str | None = None
        if machine is not None:
            machine.on_event = self._machine_event

    # ---------------------------------------------------------------- status
    @property
    def status(self) -> EmbroideryStatus:
        with self._lock:
            session = self._session
            status = self._status
            problem = self._machine_error
        if session is None:
            return status
        status = session.status()
        return status._replace(last_error=problem) if problem and not status.last_error else status

    @property
    def receipt(self) -> DeliveryReceipt | None:
        return self._receipt

    @property
    def session(self) -> MachineSession | None:
        return self._session

    def _publish(self, status: EmbroideryStatus) -> None:
        with self._lock:
            self._status = status
        if self.on_status is not None:
            self.on_status(status)

    # -------------------------------------------------------------- delivery
    def deliver(
        self,
        design: str | Path,
        *,
        name: str | None = None,
        fat83: bool = False,
        overwrite: bool = False,
        eject: bool = False,
        blocks: Sequence[ColourBlock] | None = None,
        cancel: CancelToken = NEVER,
    ) -> None:
        """Deliver ``design`` in the background; the session opens when it is verified.

        ``blocks`` carries the stitch plan's colour blocks and estimated
        times; without it they are read from the design file.
        """
        if self._thread is not None and self._thread.is_alive():
            raise DeviceError("A delivery is already running.", "Wait for it.")
        self._publish(EmbroideryStatus(stage="delivering", design=name or Path(design).name))

        def run() -> None:
            try:
                plan = tuple(blocks) if blocks is not None else blocks_from_design(design, spm=self.spm)
                receipt = deliver(design, self.volume, name=name, fat83=fat83, overwrite=overwrite,
                                  eject=eject, cancel=cancel)
            except EmbroFormError as exc:
                self._publish(EmbroideryStatus(stage="failed", design=name, last_error=str(exc)))
                return
            except Exception as exc:  # noqa: BLE001 - a background thread must report, not vanish
                self._publish(EmbroideryStatus(stage="failed", design=name,
                                               last_error=f"internal error: {type(exc).__name__}: {exc}"))
                return
            self._receipt = receipt
            session = MachineSession(plan, on_change=self._publish)
            with self._lock:
                self._session = session
                self._status = EmbroideryStatus()
            session.delivered(receipt.name)

        self._thread = threading.Thread(target=run, name="embroidery-delivery", daemon=True)
        self._thread.start()

    def wait(self, timeout: float | None = None) -> EmbroideryStatus:
        """Wait for the delivery thread; returns the status."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self.status

    # ------------------------------------------------------ operator actions
    def _need_session(self) -> MachineSession:
        if self._session is None:
            raise SessionError("No design has been delivered to this machine yet.", "Deliver one first.")
        return self._session

    def confirm_hoop(self) -> None:
        """Hoop and calibration confirmed."""
        self._need_session().confirm_hoop()

    def start(self) -> None:
        """The machine was started (a mock machine is started here)."""
        session = self._need_session()
        if self.machine is not None:
            self.machine.load(session.design)
        session.start()
        if self.machine is not None:
            self.machine.start()

    def confirm_colour_change(self) -> None:
        """Thread and bobbin changed; the machine continues."""
        self._need_session().confirm_colour_change()
        if self.machine is not None:
            self.machine.continue_()

    def confirm_complete(self) -> None:
        self._need_session().confirm_complete()

    def abort(self, reason: str = "aborted by the operator") -> None:
        if self.machine is not None:
            self.machine.stop()
        if self._session is not None:
            self._session.abort(reason)

    def _machine_event(self, kind: str, block: int, stitches: int) -> None:
        session = self._session
        if session is None:
            return
        try:
            if kind == "progress":
                session.machine_progress(block, stitches)
            elif kind == "colour_stop":
                session.reached_colour_stop()
            elif kind == "finished" and session.stage is Stage.STITCHING:
                session.reached_end()
        except SessionError as exc:
            with self._lock:
                self._machine_error = str(exc)
            self._publish(self.status)
