"""A tiny vector canvas for the stage pictures, written as SVG and PNG.

Coordinates are in the drawing's own units (mesh units or mm), y up. Shapes
are recorded once and rendered to SVG (exact, scalable) or to PNG (Pillow,
anti-aliased by supersampling). Every stage's picture is made by a
``draw_*`` function that returns a :class:`Canvas`; the pipeline writes it.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from xml.sax.saxutils import escape

import numpy as np

PALETTE = (
    "#8dd3c7", "#ffffb3", "#bebada", "#fb8072", "#80b1d3", "#fdb462", "#b3de69",
    "#fccde5", "#d9d9d9", "#bc80bd", "#ccebc5", "#ffed6f", "#a6cee3", "#b2df8a",
    "#fb9a99", "#fdbf6f", "#cab2d6", "#ffff99", "#1f78b4", "#33a02c",
)
"""Qualitative fill colours, cycled by patch index."""

LACING = "#8e44ad"  # purple, as in the paper
TUNNEL = "#d62728"  # red, as in the paper


def colour(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


@dataclass
class _Shape:
    kind: str
    points: np.ndarray
    fill: str | None = None
    stroke: str | None = "#000000"
    width: float = 1.0  # in output pixels at the reference size
    closed: bool = False
    text: str = ""
    size: float = 10.0
    dash: bool = False


@dataclass
class Canvas:
    """Shapes in drawing units (y up). ``title`` becomes the SVG title."""

    title: str = ""
    shapes: list[_Shape] = field(default_factory=list)

    # ------------------------------------------------------------ recording
    def polygon(self, pts, fill: str | None = None, stroke: str | None = "#000000", width: float = 1.0) -> None:
        self.shapes.append(_Shape("poly", np.asarray(pts, float).reshape(-1, 2), fill, stroke, width, True))

    def polyline(self, pts, stroke: str = "#000000", width: float = 1.0, dash: bool = False) -> None:
        self.shapes.append(_Shape("poly", np.asarray(pts, float).reshape(-1, 2), None, stroke, width, False, dash=dash))

    def segments(self, segs, stroke: str = "#000000", width: float = 1.0) -> None:
        for s in np.asarray(segs, float).reshape(-1, 2, 2):
            self.polyline(s, stroke, width)

    def dot(self, xy, radius_px: float = 2.0, fill: str = "#000000") -> None:
        self.shapes.append(_Shape("dot", np.asarray(xy, float).reshape(1, 2), fill, None, radius_px))

    def label(self, xy, text: str, size_px: float = 10.0, fill: str = "#000000") -> None:
        self.shapes.append(_Shape("text", np.asarray(xy, float).reshape(1, 2), fill, None, 1.0, text=text, size=size_px))

    # ------------------------------------------------------------ geometry
    def bounds(self) -> tuple[float, float, float, float]:
        pts = [s.points for s in self.shapes if len(s.points)]
        if not pts:
            return (0.0, 0.0, 1.0, 1.0)
        allp = np.vstack(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    def _transform(self, size_px: int, pad_px: int = 12):
        x0, y0, x1, y1 = self.bounds()
        w, h = max(x1 - x0, 1e-12), max(y1 - y0, 1e-12)
        scale = (size_px - 2 * pad_px) / max(w, h)
        W = int(round(w * scale + 2 * pad_px))
        H = int(round(h * scale + 2 * pad_px))

        def tf(p: np.ndarray) -> np.ndarray:
            q = np.empty_like(p)
            q[:, 0] = (p[:, 0] - x0) * scale + pad_px
            q[:, 1] = H - ((p[:, 1] - y0) * scale + pad_px)
            return q

        return tf, W, H

    # ------------------------------------------------------------ output
    def to_svg(self, size_px: int = 900) -> str:
        tf, W, H = self._transform(size_px)
        out = [
            f'<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}">',
            f"<title>{escape(self.title)}</title>",
            f'<rect width="{W}" height="{H}" fill="#ffffff"/>',
        ]
        for s in self.shapes:
            p = tf(s.points)
            if s.kind == "poly":
                d = " ".join(f"{x:.2f},{y:.2f}" for x, y in p)
                tag = "polygon" if s.closed else "polyline"
                fill = s.fill if (s.closed and s.fill) else "none"
                stroke = s.stroke or "none"
                dash = ' stroke-dasharray="4 3"' if s.dash else ""
                out.append(
                    f'<{tag} points="{d}" fill="{fill}" stroke="{stroke}" stroke-width="{s.width:g}"'
                    f' stroke-linejoin="round"{dash}/>'
                )
            elif s.kind == "dot":
                out.append(f'<circle cx="{p[0, 0]:.2f}" cy="{p[0, 1]:.2f}" r="{s.width:g}" fill="{s.fill}"/>')
            elif s.kind == "text":
                out.append(
                    f'<text x="{p[0, 0]:.2f}" y="{p[0, 1]:.2f}" font-family="sans-serif" '
                    f'font-size="{s.size:g}" fill="{s.fill}">{escape(s.text)}</text>'
                )
        out.append("</svg>")
        return "\n".join(out) + "\n"

    def to_png(self, size_px: int = 900, supersample: int = 2) -> bytes:
        from PIL import Image, ImageDraw

        ss = max(1, supersample)
        tf, W, H = self._transform(size_px * ss, pad_px=12 * ss)
        img = Image.new("RGB", (W, H), "white")
        dr = ImageDraw.Draw(img)
        for s in self.shapes:
            p = tf(s.points)
            pts = [tuple(map(float, q)) for q in p]
            if s.kind == "poly" and len(pts) >= 2:
                if s.closed:
                    dr.polygon(pts, fill=s.fill, outline=None)
                    if s.stroke:
                        dr.line([*pts, pts[0]], fill=s.stroke, width=max(1, int(round(s.width * ss))), joint="curve")
                else:
                    dr.line(pts, fill=s.stroke, width=max(1, int(round(s.width * ss))), joint="curve")
            elif s.kind == "dot":
                r = s.width * ss
                x, y = pts[0]
                dr.ellipse([x - r, y - r, x + r, y + r], fill=s.fill)
            elif s.kind == "text":
                dr.text(pts[0], s.text, fill=s.fill, font_size=s.size * ss)
        if ss > 1:
            img = img.resize((max(1, W // ss), max(1, H // ss)), Image.LANCZOS)
        buf = io.BytesIO()
        img.save(buf, format="PNG", optimize=True)
        return buf.getvalue()
