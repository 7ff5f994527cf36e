"""Machines as the step machine sees them: small adapters over ``controller/``.

Every adapter has ``name``, ``kind`` (``laser`` or ``embroidery``), ``model``
and ``run(step, files, settings, progress, cancel) -> message`` (see
:class:`jobs.machine.MachineAdapter`). They are the only place in ``jobs``
that knows the device services' details.

- :class:`LaserAdapter` runs a G-code file on a ``controller.laser.LaserService``.
- :func:`mock_laser` builds one on controller's GRBL simulator (in-process pipe).
- :class:`EmbroideryAdapter` delivers a design through controller's
  ``EmbroideryService`` and answers its session; :func:`mock_embroidery` puts
  it on controller's mock machine.
- :func:`placeholder_program` / :func:`placeholder_design` write clearly named
  stand-in machine files for simulations whose pipeline run stopped before the
  ``export`` stage (so no laser or embroidery file exists yet).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from embroform.errors import Cancelled
from embroform.fabrication import COLOUR_STOP_INSTRUCTION
from embroform.progress import CancelToken, Progress

from .errors import JobError
from .states import StepName

GCODE_SUFFIXES = (".gcode", ".nc", ".ngc", ".gc")
DESIGN_SUFFIXES = (".exp", ".dst", ".pes", ".jef", ".vp3")


def _pick(files: list[Path], suffixes: tuple[str, ...], step: StepName, what: str) -> Path:
    found = [f for f in files if f.suffix.lower() in suffixes and f.is_file()]
    if not found:
        raise JobError(f"No {what} to send for step '{step}' (given: {', '.join(f.name for f in files) or 'nothing'}).",
                       "Run the pipeline through its export stage first.")
    return found[0]


STAND_IN_GCODE = """\
; stand-in job for the mock laser: a 40 mm square at low power
G21 G90
M4 S0
G0 X0 Y0
G1 X40 Y0 S50 F1200
G1 X40 Y40
G1 X0 Y40
G1 X0 Y0
M5 S0
"""
"""What a mock laser streams for a step whose pipeline wrote no G-code (it says so in its name)."""


class LaserAdapter:
    """A GRBL laser reached through controller's :class:`~controller.laser.LaserService`:
    the one laser adapter of the step machine, the simulator and the dashboard.

    Parameters
    ----------
    service : controller.laser.LaserService
    name : str
        Device name in the ``devices`` table.
    model : str
    poll_s : float
        How often the job's progress is read while it runs.
    check : bool
        Run the file through GRBL's check mode (``$C``) before the real pass, so a
        line GRBL rejects stops the job before anything moves.
    stand_in_gcode : str, optional
        Mocks only: streamed when the step has no G-code file (a pipeline run
        stopped before its export stage) instead of refusing the step.
    """

    kind = "laser"

    def __init__(self, service: Any, *, name: str = "laser", model: str = "GRBL 1.1", poll_s: float = 0.05,
                 check: bool = True, stand_in_gcode: str | None = None) -> None:
        self.service, self.name, self.model, self.poll_s, self.check = service, name, model, poll_s, check
        self.stand_in_gcode = stand_in_gcode

    def uses_stand_in(self, files: list[Path]) -> bool:
        """Whether a step with ``files`` streams the mock's stand-in job (it has no G-code file)."""
        return self.stand_in_gcode is not None and not any(
            f.suffix.lower() in GCODE_SUFFIXES and f.is_file() for f in files)

    def _program(self, step: StepName, files: list[Path]) -> Any:
        if not self.uses_stand_in(files):
            return _pick(files, GCODE_SUFFIXES, step, "G-code file")
        from controller.laser import prepare_text

        return prepare_text(self.stand_in_gcode, name="PLACEHOLDER stand-in job")

    def run(self, step: StepName, files: list[Path], settings: dict[str, Any], progress: Progress,
            cancel: CancelToken) -> str:
        program = self._program(step, files)
        self.service.start(program, check=self.check, cancel=ThreadToken(cancel))
        try:
            while not self.service.wait(self.poll_s).job.final:
                status = self.service.status
                progress(str(step), float(status.fraction or 0.0), str(status.machine))
        finally:
            self.service.wait(timeout=10.0)
        result = self.service.result
        if result is None:
            raise JobError(f"The laser ended step '{step}' without a result.", "Check the laser and its log.")
        outcome = str(result.outcome)  # controller's Outcome is a StrEnum: done/failed/aborted/interrupted
        if outcome == "done":
            return f"{program.name}: {result.lines_acked} lines in {result.elapsed_s:.1f} s on {self.name}"
        if outcome == "aborted":
            raise Cancelled(f"The laser job {program.name} was aborted after {result.lines_acked} of "
                            f"{result.lines_total} lines; the laser is off.", "Confirm or redo the step.")
        if result.error is not None:
            raise result.error
        raise JobError(f"The laser job {program.name} ended '{outcome}' after {result.lines_acked} of "
                       f"{result.lines_total} lines.", "Check the machine before confirming or redoing the step.")

    def close(self) -> None:
        self.service.close()


class ThreadToken(CancelToken):
    """A cancel token for a device's own threads that follows the step machine's token.

    The step machine's token may be one that asks the job database, whose
    connection belongs to the thread running the step; it is asked only from
    that thread, and its answer is kept here for every other thread.
    """

    def __init__(self, inner: CancelToken) -> None:
        super().__init__()
        self.inner = inner
        self.owner = threading.get_ident()

    @property
    def cancelled(self) -> bool:
        if threading.get_ident() == self.owner and not self._event.is_set() and self.inner.cancelled:
            self.cancel(self.inner.reason or "the job was cancelled")
        return self._event.is_set()


def mock_laser(*, time_scale: float = 50.0, faults: Any = None, name: str = "mock-laser") -> LaserAdapter:
    """A :class:`LaserAdapter` on controller's GRBL simulator over an in-process pipe."""
    from controller.laser import LaserService
    from controller.mock import GrblFaults, GrblSimulator

    sim = GrblSimulator(time_scale=time_scale, faults=faults or GrblFaults())
    adapter = LaserAdapter(LaserService(sim.attach_pipe()), name=name, model="GRBL 1.1 simulator")
    adapter.simulator = sim  # type: ignore[attr-defined]  # kept alive and inspectable
    return adapter


def placeholder_program(folder: Path, step: StepName, setting: dict[str, Any], size_mm: float = 40.0) -> Path:
    """Write a stand-in laser program (a square for cutting, a cross for engraving).

    Used only by the simulator when the pipeline produced no laser file; the
    file name says so. Power and feed come from the material's setting.
    """
    folder.mkdir(parents=True, exist_ok=True)
    s = int(round(10.0 * float(setting.get("power_pct", 1.0))))  # $30 = 1000 → S1000 is 100 %
    f = float(setting.get("speed_mm_min", 1000.0))
    h = size_mm / 2.0
    if step == StepName.ENGRAVE:
        path = [(-h, 0.0), (h, 0.0), None, (0.0, -h), (0.0, h)]
    else:
        path = [(-h, -h), (h, -h), (h, h), (-h, h), (-h, -h)]
    lines = ["; PLACEHOLDER written by the embroform simulator: the pipeline produced no laser file",
             "G21", "G90", "M5"]
    pen = False
    for point in path:
        if point is None:
            lines.append("M5")
            pen = False
            continue
        if not pen:
            lines.append(f"G0 X{point[0]:.2f} Y{point[1]:.2f}")
            lines.append(f"M4 S{s}")
            pen = True
        else:
            lines.append(f"G1 X{point[0]:.2f} Y{point[1]:.2f} F{f:g}")
    lines += ["M5", "G0 X0 Y0", ""]
    out = folder / f"PLACEHOLDER-{step.value}.gcode"
    out.write_text("\n".join(lines))
    return out


def placeholder_design(folder: Path, size_mm: float = 30.0) -> Path:
    """Write a stand-in embroidery design (two colour blocks: lacing, then tunnels) as EXP."""
    import pyembroidery

    folder.mkdir(parents=True, exist_ok=True)
    pattern = pyembroidery.EmbPattern()
    units = 10.0 * size_mm  # pyembroidery works in 0.1 mm
    for x in range(0, int(units) + 1, 40):
        pattern.add_stitch_absolute(pyembroidery.STITCH, x, 0)
    pattern.add_command(pyembroidery.COLOR_CHANGE)
    for y in range(0, int(units) + 1, 20):
        pattern.add_stitch_absolute(pyembroidery.STITCH, units, y)
    pattern.add_command(pyembroidery.END)
    out = folder / "PLACEHOLDER-design.exp"
    pyembroidery.write_exp(pattern, str(out))
    return out


class EmbroideryAdapter:
    """An embroidery machine reached through controller's
    :class:`~controller.embroidery.EmbroideryService` (verified delivery, then the session).

    The session waits for the operator at each stage (hoop and calibration,
    start, every colour stop, completion). ``operator(stage, waiting_for)`` is
    called at each wait and must return when the operator has done it; the
    adapter then confirms that stage to the service. The simulator passes one
    that answers at once and records a note.

    Parameters
    ----------
    service : controller.embroidery.EmbroideryService
    operator : callable
        ``operator(stage, text)``; raise :class:`~embroform.errors.Cancelled` to abort.
    name, model : str
    poll_s : float
    fat83 : bool
        Deliver under an 8.3 short name (machines that read only those).
    """

    kind = "embroidery"

    def __init__(self, service: Any, operator: Any, *, name: str = "embroidery", model: str = "",
                 poll_s: float = 0.02, fat83: bool = False) -> None:
        self.service, self.operator, self.name, self.model = service, operator, name, model
        self.poll_s, self.fat83 = poll_s, fat83

    def run(self, step: StepName, files: list[Path], settings: dict[str, Any], progress: Progress,
            cancel: CancelToken) -> str:
        design = _pick(files, DESIGN_SUFFIXES, step, "embroidery design")
        svc = self.service
        svc.deliver(design, fat83=self.fat83, overwrite=True, cancel=cancel)
        svc.wait()
        actions = {"delivered": svc.confirm_hoop, "ready": svc.start,
                   "colour_stop": svc.confirm_colour_change, "finished": svc.confirm_complete}
        stops = 0
        answered: set[tuple[str, int]] = set()
        try:
            while True:
                cancel.check()
                st = svc.status
                if st.stage == "done":
                    break
                if st.stage in ("failed", "aborted"):
                    raise JobError(f"The embroidery machine stopped ({st.stage}): {st.last_error or 'no reason given'}.",
                                   "Check the machine and the work before confirming or redoing the step.")
                key = (st.stage, st.block)
                if st.stage in actions and key not in answered:
                    self.operator(st.stage, st.waiting_for or st.stage)
                    answered.add(key)
                    stops += st.stage == "colour_stop"
                    actions[st.stage]()
                elif st.stage == "stitching" and svc.machine is None and key not in answered:
                    # a machine that reports nothing: the operator says when it stopped
                    answered.add(key)
                    stops += self._machine_stopped(svc, st)
                progress(str(step), float(st.fraction or 0.0), st.waiting_for or st.stage)
                time.sleep(self.poll_s)
        except Cancelled:
            svc.abort("aborted: the step was cancelled")
            raise
        st = svc.status
        receipt = svc.receipt
        where = f" as {receipt.name}" if receipt is not None else ""
        if receipt is not None and receipt.companions:
            where += f" with {', '.join(receipt.companions)}"
        return (f"{design.name} delivered{where}; {st.stitches_total} stitches in {st.blocks} colour block(s), "
                f"{stops} colour stop(s)")


    def _machine_stopped(self, svc: Any, st: Any) -> int:
        """Ask the operator to say when a silent machine stops; returns 1 at a colour stop."""
        if st.block < st.blocks - 1:
            self.operator("stitching", f"The machine stitches colour {st.block + 1} of {st.blocks}. When it "
                          f"stops for the colour change: {COLOUR_STOP_INSTRUCTION}")
            svc.confirm_colour_change()
            return 1
        self.operator("stitching", f"The machine stitches colour {st.block + 1} of {st.blocks}, the last. When it "
                      "has finished, take the hoop off.")
        svc.confirm_complete()
        return 0


def mock_embroidery(volume: Path, operator: Any, *, time_scale: float = 200.0,
                    name: str = "mock-embroidery") -> EmbroideryAdapter:
    """An :class:`EmbroideryAdapter` on controller's mock machine reading the folder ``volume``."""
    from controller.embroidery import EmbroideryService
    from controller.mock import MockEmbroideryMachine

    Path(volume).mkdir(parents=True, exist_ok=True)
    machine = MockEmbroideryMachine(volume, time_scale=time_scale)
    adapter = EmbroideryAdapter(EmbroideryService(volume, machine=machine), operator, name=name,
                                model="mock embroidery machine (controller)")
    adapter.machine = machine  # type: ignore[attr-defined]
    return adapter
