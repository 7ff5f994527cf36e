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

from ..fabrication import COLOUR_STOP_INSTRUCTION, StepContext, physical_steps
from ..params import Hoop, Material
from .laserdoc import settings_note


def fabrication_steps(
    material: Material, hoop: Hoop, colour_stop_instruction: str = COLOUR_STOP_INSTRUCTION
) -> list[tuple[str, tuple[str, ...]]]:
    """The physical steps of the fabrication catalogue as (title, checklist lines)."""
    ctx = StepContext(material, hoop, colour_stop_instruction)
    return [(t.title, t.checklist) for t in (s.texts(ctx) for s in physical_steps())]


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
    number = 0
    for step_title, lines in fabrication_steps(material, hoop, colour_stop_instruction):
        story.append(Paragraph(step_title, styles["Heading3"]))
        check = []
        for line in lines:
            number += 1
            check.append(["", Paragraph(f"{number}. {line}", body)])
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
