"""The lacing's figures, read from the machine files alone (../shared/docs/lacing.md).

The string is the polyline through the lacing block's needle penetrations of
``design.exp`` (decoded with :mod:`.decode`), in order; the sheet is the
region inside the cut contour of ``cut.gcode``. Both are in the hoop frame
(the design starts at the hoop centre, the G-code's X0 Y0 is the hoop
centre), so the figures need nothing but the two files, plus, to split the
crossings and the string on the sheet by lacing area, a label for each float
(:func:`float_areas`, from the route).

Figures (lengths in mm on the design):

- ``lacing_string_mm``: length of the string;
- ``lacing_over_sheet_fraction``: length of the string inside the sheet /
  its length;
- ``lacing_crossings``: proper crossings of the string with itself (floats
  that share an end point do not count); ``lacing_crossings_in_areas`` where
  both floats belong to one lacing area, ``lacing_crossings_transit``
  otherwise;
- ``transit_over_sheet_mm``: length on the sheet of the floats between areas;
- ``string_per_tunnel_mm``: string length / tunnels;
- ``lacing_penetrations_in_sheet``: lacing penetrations more than
  ``INSIDE_MM`` inside the cut contour.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import shapely
import shapely.geometry as sg
import shapely.ops

from ..geometry2d import polyline_crossings
from ..lacing.route import TRANSIT
from ..stitches import StitchKind
from .decode import decode_exp
from .errors import DecodeError

INSIDE_MM = 0.5
"""A lacing penetration deeper than this inside the cut contour counts as one through the sheet."""

MATCH_MM = 0.2
"""A penetration within this of a route stitch point is that stitch point (the files' grid is 0.1 mm)."""



def lacing_from_exp(data: bytes) -> np.ndarray:
    """(p, 2) float64: the lacing block's needle penetrations of an EXP file, mm, hoop frame.

    Raises
    ------
    DecodeError
        If the file does not decode, or has not exactly one colour change.
    """
    return np.vstack(strings_from_exp(data))


def strings_from_exp(data: bytes) -> list[np.ndarray]:
    """Each pull-up string's needle penetrations ((p_i, 2) float64, mm, hoop frame) in an EXP file.

    The lacing block runs up to the one colour change; a trim record in it
    ends one string and the next begins at the following penetration
    (docs/machine-files.md).

    Raises
    ------
    DecodeError
        If the file does not decode, has not exactly one colour change, or
        a string has fewer than two penetrations.
    """
    dec = decode_exp(data)
    stops = np.flatnonzero(dec.kinds == StitchKind.COLOR_CHANGE)
    if len(stops) != 1:
        raise DecodeError(
            f"design.exp has {len(stops)} colour changes; the lacing ends at the one colour change.",
            "Measure a design written by this project's export (lacing, colour stop, tunnels).",
        )
    kinds, xy = dec.kinds[: int(stops[0])], dec.xy[: int(stops[0])].astype(np.float64) / 10.0
    out = []
    for part in np.split(np.arange(len(kinds)), np.flatnonzero(kinds == StitchKind.TRIM)):
        pen = xy[part][kinds[part] == StitchKind.STITCH]
        if len(pen):
            out.append(pen)
    if not out or min(len(p) for p in out) < 2:
        raise DecodeError(
            "design.exp has a lacing string with fewer than two penetrations.",
            "Measure a design written by this project's export (lacing strings, colour stop, tunnels).",
        )
    return out


_WORD = re.compile(r"([GMXYSF])(-?\d+(?:\.\d*)?)")


def cut_from_gcode(text: str) -> sg.Polygon | sg.MultiPolygon:
    """The sheet cut by a ``cut.gcode`` program: the rings traced with the laser on.

    A ring is a ``G0`` to its start followed by ``G1`` moves with the laser
    on (``M3``/``M4`` and ``S`` > 0); repeated passes over the same ring
    count once. Rings inside another ring are its holes.

    Raises
    ------
    DecodeError
        If the program cuts no closed ring.
    """
    from . import rings_to_polygon

    rings: list[np.ndarray] = []
    cur: list[tuple[float, float]] = []
    x = y = 0.0
    on, power = False, 0.0

    def close() -> None:
        if len(cur) >= 4 and np.allclose(cur[0], cur[-1], atol=1e-3):
            ring = np.asarray(cur)
            if not any(len(r) == len(ring) and np.allclose(r, ring) for r in rings):
                rings.append(ring)
        cur.clear()

    for line in text.splitlines():
        code = re.sub(r"\([^)]*\)", "", line).upper()
        words = dict((w, float(v)) for w, v in _WORD.findall(code))
        if "M" in words:
            on = words["M"] in (3.0, 4.0)
        power = words.get("S", power)
        nx, ny = words.get("X", x), words.get("Y", y)
        if words.get("G") == 0.0:
            close()
            cur.append((nx, ny))
        elif words.get("G") == 1.0 and on and power > 0 and (nx, ny) != (x, y):
            if not cur:
                cur.append((x, y))
            cur.append((nx, ny))
        x, y = nx, ny
    close()
    if not rings:
        raise DecodeError("cut.gcode cuts no closed ring.", "Measure a cut program written by this project's export.")
    return rings_to_polygon(rings)


def float_areas(penetrations: np.ndarray, stitch_xy: np.ndarray, stitch_area: np.ndarray) -> np.ndarray:
    """(p - 1,) int64: the lacing area of each float between consecutive penetrations.

    Parameters
    ----------
    penetrations : (p, 2) float
        The lacing penetrations, in order (route stitch points plus the
        stitch plan's holding stitches).
    stitch_xy : (s, 2) float
        The route's stitch points in the same frame, in order.
    stitch_area : (s,) int
        Area of the route's run from each stitch point to the next
        (``TRANSIT`` between areas).

    A penetration within ``MATCH_MM`` of the next route stitch point is that
    stitch point; the floats after it take its run's area until the next one.
    """
    pen = np.asarray(penetrations, float).reshape(-1, 2)
    sxy = np.asarray(stitch_xy, float).reshape(-1, 2)
    out = np.full(max(len(pen) - 1, 0), TRANSIT, dtype=np.int64)
    j, cur = 0, TRANSIT
    for k in range(len(pen) - 1):
        while j < len(sxy) and np.hypot(*(pen[k] - sxy[j])) <= MATCH_MM:
            cur = int(stitch_area[j])
            j += 1
        out[k] = cur
    return out


def lacing_figures(
    penetrations: np.ndarray,
    sheet: sg.Polygon | sg.MultiPolygon,
    n_tunnels: int,
    float_area: np.ndarray | None = None,
    string_starts: np.ndarray | None = None,
) -> dict[str, Any]:
    """The figures of a lacing (module docstring) and where its string lies on the sheet.

    Parameters
    ----------
    penetrations : (p, 2) float
        The lacing penetrations, mm, in order.
    sheet : shapely Polygon or MultiPolygon
        Inside the cut contour, same frame.
    n_tunnels : int
    float_area : (p - 1,) int, optional
        Area of each float (:func:`float_areas`); without it every float is
        one of ``TRANSIT``.
    string_starts : (s - 1,) int, optional
        With several strings (``penetrations`` one string after another),
        the index of each later string's first penetration: the step from
        the string before is no thread and counts nowhere.

    Returns
    -------
    dict
        The figures, plus ``lacing_over_sheet_by_area`` (area to mm on the
        sheet, areas with any), ``transit_over_sheet_list`` (each transit
        float on the sheet: ``x_mm``, ``y_mm`` of the middle of its part on
        the sheet, ``over_sheet_mm``) and ``lacing_penetrations_in_sheet_list``
        (``x_mm``, ``y_mm`` of each penetration through the sheet).
    """
    pen = np.asarray(penetrations, float).reshape(-1, 2)
    n_float = max(len(pen) - 1, 0)
    area = np.full(n_float, TRANSIT, np.int64) if float_area is None else np.asarray(float_area, np.int64)
    if area.shape != (n_float,):
        raise ValueError(f"float_area has shape {area.shape}, expected ({n_float},)")
    seg = np.linalg.norm(np.diff(pen, axis=0), axis=1) if n_float else np.zeros(0)
    thread = np.ones(n_float, bool)
    thread[np.asarray([] if string_starts is None else string_starts, np.int64) - 1] = False
    seg = np.where(thread, seg, 0.0)
    total = float(seg.sum())
    if not sheet.is_valid:  # a contour whose boundary touches itself
        sheet = shapely.make_valid(sheet)
    shapely.prepare(sheet)
    on_sheet = np.zeros(n_float)
    parts = [None] * n_float
    if n_float:
        lines = shapely.linestrings(np.stack([pen[:-1], pen[1:]], axis=1))
        meets = np.flatnonzero(shapely.intersects(sheet, lines) & (seg > 1e-9))
        inter = shapely.intersection(lines[meets], sheet)
        on_sheet[meets] = shapely.length(inter)
        for k, g in zip(meets, inter, strict=True):
            parts[k] = g
    deep = sheet.buffer(-INSIDE_MM)
    in_sheet = shapely.contains_xy(deep, pen[:, 0], pen[:, 1]) if len(pen) else np.zeros(0, bool)
    cross = [c for c in (polyline_crossings(pen) if len(pen) >= 4 else []) if thread[c[0]] and thread[c[1]]]
    in_areas = sum(1 for i, j, _ in cross if area[i] != TRANSIT and area[i] == area[j])
    transit = (area == TRANSIT) & thread
    by_area: dict[str, float] = {}
    for a in np.unique(area[(~transit) & (on_sheet > 0)]):
        by_area[str(int(a))] = round(float(on_sheet[area == a].sum()), 3)
    places = []
    for k in np.flatnonzero(transit & (on_sheet > 0.05)):
        mid = parts[k].interpolate(0.5, normalized=True)
        places.append({"x_mm": round(mid.x, 3), "y_mm": round(mid.y, 3), "over_sheet_mm": round(float(on_sheet[k]), 3)})
    return {
        "lacing_string_mm": round(total, 3),
        "lacing_over_sheet_fraction": round(float(on_sheet.sum()) / total, 4) if total > 0 else 0.0,
        "lacing_crossings": len(cross),
        "lacing_crossings_in_areas": int(in_areas),
        "lacing_crossings_transit": len(cross) - int(in_areas),
        "transit_over_sheet_mm": round(float(on_sheet[transit].sum()), 3),
        "string_per_tunnel_mm": round(total / n_tunnels, 3) if n_tunnels else 0.0,
        "lacing_penetrations_in_sheet": int(in_sheet.sum()),
        "lacing_penetrations_in_sheet_list": [{"x_mm": round(float(x), 3), "y_mm": round(float(y), 3)} for x, y in pen[in_sheet]],
        "lacing_over_sheet_by_area": by_area,
        "transit_over_sheet_list": places,
    }


def string_figures(
    strings: list[np.ndarray], sheet: sg.Polygon | sg.MultiPolygon, centres: list[np.ndarray], closed_mm: np.ndarray
) -> list[dict[str, Any]]:
    """Per pull-up string, its figures read from the files: length, pull distance and tails.

    Parameters
    ----------
    strings : list of (p_i, 2) float
        Each string's penetrations (:func:`strings_from_exp`).
    sheet : shapely Polygon or MultiPolygon
        Inside the cut contour.
    centres : list of (t_i, 2) float
        Each string's tunnel centres, in lacing order, in the files' frame
        (from the route; the files place the tunnels but do not say which
        string runs through which).
    closed_mm : (s,) float
        Each string's length on the closed object between its first and
        last tunnel (from the route and the 3D merge points).

    Returns
    -------
    list of dict
        ``string`` (1, 2, ...), ``length_mm``; ``pull_distance_mm``: the
        string's length along the file's penetrations between the points
        nearest its first and last tunnel centre, less ``closed_mm``;
        ``tail_start_mm``, ``tail_end_mm``: the length from the string's
        first (last) penetration to there; ``tail_outside_mm``: how far the
        nearer of its two end penetrations lies outside the cut (negative
        inside); ``tails_over_sheet_mm``: length of both tails inside the cut.
    """
    if len(strings) != len(centres):
        raise ValueError(f"{len(strings)} strings in the file, {len(centres)} in the route")
    if not sheet.is_valid:
        sheet = shapely.make_valid(sheet)
    edge = sheet.boundary
    out = []
    for k, (pen, c) in enumerate(zip(strings, centres, strict=True)):
        line = sg.LineString(pen)
        a, b = sorted(line.project(sg.Point(*p)) for p in (c[0], c[-1]))
        ends = shapely.points(pen[[0, -1]])
        outside = shapely.distance(edge, ends) * np.where(shapely.contains(sheet, ends), -1.0, 1.0)
        tails = [shapely.ops.substring(line, 0.0, a), shapely.ops.substring(line, b, line.length)]
        out.append({
            "string": k + 1,
            "length_mm": round(line.length, 3),
            "pull_distance_mm": round(max(0.0, b - a - float(closed_mm[k])), 3),
            "tail_start_mm": round(a, 3),
            "tail_end_mm": round(line.length - b, 3),
            "tail_outside_mm": round(float(outside.min()), 3),
            "tails_over_sheet_mm": round(float(sum(t.intersection(sheet).length for t in tails)), 3),
        })
    return out


def figures_from_files(out_dir: str | Path, route: Any, shift_mm: np.ndarray, strings: Any = None) -> dict[str, Any]:
    """:func:`lacing_figures` of the ``design.exp`` and ``cut.gcode`` written in ``out_dir``.

    Parameters
    ----------
    out_dir : path
        The run folder.
    route : embroform.lacing.route.Route
        Gives the tunnel count and, through its stitch points moved by
        ``shift_mm``, the area of each float (:func:`float_areas`).
    shift_mm : (2,) float
        The export's recentring (``recentre_mm``).
    strings : embroform.lacing.strings.Strings, optional
        With it, ``strings_in_file`` (strings read from the file) and
        ``string_figures`` (:func:`string_figures`) are added.
    """
    out = Path(out_dir)
    parts = strings_from_exp((out / "design.exp").read_bytes())
    pen = np.vstack(parts)
    starts = np.cumsum([len(p) for p in parts])[:-1]
    sheet = cut_from_gcode((out / "cut.gcode").read_text(encoding="ascii"))
    shift = np.asarray(shift_mm, float).reshape(1, 2)
    mask = np.asarray(route.lacing_stitch, bool)
    stitch_xy = np.asarray(route.lacing_xy)[mask] + shift
    areas = float_areas(pen, stitch_xy, np.asarray(route.lacing_area)[mask])
    figures = lacing_figures(pen, sheet, route.n_tunnels, areas, starts)
    if strings is not None:
        from ..lacing.route import string_parts

        tunnel = np.asarray(route.lacing_tunnel)
        centres = [np.asarray(route.lacing_xy)[part[tunnel[part] >= 0]] + shift for part in string_parts(route)]
        figures["strings_in_file"] = len(parts)
        figures["string_figures"] = string_figures(parts, sheet, centres, np.asarray(strings.closed_mm))
    return figures
