"""``report.pdf``: the pictures of every stage, the figures, the material, the steps.

The fabrication steps follow the paper's section 5.2 and are printed as a
checklist for the shop.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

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

from ..params import Material
from ..stitches import COLOUR_STOP_INSTRUCTION
from .laserdoc import settings_note


def fabrication_steps(
    material: Material, colour_stop_instruction: str = COLOUR_STOP_INSTRUCTION
) -> list[str]:
    """The fabrication steps of the paper's section 5.2, as checklist lines."""
    e = material.engrave
    return [
        f"Laser-cut the patch contour from the {material.name} (laser.pdf page 1 at 100 %, "
        "pattern.dxf, or cut.gcode after framing with frame.gcode).",
        "Without moving or taking out the cut material, apply a layer of sticky water-soluble "
        "stabiliser directly onto it.",
        f"Engrave the calibration rectangle and its centre cross onto the stabiliser "
        f"({e.power_pct:g} % power, {e.speed_pct:g} % speed, {e.frequency_hz:g} Hz; engrave.gcode "
        "or the black lines of laser.pdf) so the sheet material underneath is not cut.",
        "Peel the excess sheet material off the stabiliser.",
        "Put another layer of sticky water-soluble stabiliser underneath the material, "
        "sandwiching the cut patch.",
        "Hoop the sandwich and align the machine's hoop centre with the engraved centre cross "
        "and its axes with the centre lines.",
        "Thread the silk top thread for the lacing and the removable (or water-soluble) lacing "
        "bobbin; set the machine to its lowest speed.",
        "Switch off the machine's automatic cutting of connecting (jump) stitches and its "
        "securing stitches at jumps, so every lacing float stays one uncut thread.",
        "Embroider colour 1, the lacing (purple), from design.exp.",
        f"At the colour stop: {colour_stop_instruction}",
        "Embroider colour 2, the tunnels (red).",
        "Wash away the stabilisers and the lacing bobbin thread.",
        "Pull the lacing string to form the 3D object; pull long boundaries segment by segment.",
    ]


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
    story: list[Any] = [Paragraph(title, styles["Title"])]

    story.append(Paragraph("Figures", styles["Heading2"]))
    rows = [[Paragraph(str(k), body), _format(v)] for k, v in figures.items()]
    if rows:
        t = Table(rows, colWidths=[90 * mm, 60 * mm])
        t.setStyle(
            TableStyle(
                [("GRID", (0, 0), (-1, -1), 0.25, colors.grey), ("VALIGN", (0, 0), (-1, -1), "TOP")]
            )
        )
        story.append(t)

    story.append(Paragraph("Material and laser settings", styles["Heading2"]))
    story += [Paragraph(line, body) for line in settings_note(material)]

    story.append(Paragraph("Fabrication steps (paper section 5.2)", styles["Heading2"]))
    check = [
        ["", Paragraph(f"{i}. {s}", body)]
        for i, s in enumerate(fabrication_steps(material, colour_stop_instruction), 1)
    ]
    t = Table(check, colWidths=[7 * mm, 150 * mm])
    t.setStyle(
        TableStyle(
            [("BOX", (0, i), (0, i), 0.8, colors.black) for i in range(len(check))]
            + [("VALIGN", (0, 0), (-1, -1), "TOP"), ("BOTTOMPADDING", (0, 0), (-1, -1), 5)]
        )
    )
    story.append(t)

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
    doc.build(story)
    return buf.getvalue()
