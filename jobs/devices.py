"""Machines as the step machine sees them: small adapters over ``controller/``.

Every adapter has ``name``, ``kind`` (``laser`` or ``embroidery``), ``model``
and ``run(step, files, settings, progress, cancel) -> message`` (see
:class:`jobs.machine.MachineAdapter`). They are the only place in ``jobs``
that knows the device services' details.

- :class:`LaserAdapter` runs a G-code file on a ``controller.laser.LaserService``.
- :func:`mock_laser` builds one on controller's GRBL simulator (in-process pipe).
- :func:`placeholder_program` / :func:`placeholder_design` write clearly named
  stand-in machine files for simulations whose pipeline run stopped before the
  ``export`` stage (so no laser or embroidery file exists yet).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from embroform.errors import Cancelled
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


class LaserAdapter:
    """A GRBL laser reached through controller's :class:`~controller.laser.LaserService`.

    Parameters
    ----------
    service : controller.laser.LaserService
    name : str
        Device name in the ``devices`` table.
    model : str
    poll_s : float
        How often the job's progress is read while it runs.
    """

    kind = "laser"

    def __init__(self, service: Any, *, name: str = "laser", model: str = "GRBL 1.1", poll_s: float = 0.05) -> None:
        self.service, self.name, self.model, self.poll_s = service, name, model, poll_s

    def run(self, step: StepName, files: list[Path], settings: dict[str, Any], progress: Progress,
            cancel: CancelToken) -> str:
        from controller.grbl.driver import Outcome

        program = _pick(files, GCODE_SUFFIXES, step, "G-code file")
        self.service.start(program, check=False, cancel=cancel)
        while self.service.running:
            status = self.service.status
            progress(str(step), float(status.fraction or 0.0), str(status.job))
            time.sleep(self.poll_s)
        self.service.wait()
        result = self.service.result
        if result is None:
            raise JobError(f"The laser ended step '{step}' without a result.", "Check the laser and its log.")
        if result.outcome is Outcome.DONE:
            return f"{program.name}: {result.lines_acked} lines in {result.elapsed_s:.1f} s"
        if result.outcome is Outcome.ABORTED:
            raise Cancelled(f"The laser job {program.name} was aborted after {result.lines_acked} of "
                            f"{result.lines_total} lines.")
        if result.error is not None:
            raise result.error
        raise JobError(f"The laser job {program.name} ended '{result.outcome}' after {result.lines_acked} of "
                       f"{result.lines_total} lines.", "Check the machine before confirming or redoing the step.")

    def close(self) -> None:
        self.service.close()


def mock_laser(*, time_scale: float = 50.0, faults: Any = None, name: str = "mock-laser") -> LaserAdapter:
    """A :class:`LaserAdapter` on controller's GRBL simulator over an in-process pipe."""
    from controller.laser import LaserService
    from controller.mock.faults import NO_FAULTS
    from controller.mock.grbl_sim import GrblSimulator

    sim = GrblSimulator(time_scale=time_scale, faults=faults or NO_FAULTS)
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


class StandInEmbroidery:
    """STAND-IN for controller's mock embroidery machine (used while it is not available).

    Delivers the design to a folder (write to a temporary name, read back and
    compare, rename), then "stitches" it at ``stitches_per_s``, stopping at each
    colour change for the operator (``on_colour_stop`` answers for the
    simulator). Reads the design with pyembroidery.
    """

    kind = "embroidery"

    def __init__(self, volume: Path, *, name: str = "stand-in-embroidery", stitches_per_s: float = 2000.0,
                 on_colour_stop: Any = None) -> None:
        self.volume, self.name, self.model = Path(volume), name, "stand-in (jobs.devices)"
        self.stitches_per_s = stitches_per_s
        self.on_colour_stop = on_colour_stop or (lambda block: None)

    def run(self, step: StepName, files: list[Path], settings: dict[str, Any], progress: Progress,
            cancel: CancelToken) -> str:
        import pyembroidery

        design = _pick(files, DESIGN_SUFFIXES, step, "embroidery design")
        self.volume.mkdir(parents=True, exist_ok=True)
        data = design.read_bytes()
        tmp = self.volume / f".{design.name}.part"
        tmp.write_bytes(data)
        if tmp.read_bytes() != data:
            raise JobError(f"The design {design.name} read back differently from the machine's volume.",
                           "Check the USB stick or the machine's memory.")
        tmp.replace(self.volume / design.name)
        pattern = pyembroidery.read(str(design))
        stitches = [s for s in pattern.stitches]
        blocks = 1 + sum(1 for s in stitches if (s[2] & pyembroidery.COMMAND_MASK) == pyembroidery.COLOR_CHANGE)
        block = 0
        for i, s in enumerate(stitches):
            cancel.check()
            if (s[2] & pyembroidery.COMMAND_MASK) == pyembroidery.COLOR_CHANGE:
                block += 1
                self.on_colour_stop(block)  # the operator changes thread and bobbin, then continues
            if i % 50 == 0:
                progress(str(step), i / max(1, len(stitches)), f"block {block + 1}/{blocks}")
                time.sleep(50.0 / self.stitches_per_s)
        return (f"{design.name}: delivered to {self.volume}, {len(stitches)} records in {blocks} colour block(s), "
                f"{blocks - 1} colour stop(s) answered")
