"""G-code for GRBL 1.1 lasers: cut the contour, engrave the calibration cross, frame.

All three programs work in the hoop frame: X0 Y0 is the hoop centre, which is
also the embroidery design's origin, so the cut patch, the engraved centre
cross and the stitches register (the operator sets the work origin once,
with the frame program, and keeps the material in place for cut and engrave).

Assumptions stated in every program's header: GRBL 1.1 in laser mode
(``$32=1``), spindle maximum ``$30`` = ``s_max`` (default 1000), so a power of
``p`` percent is ``S = round(p / 100 * s_max)``. Power uses ``M4`` (dynamic:
the power follows the actual speed, so corners do not burn). Every travel is
``G0`` after ``M5 S0`` and every program ends with ``M5`` then ``M2``. Only
words GRBL 1.1 accepts are written (``G0 G1 G21 G90 G94 M2 M4 M5 F S X Y`` and
parenthesised comments of plain ASCII) and no line reaches GRBL's 80-byte
line buffer.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import numpy as np
import shapely.geometry as sg

from ..params import Hoop, LaserSetting, Material
from .errors import ExportError

GRBL_LINE_BYTES = 80
"""GRBL 1.1's line buffer, including the line end."""
FRAME_FEED_MM_MIN = 3000.0
ALLOWED_G = {"0", "1", "21", "90", "94"}
ALLOWED_M = {"2", "4", "5"}


def contour_rings(contour: np.ndarray | sg.Polygon | sg.MultiPolygon) -> list[np.ndarray]:
    """Closed rings of the cut contour, holes first (inside first), then outlines.

    Parameters
    ----------
    contour : (n, 2) float, shapely Polygon or MultiPolygon
        mm, hoop frame.

    Returns
    -------
    list of (k, 2) float64
        Each ring closed (first point repeated at the end).
    """
    if isinstance(contour, sg.MultiPolygon):
        polys = list(contour.geoms)
    elif isinstance(contour, sg.Polygon):
        polys = [contour]
    else:
        a = np.asarray(contour, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or len(a) < 3 or not np.all(np.isfinite(a)):
            raise ExportError(
                f"The cut contour must be an (n, 2) array of n >= 3 finite points, got shape {a.shape}."
            )
        polys = [sg.Polygon(a)]
    holes: list[np.ndarray] = []
    outers: list[np.ndarray] = []
    for p in polys:
        if p.is_empty:
            continue
        holes.extend(np.asarray(r.coords, dtype=np.float64)[:, :2] for r in p.interiors)
        outers.append(np.asarray(p.exterior.coords, dtype=np.float64)[:, :2])
    if not outers:
        raise ExportError("The cut contour is empty.")
    return holes + outers


def calibration_lines(half_w: float, half_h: float) -> list[np.ndarray]:
    """The calibration rectangle and its two centre lines crossing at (0, 0).

    Returns
    -------
    list of (k, 2) float64
        The closed rectangle, the horizontal and the vertical centre line.
    """
    rect = np.array(
        [
            [-half_w, -half_h],
            [half_w, -half_h],
            [half_w, half_h],
            [-half_w, half_h],
            [-half_w, -half_h],
        ]
    )
    return [
        rect,
        np.array([[-half_w, 0.0], [half_w, 0.0]]),
        np.array([[0.0, -half_h], [0.0, half_h]]),
    ]


def symmetric_extent(*point_sets: Iterable[np.ndarray]) -> tuple[float, float]:
    """Half width and half height of the smallest origin-centred box holding the points."""
    hx = hy = 0.0
    for pts in point_sets:
        for a in pts:
            a = np.asarray(a, float).reshape(-1, 2)
            hx = max(hx, float(np.abs(a[:, 0]).max()))
            hy = max(hy, float(np.abs(a[:, 1]).max()))
    return hx, hy


def s_value(power_pct: float, s_max: int) -> int:
    """GRBL ``S`` for a power in percent of ``$30``."""
    if not 0.0 <= power_pct <= 100.0:
        raise ExportError(f"Laser power {power_pct} % is outside 0..100 %.")
    return int(round(power_pct / 100.0 * s_max))


def _num(v: float) -> str:
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _ascii_comment(text: str) -> str:
    clean = re.sub(r"[^ -~]", "?", text).replace("(", "[").replace(")", "]")
    return f"({clean[: GRBL_LINE_BYTES - 4]})"


def _header(title: str, s_max: int, lines: Sequence[str]) -> list[str]:
    out = [
        _ascii_comment(f"EmbroForm {title}"),
        _ascii_comment(f"GRBL 1.1, laser mode $32=1 assumed, $30={s_max}"),
        _ascii_comment("X0 Y0 = hoop centre = embroidery origin, mm"),
    ]
    out += [_ascii_comment(t) for t in lines]
    return out + ["G21 G90 G94", "M5 S0"]


def _paths(paths: Sequence[np.ndarray], setting: LaserSetting, s_max: int) -> list[str]:
    s = s_value(setting.power_pct, s_max)
    out: list[str] = []
    for p in range(setting.passes):
        out.append(_ascii_comment(f"pass {p + 1} of {setting.passes}"))
        for path in paths:
            path = np.asarray(path, float)
            out += ["M5 S0", f"G0 X{_num(path[0, 0])} Y{_num(path[0, 1])}", f"M4 S{s}"]
            feed = f" F{_num(setting.speed_mm_min)}"
            for x, y in path[1:]:
                out.append(f"G1 X{_num(x)} Y{_num(y)}{feed}")
                feed = ""
    return out


def laser_minutes(paths: Sequence[np.ndarray], setting: LaserSetting) -> float:
    """Time the laser spends on ``paths`` (mm) at the setting's feed, every pass (moves between
    paths and acceleration not counted: a lower bound close to the real time for long cuts)."""
    length = sum(float(np.hypot(*np.diff(np.asarray(p, float), axis=0).T).sum()) for p in paths)
    return length * setting.passes / setting.speed_mm_min


def _footer() -> list[str]:
    return ["M5 S0", "G0 X0 Y0", "M5", "M2"]


def check_in_hoop(points: np.ndarray, hoop: Hoop, what: str) -> None:
    """Refuse points (n, 2) mm outside the hoop field centred on (0, 0).

    Raises
    ------
    ExportError
    """
    pts = np.asarray(points, float).reshape(-1, 2)
    (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    hw, hh = hoop.width_mm / 2, hoop.height_mm / 2
    if x0 < -hw or x1 > hw or y0 < -hh or y1 > hh:
        raise ExportError(
            f"The {what} reaches x {x0:.1f}..{x1:.1f} mm, y {y0:.1f}..{y1:.1f} mm from the hoop centre, "
            f"outside the {hoop.width_mm:g} x {hoop.height_mm:g} mm field of the {hoop.name} hoop.",
            "Choose a larger hoop or a smaller object size.",
        )


def _join(lines: list[str]) -> str:
    text = "\n".join(lines) + "\n"
    check_gcode(text)
    return text


def cut_program(contour, material: Material, *, hoop: Hoop | None = None, s_max: int = 1000) -> str:
    """``cut.gcode``: the contour cut with the material's cut setting.

    Parameters
    ----------
    contour : (n, 2) float, shapely Polygon or MultiPolygon
        mm, hoop frame.
    material : Material
    hoop : Hoop, optional
        If given, a contour outside its field is refused.
    s_max : int
        The machine's ``$30``.
    """
    rings = contour_rings(contour)
    if hoop is not None:
        check_in_hoop(np.vstack(rings), hoop, "cut contour")
    c = material.cut
    head = _header(
        f"laser cut: {material.name} {material.thickness_mm:g} mm",
        s_max,
        [
            f"cut {c.power_pct:g}% = S{s_value(c.power_pct, s_max)}, {c.speed_mm_min:g} mm/min, {c.passes} pass{'es' if c.passes != 1 else ''}"
        ],
    )
    return _join(head + _paths(rings, c, s_max) + _footer())


def engrave_program(
    half_extent: tuple[float, float], material: Material, *, s_max: int = 1000
) -> str:
    """``engrave.gcode``: calibration rectangle and centre cross on the stabiliser.

    Parameters
    ----------
    half_extent : (float, float)
        Half width and half height of the rectangle, mm (centred on the origin).
    """
    e = material.engrave
    head = _header(
        "engrave calibration rectangle + centre cross on the stabiliser",
        s_max,
        [
            f"engrave {e.power_pct:g}% = S{s_value(e.power_pct, s_max)}, {e.speed_mm_min:g} mm/min",
            f"print-driver lasers: {e.power_pct:g}% power, {e.speed_pct:g}% speed, {e.frequency_hz:g} Hz",
        ],
    )
    return _join(head + _paths(calibration_lines(*half_extent), e, s_max) + _footer())


def frame_program(contour, hoop: Hoop, *, s_max: int = 1000) -> str:
    """``frame.gcode``: trace the contour's bounding box at zero power, then park at X0 Y0.

    Use it to place the material and set the work origin before cutting.
    """
    rings = contour_rings(contour)
    pts = np.vstack(rings)
    check_in_hoop(pts, hoop, "cut contour")
    (x0, y0), (x1, y1) = pts.min(axis=0), pts.max(axis=0)
    box = [(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]
    lines = _header("frame: bounding box of the cut at zero power (laser off)", s_max, [])
    lines += [f"G0 X{_num(x0)} Y{_num(y0)}"]
    feed = f" F{_num(FRAME_FEED_MM_MIN)}"
    for x, y in box[1:]:
        lines.append(f"G1 X{_num(x)} Y{_num(y)} S0{feed}")
        feed = ""
    return _join(lines + _footer())


_WORD = re.compile(r"([A-Z])(-?\d+(?:\.\d+)?)")


def check_gcode(text: str) -> None:
    """Check a program against what GRBL 1.1 accepts and the laser-safety rules.

    Every line shorter than GRBL's 80-byte buffer (with its line end), plain
    ASCII; only the words listed in the module docstring; no word repeated
    on a line; every ``G0`` with the laser off (``M5`` or ``S0`` in force);
    the program ends with ``M5`` then ``M2``.

    Raises
    ------
    ExportError
    """
    laser_on = False
    s = 0
    lines = text.splitlines()
    for n, raw in enumerate(lines, 1):
        if len(raw.encode("ascii", errors="replace")) + 1 >= GRBL_LINE_BYTES or not raw.isascii():
            raise ExportError(f"G-code line {n} is too long or not ASCII: {raw[:40]!r}.")
        code = re.sub(r"\([^()]*\)", "", raw).replace(" ", "")
        if "(" in code or ")" in code or ";" in code:
            raise ExportError(f"G-code line {n} has a malformed comment: {raw!r}.")
        words = _WORD.findall(code)
        if "".join(a + b for a, b in words) != code:
            raise ExportError(f"G-code line {n} has text GRBL does not parse: {raw!r}.")
        letters = [a for a, _ in words if a not in "GM"]
        if len(set(letters)) != len(letters):
            raise ExportError(f"G-code line {n} repeats a word: {raw!r}.")
        motion = None
        for letter, value in words:
            if letter == "G":
                if value not in ALLOWED_G:
                    raise ExportError(
                        f"G-code line {n}: G{value} is not used by EmbroForm programs."
                    )
                if value in ("0", "1"):
                    motion = value
            elif letter == "M":
                if value not in ALLOWED_M:
                    raise ExportError(
                        f"G-code line {n}: M{value} is not used by EmbroForm programs."
                    )
                laser_on = value == "4"
            elif letter == "S":
                s = int(float(value))
            elif letter not in "XYF":
                raise ExportError(
                    f"G-code line {n}: word {letter} is not used by EmbroForm programs."
                )
        if motion == "0" and laser_on and s > 0:
            raise ExportError(f"G-code line {n} travels (G0) with the laser on: {raw!r}.")
    if lines[-2:] != ["M5", "M2"]:
        raise ExportError("A G-code program must end with M5 then M2.")
