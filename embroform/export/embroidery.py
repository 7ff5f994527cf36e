"""Embroidery machine files from a stitch plan, each one checked by reading it back.

pyembroidery encodes; this module decides which formats can carry the design
and proves each file with the project's own decoder (:mod:`.decode`) before
anyone writes it to disk. Limits of each format for this design's lacing:

======  ============  ===========================================================
format  max move      long lacing floats
======  ============  ===========================================================
EXP     12.7 mm       kept: a float becomes jump records (0x80 0x04) ending in one
                      stitch; EXP machines (Bernina, Melco) do not trim on jumps.
DST     12.1 mm       kept only up to 2 jump records in a row (floats up to 36.3
                      mm per axis): Tajima machines and readers take 3 or more
                      jumps in a row as a trim. Longer floats: refused.
JEF     12.7 mm       kept only without jumps (floats up to 12.7 mm per axis):
                      JEF readers (pyembroidery: any jump run over 3 mm) insert
                      trims and Janome machines may cut jumps. Longer: refused.
PES     204.7 mm      refused: pyembroidery's PEC encoder writes a float as one
                      long stitch and every later jump as a trim-jump (flag
                      0x20), which Brother machines cut; no project decoder.
VP3     25.5 mm stitch refused: no jump records (a long move is one long-stitch
                      record); not verifiable by a project decoder.
======  ============  ===========================================================

Never used, because each silently corrupts a float: the long-stitch
contingency ``CONTINGENCY_LONG_STITCH_NONE``, ``encode=False``, a raised
``max_stitch`` (the writers truncate with ``dx & 0xFF``), and pyembroidery's
tie-on/tie-off contingencies (they put penetrations inside a float).
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pyembroidery
from pyembroidery import EmbPattern, EmbThread

from ..params import Hoop
from ..stitches import StitchKind, StitchPlan, lacing_float_ends
from .decode import Decoded, decode_dst, decode_exp, decode_jef
from .errors import FormatRefused, VerificationError
from .laser import check_in_hoop

CENTRE_TOLERANCE_MM = 0.5
"""The design's bounding box centre may be this far from the hoop centre."""

_TO_PYEMB = {
    StitchKind.STITCH: pyembroidery.STITCH,
    StitchKind.JUMP: pyembroidery.JUMP,
    StitchKind.TRIM: pyembroidery.TRIM,
    StitchKind.COLOR_CHANGE: pyembroidery.COLOR_CHANGE,
}

# The encoder settings every file is written with (the defaults, made explicit).
ENCODER_SETTINGS = {
    "tie_on": pyembroidery.CONTINGENCY_TIE_ON_NONE,
    "tie_off": pyembroidery.CONTINGENCY_TIE_OFF_NONE,
    "long_stitch_contingency": pyembroidery.CONTINGENCY_LONG_STITCH_JUMP_NEEDLE,
}


@dataclass(frozen=True)
class FormatSpec:
    """What a format can carry.

    Attributes
    ----------
    name : str
        File extension without the dot.
    writer : module
        pyembroidery writer module.
    max_move_units : int
        Largest move per record, 0.1 mm (per axis).
    trim_jump_run : int or None
        Machines read this many jump records in a row as a trim.
    trim_jump_units : int or None
        Machines trim at a jump run longer than this, 0.1 mm (per axis).
    decoder : callable or None
        The project's decoder; ``None`` means the format is always refused.
    floats : str
        How the format carries a long float (for messages and docs).
    """

    name: str
    writer: object
    max_move_units: int
    trim_jump_run: int | None
    trim_jump_units: int | None
    decoder: Callable[[bytes], Decoded] | None
    floats: str


FORMATS: dict[str, FormatSpec] = {
    "exp": FormatSpec(
        "exp", pyembroidery.ExpWriter, 127, None, None, decode_exp,
        "a long float becomes jump records ending in one stitch; EXP machines do not trim on jumps",
    ),
    "dst": FormatSpec(
        "dst", pyembroidery.DstWriter, 121, 3, None, decode_dst,
        "DST machines and readers take 3 or more jump records in a row as a trim, so a float may "
        "need at most 2 jumps (36.3 mm per axis)",
    ),
    "jef": FormatSpec(
        "jef", pyembroidery.JefWriter, 127, None, 30, decode_jef,
        "JEF readers insert a trim at a jump run longer than 3 mm and Janome machines may cut jumps, so a float must fit in one "
        "record (12.7 mm per axis)",
    ),
    "pes": FormatSpec(
        "pes", pyembroidery.PesWriter, 2047, None, 0, None,
        "pyembroidery's PEC encoder writes a float as one long stitch and every later jump as a "
        "trim-jump that Brother machines cut, and this project has no PES decoder to verify the file",
    ),
    "vp3": FormatSpec(
        "vp3", pyembroidery.Vp3Writer, 255, None, None, None,
        "VP3 has no jump records (a long move is one long-stitch record), and this project has no "
        "VP3 decoder to verify the file",
    ),
}  # fmt: skip
EMBROIDERY_FORMATS: tuple[str, ...] = tuple(FORMATS)


def plan_units(plan: StitchPlan) -> np.ndarray:
    """(n, 2) int64: the plan's positions in 0.1 mm (y up), as the files carry them."""
    return np.rint(plan.xy * 10.0).astype(np.int64)


def _thread(hex_colour: str, name: str) -> EmbThread:
    t = EmbThread()
    t.set_hex_color(hex_colour)
    t.description = name
    t.catalog_number = ""
    t.chart = "EmbroForm"
    return t


def to_pattern(plan: StitchPlan, name: str = "EMBROFORM") -> EmbPattern:
    """The plan as a pyembroidery pattern (absolute records, 0.1 mm, y down)."""
    pat = EmbPattern()
    pat.extras["name"] = name
    for colour, name in zip(plan.colours, plan.colour_names, strict=True):
        pat.add_thread(_thread(colour, name))
    units = plan_units(plan)
    for (x, y), kind in zip(units.tolist(), plan.kinds.tolist(), strict=True):
        if kind == StitchKind.END:
            pat.add_command(pyembroidery.END)
        else:
            pat.add_stitch_absolute(_TO_PYEMB[StitchKind(kind)], x, -y)
    return pat


JEF_DATE = "20260101000000"
"""JEF headers carry a date; a fixed one keeps the files byte-reproducible."""


def _encode(writer: object, pattern: EmbPattern) -> bytes:
    buf = io.BytesIO()
    settings = dict(ENCODER_SETTINGS)
    if writer is pyembroidery.JefWriter:
        settings["date"] = JEF_DATE
    EmbPattern.write_embroidery(writer, pattern, buf, settings)
    return buf.getvalue()


def lacing_float_jumps(plan: StitchPlan, max_move_units: int) -> np.ndarray:
    """(f,) int64: jump records each lacing float needs at ``max_move_units`` (moves between strings are no float)."""
    units = plan_units(plan)
    k = lacing_float_ends(plan.kinds, plan.block_starts)
    steps = np.abs(units[k] - units[k - 1]).max(axis=1) if len(k) else np.zeros(0, np.int64)
    return np.maximum(np.ceil(steps / max_move_units).astype(np.int64) - 1, 0)


def string_starts(plan: StitchPlan) -> np.ndarray:
    """(s - 1,) int64: for each string after the first, the index of its first lacing penetration.

    A plan's lacing block has a trim only where one string ends and the next begins.
    """
    b1 = int(plan.block_starts[1])
    kinds = plan.kinds[:b1]
    before = np.cumsum(kinds == StitchKind.STITCH)
    return before[np.flatnonzero(kinds == StitchKind.TRIM)].astype(np.int64)


def refusal(spec: FormatSpec, plan: StitchPlan) -> str | None:
    """Why ``spec`` cannot carry this plan's lacing, or ``None`` if it can."""
    if spec.decoder is None:
        return f"{spec.name.upper()} is not written for EmbroForm designs: {spec.floats}."
    jumps = lacing_float_jumps(plan, spec.max_move_units)
    longest = plan.figures.get("longest_float_mm", 0.0)
    if spec.trim_jump_run is not None and len(jumps) and jumps.max() >= spec.trim_jump_run:
        return (
            f"{spec.name.upper()} would cut the lacing: its longest float ({longest:.1f} mm) needs "
            f"{int(jumps.max())} jump records in a row, and {spec.floats}."
        )
    if spec.trim_jump_units is not None and len(jumps) and jumps.max() > 0:
        return (
            f"{spec.name.upper()} would cut the lacing: {int((jumps > 0).sum())} floats (the longest "
            f"{longest:.1f} mm) need jump records, and {spec.floats}."
        )
    return None


def _jump_runs(
    kinds: np.ndarray, deltas: np.ndarray, lo: int, hi: int
) -> list[tuple[int, int, int]]:
    """Runs of consecutive jumps inside records ``lo..hi``: (start, count, max axis travel)."""
    runs = []
    i = lo
    while i < hi:
        if kinds[i] == StitchKind.JUMP:
            j = i
            while j < hi and kinds[j] == StitchKind.JUMP:
                j += 1
            travel = np.abs(deltas[i:j].sum(axis=0)).max()
            runs.append((i, j - i, int(travel)))
            i = j
        else:
            i += 1
    return runs


def verify(decoded: Decoded, plan: StitchPlan, spec: FormatSpec, hoop: Hoop) -> dict[str, float]:
    """Check a decoded file against the plan; return the file's own figures.

    Checks: every delta within the format's limit; the penetrations exactly
    where the plan puts them (0.1 mm grid, same order); exactly one colour
    change, between the lacing and the tunnels; no trim, stated or implied
    (a jump run the machine reads as a trim), inside a lacing string, and one
    between two strings (:func:`_lacing_cut_problems`); every position inside the hoop; the design's bounding
    box centred on the hoop centre.

    Raises
    ------
    VerificationError
        Listing every failed check.
    """
    problems: list[str] = []
    k, d, xy = decoded.kinds, decoded.deltas, decoded.xy
    moving = np.isin(k, (StitchKind.STITCH, StitchKind.JUMP))
    over = (
        np.abs(d[moving]).max(axis=1) > spec.max_move_units if moving.any() else np.zeros(0, bool)
    )
    if over.any():
        problems.append(f"{int(over.sum())} records move more than {spec.max_move_units / 10} mm")
    want = plan_units(plan)[plan.kinds == StitchKind.STITCH]
    got = decoded.penetrations()
    if got.shape != want.shape:
        problems.append(f"{len(got)} penetrations in the file, {len(want)} in the plan")
    elif not np.array_equal(got, want):
        bad = int(np.flatnonzero(np.any(got != want, axis=1))[0])
        problems.append(
            f"penetration {bad} is at {got[bad].tolist()} (0.1 mm), the plan has {want[bad].tolist()}"
        )
    ccs = np.flatnonzero(k == StitchKind.COLOR_CHANGE)
    n_lace = int((plan.kinds[: plan.block_starts[1]] == StitchKind.STITCH).sum())
    st_idx = np.flatnonzero(k == StitchKind.STITCH)
    if len(ccs) != 1:
        problems.append(f"{len(ccs)} colour changes, expected exactly one")
    elif len(st_idx) > n_lace and not (st_idx[n_lace - 1] < ccs[0] < st_idx[n_lace]):
        problems.append("the colour change is not between the lacing and the tunnels")
    if n_lace >= 2 and len(st_idx) >= n_lace:
        problems += _lacing_cut_problems(k, d, st_idx[:n_lace], string_starts(plan), spec)
    pos = xy[moving]
    half = np.array([hoop.width_mm, hoop.height_mm]) * 5.0
    if len(pos) and np.any(np.abs(pos) > half):
        problems.append(f"positions outside the {hoop.width_mm:g} x {hoop.height_mm:g} mm hoop")
    if len(pos):
        centre = (pos.min(axis=0) + pos.max(axis=0)) / 20.0
        if float(np.hypot(*centre)) > CENTRE_TOLERANCE_MM:
            problems.append(
                f"the design's centre is {centre.round(2).tolist()} mm from the hoop centre"
            )
    if decoded.format == "dst" and len(pos):
        problems += _dst_header_problems(decoded.header, pos)
    if problems:
        raise VerificationError(
            f"The {spec.name.upper()} file read back does not match the stitch plan: "
            + "; ".join(problems)
            + ".",
            "The file was not written. This is a defect of the export; report it with the design.",
        )
    return file_figures(decoded, spec)


def _lacing_cut_problems(
    k: np.ndarray, d: np.ndarray, lace_idx: np.ndarray, starts: np.ndarray, spec: FormatSpec
) -> list[str]:
    """Trims, stated or implied, inside a string of the lacing, and string ends without their trim.

    Between two consecutive lacing penetrations of one string there must be
    no trim record and no jump run the format's machines read as a trim;
    between the last penetration of a string and the first of the next
    (``starts``: index of that first penetration) there must be a trim.
    """
    problems = []
    between = set(starts.tolist())
    for m in range(1, len(lace_idx)):
        lo, hi = int(lace_idx[m - 1]), int(lace_idx[m])
        trims = int((k[lo:hi] == StitchKind.TRIM).sum())
        implied = [
            (start, count, travel) for start, count, travel in _jump_runs(k, d, lo, hi)
            if (spec.trim_jump_run is not None and count >= spec.trim_jump_run)
            or (spec.trim_jump_units is not None and travel > spec.trim_jump_units)
        ]
        if m in between:
            if not trims and not implied:
                problems.append(f"no trim between two strings before lacing penetration {m}")
            continue
        if trims:
            problems.append(f"{trims} trims inside a lacing string before lacing penetration {m}")
        for start, count, travel in implied:
            problems.append(
                f"a jump run of {count} records ({travel / 10:.1f} mm) at record {start} inside the lacing (read as a trim)"
            )
    return problems


def _dst_header_problems(header: dict, pos: np.ndarray) -> list[str]:
    """The DST header's colour count and extents against the decoded records.

    The extents are compared per axis as unordered pairs, because writers
    disagree on which of ``+Y``/``-Y`` is up; for a centred design they agree.
    """
    out = []
    if header.get("CO", "").strip() != "1":
        out.append(f"the DST header counts {header.get('CO')!r} colour changes, expected 1")
    try:
        ext = {k: abs(int(header[k])) for k in ("+X", "-X", "+Y", "-Y")}
    except (KeyError, ValueError):
        return [*out, "the DST header lacks its extents"]
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    for axis, (a, b) in enumerate((("+X", "-X"), ("+Y", "-Y"))):
        want = sorted((int(hi[axis]), int(-lo[axis])))
        if np.abs(np.subtract(sorted((ext[a], ext[b])), want)).max() > 5:
            out.append(
                f"the DST header extents {a}/{b} = {ext[a]}/{ext[b]} do not match the records"
            )
    return out


def file_figures(decoded: Decoded, spec: FormatSpec) -> dict[str, float]:
    """Counts of a decoded file: ``stitches``, ``jumps``, ``trims``, ``colour_changes``.

    ``trims`` counts trim records plus the jump runs the format's machines
    read as trims (DST: 3 or more jumps in a row; JEF: a run over 3 mm).
    """
    implied = 0
    for _, count, travel in _jump_runs(decoded.kinds, decoded.deltas, 0, len(decoded.kinds)):
        if spec.trim_jump_run is not None and count >= spec.trim_jump_run:
            implied += 1
        elif spec.trim_jump_units is not None and travel > spec.trim_jump_units:
            implied += 1
    return {
        "stitches": decoded.count(StitchKind.STITCH),
        "jumps": decoded.count(StitchKind.JUMP),
        "trims": decoded.count(StitchKind.TRIM) + implied,
        "colour_changes": decoded.count(StitchKind.COLOR_CHANGE),
    }


def encode_verified(plan: StitchPlan, name: str, hoop: Hoop) -> tuple[bytes, dict[str, float]]:
    """Encode the plan in format ``name`` and prove the bytes with the decoder.

    Returns
    -------
    data : bytes
    figures : dict
        The file's own counts (see :func:`file_figures`).

    Raises
    ------
    FormatRefused
        If the format cannot carry this design's lacing (see the module table).
    VerificationError
        If the encoded bytes, decoded, do not match the plan.
    """
    spec = FORMATS[name]
    check_fits_hoop(plan, hoop)
    why = refusal(spec, plan)
    if why is not None:
        raise FormatRefused(why, "Use design.exp (EXP keeps long floats as jumps without trims).")
    data = _encode(spec.writer, to_pattern(plan))
    figures = verify(spec.decoder(data), plan, spec, hoop)
    return data, figures


def check_fits_hoop(plan: StitchPlan, hoop: Hoop) -> None:
    """Refuse a plan with a needle position outside the hoop's field (centred on (0, 0)).

    Raises
    ------
    ExportError
    """
    moving = np.isin(plan.kinds, (StitchKind.STITCH, StitchKind.JUMP))
    check_in_hoop(plan.xy[moving], hoop, "embroidery (lacing and tunnels)")


def inf_bytes(plan: StitchPlan) -> bytes:
    """The Bernina/Melco INF colour file for ``design.exp`` (one record per block)."""
    return _encode(pyembroidery.InfWriter, to_pattern(plan))


def check_inf(data: bytes, plan: StitchPlan) -> None:
    """Read the INF colour list back: one RGB record per colour block, in order.

    Layout (big-endian): version 1, 8, the records' byte length, the colour
    count; per record: its length, index, R, G, B, needle, name, 0, chart, 0.
    """
    count = int.from_bytes(data[12:16], "big")
    if count != len(plan.colours):
        raise VerificationError(
            f"The INF file lists {count} colours, the plan has {len(plan.colours)}."
        )
    i = 16
    for n, colour in enumerate(plan.colours):
        length = int.from_bytes(data[i : i + 2], "big")
        rgb = "#" + data[i + 4 : i + 7].hex()
        if rgb != colour.lower():
            raise VerificationError(f"INF colour {n} is {rgb}, the plan has {colour}.")
        i += length
    if i != len(data):
        raise VerificationError(
            f"The INF file has {len(data) - i} bytes after its last colour record."
        )


def float_limit_mm(spec: FormatSpec) -> float:
    """Longest float per axis the format keeps without cutting the lacing, mm."""
    if spec.decoder is None:
        return 0.0
    if spec.trim_jump_run is not None:
        return spec.trim_jump_run * spec.max_move_units / 10.0
    if spec.trim_jump_units is not None:
        return spec.max_move_units / 10.0
    return math.inf
