"""Laser documents: PDF at 1:1 for print-driver lasers, SVG and DXF R12.

Every document is one hoop field large (for the Bernina Jumbo 260 x 400 mm)
with the hoop centre, the embroidery origin, at the page centre, so a 1:1
print puts the cut, the engraving and the embroidery in one frame.
Conventions for print-driver lasers: the cut is a red hairline (0.01 mm),
the engraving (calibration rectangle and centre cross) is black.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from reportlab.lib.units import mm
from reportlab.pdfgen import canvas as rl_canvas

from ..params import Hoop, Material

CUT_RGB = "#ff0000"
ENGRAVE_RGB = "#000000"
HAIRLINE_MM = 0.01
ENGRAVE_LINE_MM = 0.2


def settings_note(material: Material) -> list[str]:
    """Human-readable laser settings for the side note and metadata."""
    c, e = material.cut, material.engrave
    return [
        f"Material: {material.name} ({material.thickness_mm:g} mm, {material.weight_g_m2:g} g/m2)",
        f"Cut (red hairline): {c.power_pct:g}% power, {c.speed_pct:g}% speed, {c.frequency_hz:g} Hz, "
        f"{c.passes} pass(es); G-code {c.speed_mm_min:g} mm/min",
        f"Engrave (black) on the stabiliser: {e.power_pct:g}% power, {e.speed_pct:g}% speed, "
        f"{e.frequency_hz:g} Hz, {e.passes} pass(es)",
        "Page 1 only, at 100 % scale (no fit to page). Page centre = hoop centre = embroidery origin.",
        "Cut first; without moving the material, apply the sticky stabiliser and engrave.",
    ]


def laser_pdf(
    rings: Sequence[np.ndarray],
    engrave: Sequence[np.ndarray],
    hoop: Hoop,
    material: Material,
    title: str = "EmbroForm",
) -> bytes:
    """``laser.pdf``: page 1 the 1:1 job, page 2 the settings note.

    Parameters
    ----------
    rings : list of (k, 2) float
        Closed cut rings, mm, hoop frame.
    engrave : list of (k, 2) float
        Engraved polylines, mm, hoop frame.
    """
    buf = io.BytesIO()
    size = (hoop.width_mm * mm, hoop.height_mm * mm)
    c = rl_canvas.Canvas(buf, pagesize=size, invariant=1, pageCompression=0)
    note = settings_note(material)
    c.setTitle(f"{title}: laser cut and engrave")
    c.setAuthor("EmbroForm")
    c.setSubject(" | ".join(note))
    c.setKeywords(
        f"cut {material.cut.power_pct:g}% {material.cut.speed_pct:g}%; "
        f"engrave {material.engrave.power_pct:g}% {material.engrave.speed_pct:g}% {material.engrave.frequency_hz:g}Hz"
    )
    cx, cy = hoop.width_mm / 2, hoop.height_mm / 2

    def stroke(
        paths: Sequence[np.ndarray], width_mm: float, rgb: tuple[float, float, float], close: bool
    ) -> None:
        c.setStrokeColorRGB(*rgb)
        c.setLineWidth(width_mm * mm)
        for p in paths:
            p = np.asarray(p, float)
            path = c.beginPath()
            path.moveTo((p[0, 0] + cx) * mm, (p[0, 1] + cy) * mm)
            for x, y in p[1:]:
                path.lineTo((x + cx) * mm, (y + cy) * mm)
            if close:
                path.close()
            c.drawPath(path, stroke=1, fill=0)

    stroke(engrave, ENGRAVE_LINE_MM, (0.0, 0.0, 0.0), False)
    stroke(
        [r[:-1] if np.allclose(r[0], r[-1]) else r for r in rings],
        HAIRLINE_MM,
        (1.0, 0.0, 0.0),
        True,
    )
    c.showPage()
    c.setFont("Helvetica-Bold", 12)
    c.drawString(
        15 * mm, size[1] - 20 * mm, f"{title}: laser settings (do not send this page to the laser)"
    )
    c.setFont("Helvetica", 9)
    y = size[1] - 30 * mm
    for line in note:
        c.drawString(15 * mm, y, line[:120])
        y -= 6 * mm
    c.showPage()
    c.save()
    return buf.getvalue()


def _svg_path(p: np.ndarray, close: bool) -> str:
    pts = " ".join(f"{x:.3f},{y:.3f}" for x, y in np.asarray(p, float))
    tag = "polygon" if close else "polyline"
    return f'<{tag} points="{pts}"/>'


def pattern_svg(
    rings: Sequence[np.ndarray],
    engrave: Sequence[np.ndarray],
    hoop: Hoop,
    material: Material,
    lacing: np.ndarray | None = None,
    tunnels: Sequence[np.ndarray] = (),
) -> str:
    """``pattern.svg``: layers cut, engrave and (for viewing) lacing and tunnels.

    One user unit is 1 mm; the viewBox is the hoop field centred on (0, 0),
    flipped so that y points up as in the hoop frame.
    """
    w, h = hoop.width_mm, hoop.height_mm
    note = " | ".join(settings_note(material)).replace("&", "and").replace("<", "").replace(">", "")
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w:g}mm" height="{h:g}mm" '
        f'viewBox="{-w / 2:g} {-h / 2:g} {w:g} {h:g}">',
        f"<title>EmbroForm pattern, {w:g} x {h:g} mm hoop, origin at the centre</title>",
        f"<desc>{note}</desc>",
        '<g transform="scale(1,-1)" fill="none" stroke-linejoin="round">',
        f'<g id="engrave" stroke="{ENGRAVE_RGB}" stroke-width="{ENGRAVE_LINE_MM}">',
        *[_svg_path(p, False) for p in engrave],
        "</g>",
        f'<g id="cut" stroke="{CUT_RGB}" stroke-width="{HAIRLINE_MM}">',
        *[_svg_path(r[:-1], True) for r in rings],
        "</g>",
    ]
    if lacing is not None:
        out += [
            '<g id="lacing" stroke="#7b2d8e" stroke-width="0.3" opacity="0.9">',
            _svg_path(lacing, False),
            "</g>",
        ]
    if len(tunnels):
        out += [
            '<g id="tunnels" stroke="#d0202a" stroke-width="0.25">',
            *[_svg_path(t, False) for t in tunnels],
            "</g>",
        ]
    out += ["</g>", "</svg>"]
    return "\n".join(out) + "\n"


def _pairs(*items: object) -> list[str]:
    """Alternating group codes (right-aligned in 3 columns) and values."""
    return [f"{v:>3}" if i % 2 == 0 else str(v) for i, v in enumerate(items)]


def _xyz(base: int, x: float, y: float) -> list[str]:
    """A point as group codes ``base`` (x), ``base + 10`` (y), ``base + 20`` (z = 0)."""
    return _pairs(base, f"{x:.4f}", base + 10, f"{y:.4f}", base + 20, "0.0")


def pattern_dxf(rings: Sequence[np.ndarray], engrave: Sequence[np.ndarray]) -> str:
    """``pattern.dxf``: DXF R12 (AC1009) ASCII, millimetres, hoop frame.

    Layer ``CUT`` (colour 1, red) holds one closed POLYLINE per ring; layer
    ``ENGRAVE`` (colour 7) holds the calibration rectangle and cross as LINE
    entities.
    """
    allpts = np.vstack([np.asarray(p, float) for p in [*rings, *engrave]])
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    out = _pairs(0, "SECTION", 2, "HEADER", 9, "$ACADVER", 1, "AC1009", 9, "$INSUNITS", 70, 4)
    out += _pairs(9, "$EXTMIN") + _xyz(10, *lo) + _pairs(9, "$EXTMAX") + _xyz(10, *hi)
    out += _pairs(0, "ENDSEC", 0, "SECTION", 2, "TABLES", 0, "TABLE", 2, "LTYPE", 70, 1)
    out += _pairs(0, "LTYPE", 2, "CONTINUOUS", 70, 0, 3, "Solid line", 72, 65, 73, 0, 40, "0.0")
    out += _pairs(0, "ENDTAB", 0, "TABLE", 2, "LAYER", 70, 2)
    for name, colour in (("CUT", 1), ("ENGRAVE", 7)):
        out += _pairs(0, "LAYER", 2, name, 70, 0, 62, colour, 6, "CONTINUOUS")
    out += _pairs(0, "ENDTAB", 0, "ENDSEC", 0, "SECTION", 2, "ENTITIES")
    for r in rings:
        r = np.asarray(r, float)
        if np.allclose(r[0], r[-1]):
            r = r[:-1]
        out += _pairs(0, "POLYLINE", 8, "CUT", 66, 1, 70, 1) + _xyz(10, 0.0, 0.0)
        for x, y in r:
            out += _pairs(0, "VERTEX", 8, "CUT") + _xyz(10, x, y)
        out += _pairs(0, "SEQEND", 8, "CUT")
    for p in engrave:
        p = np.asarray(p, float)
        for (x1, y1), (x2, y2) in zip(p[:-1], p[1:], strict=True):
            out += _pairs(0, "LINE", 8, "ENGRAVE") + _xyz(10, x1, y1) + _xyz(11, x2, y2)
    out += _pairs(0, "ENDSEC", 0, "EOF")
    return "\n".join(out) + "\n"
