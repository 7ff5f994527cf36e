"""One hollow edge tunnel's geometry: its box, skirt and reach (paper sections 3.2, 3.3, 6.2).

A tunnel is described in its own frame: ``u`` along the boundary (the
string's direction through it) and ``w`` across it, positive out of the
patch. Its *footprint* is ``|u| <= length/2``, ``-d_in <= w <= d_out``; its
stitches sit on ``gaps + 1`` stations ``length / gaps`` apart along it. Its
*skirt box* is the footprint grown by ``skirt_margin`` on every side: no
lacing stitch may lie in it (3.3.1). The string runs through the tunnel on
the line ``w = d_out / 2``, from an entry stitch ``reach`` before the centre
to an exit stitch ``reach`` after it, ``reach = length/2 + skirt_margin +
stitch_gap/2``, so both lie just outside the tunnel's own skirt box. A plain
tunnel over a string inside a patch (``edge=False``) spans ``width``
across, centred on the string.

:class:`TunnelGeometry` holds these figures once, derived and checked from
:class:`embroform.params.TunnelParams` (``TunnelParams.geometry``); every
stage that places, skirts, stitches or measures a tunnel reads them here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

import numpy as np

from .errors import ParamsError
from .geometry2d import outward

if TYPE_CHECKING:
    from .params import TunnelParams

__all__ = ["TunnelGeometry"]

_MULTIPLE_TOLERANCE_MM = 1e-6
"""How far the tunnel length may be from a whole number of stitch gaps."""

_POSITIVE = ("width_mm", "stitch_gap_mm", "length_mm", "d_in_mm", "d_out_mm")
"""Dimensions that must be more than zero (the margins may be zero)."""


@dataclass(frozen=True)
class TunnelGeometry:
    """A tunnel's dimensions and the figures derived from them, checked on construction.

    Attributes
    ----------
    width_mm : float
        Span of a plain tunnel across the string (paper: 3 mm).
    stitch_gap_mm : float
        Gap between the tunnel's stitches (paper: 0.8 mm).
    length_mm : float
        Length along the string, an even multiple of the stitch gap (paper: 3.2 mm).
    d_in_mm, d_out_mm : float
        Reach inside the patch and beyond the boundary (paper: 2 mm each).
    skirt_margin_mm : float
        Growth of the footprint that gives the skirt box (paper: 1.5 mm).
    detour_offset_mm : float
        Offset of detoured stitch points beyond the outermost lacing (paper: 0.8 mm).

    Raises
    ------
    ParamsError
        If a dimension is not a positive number (a margin not zero or more),
        or the length is not an even multiple (2 or more) of the stitch gap.
    """

    width_mm: float
    stitch_gap_mm: float
    length_mm: float
    d_in_mm: float
    d_out_mm: float
    skirt_margin_mm: float
    detour_offset_mm: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value, positive = getattr(self, f.name), f.name in _POSITIVE
            number = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
            if not (number and (value > 0 if positive else value >= 0)):
                raise ParamsError(
                    f"tunnel.{f.name} must be {'a positive' if positive else 'zero or a positive'} number of mm; "
                    f"got {value!r}.",
                    "The paper's tunnel: length_mm=3.2, stitch_gap_mm=0.8, width_mm=3, d_in_mm=2, d_out_mm=2, "
                    "skirt_margin_mm=1.5, detour_offset_mm=0.8.",
                )
        length, gap = self.length_mm, self.stitch_gap_mm
        gaps = round(length / gap)
        if gaps < 2 or gaps % 2 or abs(gaps * gap - length) > _MULTIPLE_TOLERANCE_MM:
            even = max(2, 2 * math.floor(round(length / gap, 6) / 2 + 0.5))  # nearest even, ties up
            raise ParamsError(
                f"The tunnel length {length:g} mm is not an even multiple of the stitch gap {gap:g} mm "
                f"({length / gap:.4g} gaps): each tunnel zig-zags over an even number of gaps, 2 or more.",
                f"Use --set tunnel.length_mm={even * gap:g} ({even} gaps of {gap:g} mm) or "
                f"--set tunnel.stitch_gap_mm={length / even:g} ({even} gaps over {length:g} mm); "
                "the paper's tunnel is 3.2 mm with a 0.8 mm gap.",
            )

    @classmethod
    def from_params(cls, tp: TunnelParams) -> TunnelGeometry:
        """The geometry of ``tp``'s tunnel (raises :class:`ParamsError` as the class does)."""
        return cls(
            width_mm=tp.width_mm,
            stitch_gap_mm=tp.stitch_gap_mm,
            length_mm=tp.length_mm,
            d_in_mm=tp.d_in_mm,
            d_out_mm=tp.d_out_mm,
            skirt_margin_mm=tp.skirt_margin_mm,
            detour_offset_mm=tp.detour_offset_mm,
        )

    # ------------------------------------------------------------ along the string

    @property
    def half_length_mm(self) -> float:
        """Distance from the centre to either end along the string (1.6 mm)."""
        return self.length_mm / 2

    @property
    def gaps(self) -> int:
        """Stitch gaps along the tunnel (4), even."""
        return round(self.length_mm / self.stitch_gap_mm)

    @property
    def stations_mm(self) -> np.ndarray:
        """(gaps + 1,) float64: the stitch stations along the tunnel, ``u`` from ``-length/2`` up by one gap."""
        return -self.length_mm / 2 + self.stitch_gap_mm * np.arange(self.gaps + 1)

    @property
    def reach_mm(self) -> float:
        """Distance of the entry and exit stitches from the centre along the string (3.5 mm).

        ``length/2 + skirt_margin + stitch_gap/2``: just outside the tunnel's own skirt box.
        """
        return self.length_mm / 2 + self.skirt_margin_mm + self.stitch_gap_mm / 2

    @property
    def pass_offset_mm(self) -> float:
        """Offset ``w`` of the string's line through the tunnel, in its hollow part (``d_out / 2``, 1 mm)."""
        return self.d_out_mm / 2

    # ------------------------------------------------------------ boxes

    def box(self, grow: float = 0.0, edge: bool = True) -> np.ndarray:
        """(4,) float64: the footprint ``[u_lo, u_hi, w_lo, w_hi]`` in the tunnel's frame, grown by ``grow`` mm.

        ``edge=False`` gives a plain tunnel's (``width`` across, centred).
        """
        inner, outer = (self.d_in_mm, self.d_out_mm) if edge else (self.width_mm / 2, self.width_mm / 2)
        h = self.length_mm / 2 + grow
        return np.array([-h, h, -(inner + grow), outer + grow])

    @property
    def skirt_box(self) -> np.ndarray:
        """(4,) float64: the skirt box, the footprint grown by ``skirt_margin`` (``[-3.1, 3.1, -3.5, 3.5]``)."""
        return self.box(self.skirt_margin_mm)

    def corners(
        self, centre: np.ndarray, along: np.ndarray, grow: float = 0.0, across: np.ndarray | None = None
    ) -> np.ndarray:
        """(k, 4, 2) float64: footprint corners of tunnels at ``centre`` (k, 2) along ``along`` (k, 2).

        Ring order ``(u_lo, w_lo), (u_hi, w_lo), (u_hi, w_hi), (u_lo, w_hi)``.
        ``w`` points along ``across`` (k, 2), by default ``(along_y, -along_x)``,
        out of a counter-clockwise contour. ``grow`` as in :meth:`box`.
        """
        c = np.asarray(centre, dtype=np.float64).reshape(-1, 2)
        t = np.asarray(along, dtype=np.float64).reshape(-1, 2)
        if across is None:
            n = outward(t)
        else:
            n = np.asarray(across, dtype=np.float64).reshape(-1, 2)
        u_lo, u_hi, w_lo, w_hi = self.box(grow)
        return np.stack(
            [c + u_lo * t + w_lo * n, c + u_hi * t + w_lo * n, c + u_hi * t + w_hi * n, c + u_lo * t + w_hi * n],
            axis=1,
        )

    def footprints(self, centre: np.ndarray, along: np.ndarray, grow: float = 0.0) -> np.ndarray:
        """(k,) shapely Polygons of :meth:`corners` (``grow=skirt_margin_mm`` gives the skirt boxes)."""
        import shapely

        return shapely.polygons(self.corners(centre, along, grow))

    # ------------------------------------------------------------ spacing

    @property
    def full_room_mm(self) -> float:
        """Room of a tunnel with its whole reach on both sides of the cut: ``min(d_in, d_out)`` (2 mm)."""
        return min(self.d_in_mm, self.d_out_mm)

    @property
    def spacing_mm(self) -> float:
        """Closest two tunnels may sit along a boundary: a tunnel length, two skirt margins and a stitch gap (7 mm)."""
        return self.length_mm + 2 * self.skirt_margin_mm + self.stitch_gap_mm

    @property
    def facing_gap_mm(self) -> float:
        """Closest two facing boundaries' tunnels may come before they overlap beyond the cut: ``2 d_out`` (4 mm)."""
        return 2 * self.d_out_mm

    @property
    def clearance_mm(self) -> float:
        """Gap two facing contour parts need for their tunnels and skirts: ``2 (d_out + skirt_margin)`` (7 mm)."""
        return 2.0 * (self.d_out_mm + self.skirt_margin_mm)

    @property
    def allowance_mm(self) -> float:
        """How far tunnels and lacing reach beyond the contour: ``d_out + skirt_margin + detour_offset`` (4.3 mm)."""
        return self.d_out_mm + self.skirt_margin_mm + self.detour_offset_mm

    @property
    def shallow_tie_in_mm(self) -> float:
        """A tie-in less than this deep inside the cut has too little material under it: ``d_in / 2`` (1 mm, 6.2)."""
        return 0.5 * self.d_in_mm
