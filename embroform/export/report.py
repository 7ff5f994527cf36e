"""``report.pdf``: the pictures of every stage, the figures, the material, the steps.

The fabrication steps follow the paper's section 5.2 and are printed as a
checklist for the shop.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

from PIL import Image as PILImage
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import getSampleStyleSheet
from reportlab.lib.units import mm
from reportlab.platypus import (
    Image,
    KeepTogether,
    PageBreak,
    Paragraph,
    SimpleDocTemplate,
    Spacer,
    Table,
    TableStyle,
)

from ..fabrication import (
    COLOUR_STOP_INSTRUCTION,
    TAIL_MM,
    StepContext,
    physical_steps,
    string_lines,
)
from ..params import Hoop, Material
from .lacing_check import missed_lines
from .laserdoc import settings_note


def fabrication_steps(
    material: Material, hoop: Hoop, colour_stop_instruction: str = COLOUR_STOP_INSTRUCTION,
    strings: tuple[str, ...] = (),
) -> list[tuple[str, tuple[str, ...]]]:
    """The physical steps of the fabrication catalogue as (title, checklist lines).

    ``strings``: the pull-up strings in pull order (:func:`embroform.fabrication.string_lines`).
    """
    ctx = StepContext(material, hoop, colour_stop_instruction, strings)
    return [(t.title, t.checklist) for t in (s.texts(ctx) for s in physical_steps())]


THREAD_SPARE = 0.2
"""Extra thread to have on the spool beyond what the design uses (rethreading, the pull)."""

LABELS: dict[str, tuple[str, str]] = {
    "object_max_dim_mm": ("Object size (largest dimension)", "mm"),
    "patches": ("Patches", ""),
    "tunnels": ("Tunnels", ""),
    "lacing_length_mm": ("Lacing string on the design", "mm"),
    "pull_distance_mm": ("String pulled out when every seam closes", "mm"),
    "tunnel_thread_mm": ("Tunnel thread on the design", "mm"),
    "embroidery_minutes": ("Embroidery time", "min"),
    "lacing_minutes": ("Embroidery time, colour 1 (lacing)", "min"),
    "tunnel_minutes": ("Embroidery time, colour 2 (tunnels)", "min"),
    "laser_cut_minutes": ("Laser cutting time", "min"),
    "laser_engrave_minutes": ("Laser engraving time", "min"),
    "stitches": ("Needle penetrations", ""),
    "hoop_fill": ("Share of the hoop the layout fills", ""),
    "design_width_mm": ("Design width", "mm"),
    "design_height_mm": ("Design height", "mm"),
    "flatten_rms_edge_error": ("Flattening: RMS edge length error", "(fraction)"),
    "lacing_crossings": ("Lacing string crossings", ""),
    "seams_laced_fraction": ("Seams laced", "(fraction)"),
}
"""Human labels and units of the figures (docs/metrics.md has every key)."""


def figure_rows(figures: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Figures as (label, value with unit): the labelled ones first, then the rest by key."""
    rows = [(label, f"{_format(figures[key])} {unit}".strip()) for key, (label, unit) in LABELS.items() if key in figures]
    rows += [(f"{key} (docs/metrics.md)", _format(v)) for key, v in figures.items()
             if key not in LABELS and not isinstance(v, dict | list)]
    return rows


def _metres(mm_: float) -> str:
    return f"{mm_ / 1000:.1f} m"


def operator_summary(figures: Mapping[str, Any], material: Material, hoop: Hoop) -> list[tuple[str, str]]:
    """The operator page's table: size, material, hoop, thread per colour, machine times."""
    rows = [("Object", f"{_format(figures.get('object_max_dim_mm', 0.0))} mm across when pulled up"),
            ("Material", f"{material.name}, {material.thickness_mm:g} mm"),
            ("Hoop", f"{hoop.name} ({hoop.width_mm:g} x {hoop.height_mm:g} mm)")]
    lacing = float(figures.get("lacing_length_mm") or 0.0)
    strings = string_lines(figures.get("string_list"))
    if lacing and strings:
        rows.append(("Colour 1, lacing: silk top thread", f"at least {_metres(lacing * (1 + THREAD_SPARE))} "
                     f"({_metres(lacing)} on the design with the tails of its {len(strings)} strings, "
                     f"{THREAD_SPARE:.0%} spare); removable or water-soluble bobbin"))
        rows.append(("Pull-up strings, in pull order", "<br/>".join(f"{line[0].upper()}{line[1:]}" for line in strings)))
    elif lacing:
        need = lacing * (1 + THREAD_SPARE) + 2 * TAIL_MM
        rows.append(("Colour 1, lacing: silk top thread", f"at least {_metres(need)} ({_metres(lacing)} on the "
                     f"design, {THREAD_SPARE:.0%} spare and two {TAIL_MM / 10:g} cm tails); removable or "
                     "water-soluble bobbin"))
    tunnel = float(figures.get("tunnel_thread_mm") or 0.0)
    if tunnel:
        rows.append(("Colour 2, tunnels: tunnel thread", f"at least {_metres(tunnel * (1 + THREAD_SPARE))} "
                     f"({_metres(tunnel)} on the design); normal bobbin"))
    if "lacing_minutes" in figures:
        rows.append(("Embroidery time", f"colour 1 {_format(figures['lacing_minutes'])} min, colour 2 "
                     f"{_format(figures['tunnel_minutes'])} min, {_format(figures.get('embroidery_minutes'))} "
                     "min in all with the colour stop"))
    missed = missed_lines(figures.get("lacing_targets", ()))
    if missed:  # the object will pull up worse than it should: the designer reads why before it is cut
        rows.append(("Lacing targets missed", "<br/>".join(escape(line) for line in missed)))
    if "laser_cut_minutes" in figures:
        rows.append(("Laser time", f"cut {_format(figures['laser_cut_minutes'])} min, engrave "
                     f"{_format(figures['laser_engrave_minutes'])} min (moves between cuts not counted)"))
    return rows


def _operator_page(pictures, figures, material: Material, hoop: Hoop, steps, styles) -> list[Any]:
    body = styles["BodyText"]
    story: list[Any] = [Paragraph("At the machine", styles["Heading2"])]
    picture = next((data for name, data in pictures if name.startswith("Stitch plan")), None)
    if picture is None and pictures:
        picture = pictures[-1][1]
    if picture is not None:
        story.append(_image(picture, 170 * mm, 95 * mm))
    t = Table([[Paragraph(f"<b>{a}</b>", body), Paragraph(b, body)] for a, b in operator_summary(figures, material, hoop)],
              colWidths=[55 * mm, 115 * mm])
    t.setStyle(TableStyle([("GRID", (0, 0), (-1, -1), 0.25, colors.grey), ("VALIGN", (0, 0), (-1, -1), "TOP")]))
    story.append(t)
    story.append(Paragraph("Steps (checklists on the next page)", styles["Heading3"]))
    story.append(_boxed([["", Paragraph(f"{i}. {title}", body)] for i, (title, _) in enumerate(steps, 1)]))
    return story


def _boxed(rows: list[list[Any]]) -> Table:
    t = Table(rows, colWidths=[7 * mm, 150 * mm])
    t.setStyle(
        TableStyle(
            [("BOX", (0, i), (0, i), 0.8, colors.black) for i in range(len(rows))]
            + [("VALIGN", (0, 0), (-1, -1), "TOP"), ("BOTTOMPADDING", (0, 0), (-1, -1), 5)]
        )
    )
    return t


def _image(data: bytes | str | Path, max_w: float, max_h: float) -> Image:
    raw = Path(data).read_bytes() if isinstance(data, str | Path) else bytes(data)
    with PILImage.open(io.BytesIO(raw)) as im:
        w, h = im.size
    scale = min(max_w / w, max_h / h)
    return Image(io.BytesIO(raw), width=w * scale, height=h * scale)


def _format(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:,.2f}"
    if isinstance(value, int):
        return f"{value:,}"
    return str(value)


def report_pdf(
    pictures: Sequence[tuple[str, bytes | str | Path]],
    figures: Mapping[str, Any],
    material: Material,
    hoop: Hoop,
    *,
    title: str = "EmbroForm fabrication report",
    colour_stop_instruction: str = COLOUR_STOP_INSTRUCTION,
) -> bytes:
    """Build ``report.pdf``.

    Parameters
    ----------
    pictures : sequence of (title, PNG bytes or path)
        One per stage, in pipeline order.
    figures : mapping
        Name to value (patches, tunnels, lacing length, stitches, ...).
    material : Material
    hoop : Hoop
        The hoop the embroidery step names.
    colour_stop_instruction : str
        Printed in the checklist at the colour stop.

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    doc = SimpleDocTemplate(
        buf, pagesize=A4, leftMargin=18 * mm, rightMargin=18 * mm, topMargin=16 * mm, bottomMargin=16 * mm,
        title=title, author="EmbroForm", invariant=1, pageCompression=0,
    )  # fmt: skip
    styles = getSampleStyleSheet()
    body = styles["BodyText"]
    steps = fabrication_steps(material, hoop, colour_stop_instruction, string_lines(figures.get("string_list")))
    story: list[Any] = [Paragraph(title, styles["Title"])]
    story += _operator_page(pictures, figures, material, hoop, steps, styles)

    story.append(PageBreak())
    story.append(Paragraph("Material and laser settings", styles["Heading2"]))
    story += [Paragraph(line, body) for line in settings_note(material)]
    story.append(Paragraph("Fabrication steps (paper section 5.2)", styles["Heading2"]))
    number = 0
    for step_title, lines in steps:
        story.append(Paragraph(step_title, styles["Heading3"]))
        check = []
        for line in lines:
            number += 1
            check.append(["", Paragraph(f"{number}. {line}", body)])
        story.append(_boxed(check))

    if pictures:
        story.append(PageBreak())
        story.append(Paragraph("Stages", styles["Heading2"]))
        for name, data in pictures:
            story.append(
                KeepTogether(
                    [
                        Paragraph(name, styles["Heading3"]),
                        _image(data, 170 * mm, 105 * mm),
                        Spacer(1, 4 * mm),
                    ]
                )
            )

    story.append(PageBreak())
    story.append(Paragraph("Appendix: every figure of the run", styles["Heading2"]))
    rows = [[Paragraph(label, body), Paragraph(text, body)] for label, text in figure_rows(figures)]
    if rows:
        t = Table(rows, colWidths=[95 * mm, 75 * mm])
        t.setStyle(TableStyle([("GRID", (0, 0), (-1, -1), 0.25, colors.grey), ("VALIGN", (0, 0), (-1, -1), "TOP")]))
        story.append(t)
    doc.build(story)
    return buf.getvalue()
