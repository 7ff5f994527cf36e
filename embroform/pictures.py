"""Pictures of the early stages (flattened patches). Later stages keep their
``draw_*`` functions beside their own code."""

from __future__ import annotations

import numpy as np

from .draw import Canvas, colour
from .flatten import FlatPatches


def draw_flat_patches(flat: FlatPatches, gap: float = 0.08) -> Canvas:
    """All flattened patches side by side in rows, numbered, in mesh units.

    Patches are placed on a simple shelf grid (this is a preview, not the
    layout stage); each is filled with its patch colour and outlined.
    """
    c = Canvas(title=f"{len(flat.patches)} flattened patches")
    if not flat.patches:
        return c
    sizes = [np.ptp(p.uv, axis=0) for p in flat.patches]
    row_w = max(float(np.sqrt(sum(s[0] * s[1] for s in sizes)) * 1.6), max(s[0] for s in sizes))
    pad = gap * float(np.median([max(s) for s in sizes]))
    x = y = row_h = 0.0
    for p, s in zip(flat.patches, sizes, strict=True):
        if x > 0 and x + s[0] > row_w:
            x, y, row_h = 0.0, y - row_h - pad, 0.0
        off = np.array([x, y - s[1]]) - p.uv.min(axis=0)
        uv = p.uv + off
        c.polygon(uv[p.boundary], fill=colour(p.index), stroke="#333333", width=1.0)
        centre = uv[p.boundary].mean(axis=0)
        c.label(centre, str(p.index), size_px=11)
        x += s[0] + pad
        row_h = max(row_h, s[1])
    return c
