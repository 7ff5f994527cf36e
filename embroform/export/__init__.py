"""Machine files: embroidery (EXP + INF, DST, JEF; PES and VP3 refused), laser, documents.

:func:`write_machine_files` is the one place in ``embroform`` that writes the
fabrication files of a run. Everything is built and checked in memory first
(every embroidery file is read back by the project's own decoder and compared
with the stitch plan); then each file is written atomically (temporary file
and rename), so a refused or failed file never appears half-written.

Registration: the stitch plan and the cut contour are moved together so that
the embroidery design's bounding box is centred on the hoop centre (machines
centre a design on the hoop), and the laser programs and documents use the
same frame, so the engraved centre cross is the embroidery origin.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely.geometry as sg

from ..params import Params
from ..progress import NEVER, CancelToken, Progress, no_progress
from ..results import atomic_write_bytes
from ..stitches import StitchKind, StitchPlan, estimate_minutes
from .embroidery import EMBROIDERY_FORMATS, FORMATS, check_inf, encode_verified, inf_bytes
from .errors import DecodeError, ExportError, FormatRefused, VerificationError
from .laser import (
    calibration_lines,
    contour_rings,
    cut_program,
    engrave_program,
    frame_program,
    laser_minutes,
    symmetric_extent,
)
from .laserdoc import laser_pdf, pattern_dxf, pattern_svg
from .report import fabrication_steps, report_pdf

__all__ = [
    "EMBROIDERY_FORMATS",
    "DecodeError",
    "ExportError",
    "FormatRefused",
    "MachineFiles",
    "VerificationError",
    "centre_design",
    "tie_in_depths",
    "fabrication_steps",
    "report_pdf",
    "write_machine_files",
    "write_report",
]


@dataclass(frozen=True)
class MachineFiles:
    """What :func:`write_machine_files` wrote.

    Attributes
    ----------
    paths : tuple of Path
        Every file written, in writing order.
    figures : dict
        ``stitches``, ``jumps``, ``trims``, ``colour_changes`` (as read back from
        design.exp), ``embroidery_minutes``, ``tunnels``, ``lacing_length_mm``,
        ``longest_float_mm``, ``design_width_mm``, ``design_height_mm``,
        ``recentre_mm``, ``tie_in_min_depth_mm``, ``tunnels_shallow_tie_in``
        (tunnels whose tie-ins lie less than ``d_in / 2`` inside), ``formats_written``,
        ``formats_refused``.
    refused : dict
        Format name to the reason it was not written.
    plan : StitchPlan
        The plan as written (recentred).
    rings : tuple of (k, 2) float64
        The cut rings as written (recentred), mm.
    """

    paths: tuple[Path, ...]
    figures: dict[str, Any]
    refused: dict[str, str] = field(default_factory=dict)
    plan: StitchPlan | None = None
    rings: tuple[np.ndarray, ...] = ()


def centre_design(
    plan: StitchPlan, rings: Sequence[np.ndarray]
) -> tuple[StitchPlan, list[np.ndarray], np.ndarray]:
    """Move plan and contour together so the plan's bounding box is centred on (0, 0).

    The shift is rounded to the files' 0.1 mm grid.

    Returns
    -------
    plan : StitchPlan
    rings : list of (k, 2) float64
    shift : (2,) float64
        The offset added to every coordinate, mm.
    """
    x0, y0, x1, y1 = plan.needle_extent()
    shift = -np.round(np.array([(x0 + x1) / 2, (y0 + y1) / 2]) * 10.0) / 10.0
    shift = shift + 0.0  # no negative zero
    return plan.translated(shift), [np.asarray(r, float) + shift for r in rings], shift


def tie_in_depths(plan: StitchPlan, rings: Sequence[np.ndarray]) -> np.ndarray:
    """(m,) float64: per tunnel, the smallest distance of its tie-ins inside the cut, mm.

    Negative where a tie-in lies outside the contour. The paper's tunnels need
    ``d_in`` (2 mm) of material under the tie-in; much less tears (section 6.2).
    """
    shape = rings_to_polygon(rings)
    boundary = shape.boundary
    ties = plan.tie_in_points()
    out = np.empty(len(ties))
    for i, pts in enumerate(ties):
        out[i] = min(
            (1.0 if shape.contains(sg.Point(p)) else -1.0) * boundary.distance(sg.Point(p))
            for p in pts
        )
    return out


def write_machine_files(
    out_dir: str | os.PathLike[str],
    plan: StitchPlan,
    contour_mm: np.ndarray | sg.Polygon | sg.MultiPolygon,
    params: Params,
    *,
    formats: Sequence[str] = EMBROIDERY_FORMATS,
    s_max: int = 1000,
    progress: Progress = no_progress,
    cancel: CancelToken = NEVER,
) -> MachineFiles:
    """Write every machine file of a design into ``out_dir``.

    Writes ``design.exp`` and ``design.inf`` (always), the other embroidery
    ``formats`` that can carry this design's lacing (``design.dst``,
    ``design.jef``; PES and VP3 are refused, see :mod:`.embroidery`),
    ``cut.gcode``, ``engrave.gcode``, ``frame.gcode``, ``laser.pdf``,
    ``pattern.svg`` and ``pattern.dxf``.

    Parameters
    ----------
    out_dir : path
    plan : StitchPlan
        In the hoop frame.
    contour_mm : (n, 2) float, shapely Polygon or MultiPolygon
        The cut contour, mm, hoop frame (the same frame as the plan).
    params : Params
        ``hoop``, ``material_preset`` and ``stitch`` are used.
    formats : sequence of str
        Embroidery formats to try besides EXP.
    s_max : int
        The laser's GRBL ``$30``.

    Returns
    -------
    MachineFiles

    Raises
    ------
    ExportError
        If EXP itself cannot be written, or a laser file fails its checks.
    """
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise ExportError(
            f"Unknown embroidery format(s): {', '.join(unknown)}.",
            f"Use any of {', '.join(FORMATS)}.",
        )
    out = Path(out_dir)
    hoop, material = params.hoop, params.material_preset
    plan, rings, shift = centre_design(plan, contour_rings(contour_mm))
    files: dict[str, bytes] = {}
    refused: dict[str, str] = {}

    progress("export", 0.05, "design.exp")
    exp, exp_figures = encode_verified(plan, "exp", hoop)
    files["design.exp"] = exp
    inf = inf_bytes(plan)
    check_inf(inf, plan)
    files["design.inf"] = inf
    for k, name in enumerate(f for f in formats if f != "exp"):
        cancel.check()
        progress("export", 0.1 + 0.4 * k / max(1, len(formats)), f"design.{name}")
        try:
            files[f"design.{name}"], _ = encode_verified(plan, name, hoop)
        except (FormatRefused, VerificationError, DecodeError) as exc:
            refused[name] = exc.message

    cancel.check()
    progress("export", 0.6, "laser files")
    hx, hy = symmetric_extent(
        [plan.xy[np.isin(plan.kinds, (StitchKind.STITCH, StitchKind.JUMP))]], rings
    )
    engrave = calibration_lines(hx, hy)
    files["cut.gcode"] = cut_program(
        rings_to_polygon(rings), material, hoop=hoop, s_max=s_max
    ).encode("ascii")
    files["engrave.gcode"] = engrave_program((hx, hy), material, s_max=s_max).encode("ascii")
    files["frame.gcode"] = frame_program(rings_to_polygon(rings), hoop, s_max=s_max).encode("ascii")
    files["laser.pdf"] = laser_pdf(rings, engrave, hoop, material)
    tunnels = [plan.xy[a:b] for a, b in plan.tunnel_ranges]
    files["pattern.svg"] = pattern_svg(
        rings, engrave, hoop, material, plan.block_penetrations(0), tunnels
    ).encode("utf-8")
    files["pattern.dxf"] = pattern_dxf(rings, engrave).encode("ascii")

    paths: list[Path] = []
    for k, (fname, data) in enumerate(files.items()):
        cancel.check()
        atomic_write_bytes(out / fname, data)
        paths.append(out / fname)
        progress("export", 0.7 + 0.3 * (k + 1) / len(files), fname)

    f = plan.figures
    figures: dict[str, Any] = dict(exp_figures)
    figures["embroidery_minutes"] = round(
        estimate_minutes(
            exp_figures["stitches"],
            exp_figures["jumps"],
            exp_figures["trims"],
            exp_figures["colour_changes"],
            params.stitch,
        ),
        2,
    )
    for key in (
        "tunnels",
        "lacing_length_mm",
        "longest_float_mm",
        "design_width_mm",
        "design_height_mm",
    ):
        figures[key] = f.get(key)
    for key in ("lacing_minutes", "tunnel_minutes", "tunnel_thread_mm"):
        figures[key] = f.get(key)
    figures["laser_cut_minutes"] = round(laser_minutes(rings, material.cut), 2)
    figures["laser_engrave_minutes"] = round(laser_minutes(engrave, material.engrave), 2)
    figures["recentre_mm"] = [float(shift[0]), float(shift[1])]
    depths = tie_in_depths(plan, rings)
    figures["tie_in_min_depth_mm"] = round(float(depths.min()), 3) if len(depths) else 0.0
    figures["tunnels_shallow_tie_in"] = int((depths < params.tunnel.geometry.shallow_tie_in_mm).sum())
    figures["formats_written"] = ["exp", *[n for n in formats if n != "exp" and n not in refused]]
    figures["formats_refused"] = sorted(refused)
    return MachineFiles(tuple(paths), figures, refused, plan, tuple(rings))


def rings_to_polygon(rings: Sequence[np.ndarray]) -> sg.Polygon | sg.MultiPolygon:
    """Rings from :func:`contour_rings` (holes first, outlines last) back to shapely."""
    if len(rings) == 1:
        return sg.Polygon(rings[0])
    outers, holes = [], []
    for r in rings:
        poly = sg.Polygon(r)
        inside = any(poly.within(sg.Polygon(o)) for o in rings if o is not r)
        (holes if inside else outers).append(r)
    polys = [
        sg.Polygon(o, [h for h in holes if sg.Polygon(h).within(sg.Polygon(o))]) for o in outers
    ]
    return polys[0] if len(polys) == 1 else sg.MultiPolygon(polys)


def write_report(
    path: str | os.PathLike[str],
    pictures: Sequence[tuple[str, bytes | str | Path]],
    figures: dict[str, Any],
    params: Params,
    *,
    colour_stop_instruction: str | None = None,
) -> Path:
    """Write ``report.pdf`` atomically (see :func:`.report.report_pdf`)."""
    kwargs = (
        {}
        if colour_stop_instruction is None
        else {"colour_stop_instruction": colour_stop_instruction}
    )
    data = report_pdf(pictures, figures, params.material_preset, params.hoop, **kwargs)
    atomic_write_bytes(path, data)
    return Path(path)
