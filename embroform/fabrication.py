"""The fabrication steps (paper section 5.2): the one catalogue every part reads.

A job is computed, then made by hand and machine in the order of
:data:`STEPS`. Each :class:`FabricationStep` says what it is (its name, kind
and machine), which of the export's files it uses, and what the person at the
machine must do, written for them: the job database's step machine, the
operator instructions, ``report.pdf`` and the dashboard all take their steps
and texts from here, so a step added here appears everywhere.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from .params import Hoop, LaserSetting, Material

TAIL_MM = 100.0
"""Length of each tail of a pull-up string, to grip it by (the colour stop's 10 cm)."""

COLOUR_STOP_INSTRUCTION = (
    "Colour stop after the lacing: cut the lacing top thread by hand, leaving a "
    "tail of at least 10 cm (it is the pull string; do not let the machine trim "
    "it). Change the top thread to the tunnel thread. Change the bobbin: take out "
    "the removable (or water-soluble) lacing bobbin and put in a bobbin of normal "
    "thread for the tunnels. Then continue."
)
"""What the operator does at the embroidery file's colour stop (also the machine's stop text)."""


class StepKind(StrEnum):
    """How a step is carried out."""

    COMPUTE = "compute"
    """The pipeline, in a worker; may run more than once (its outputs are idempotent)."""
    MACHINE = "machine"
    """Sent to a machine; runs at most once."""
    MANUAL = "manual"
    """Done by the operator's hands; runs at most once."""


@dataclass(frozen=True)
class StepContext:
    """What a step's texts are written from: the job's material, hoop, colour stop and pull-up strings."""

    material: Material
    hoop: Hoop
    colour_stop: str = COLOUR_STOP_INSTRUCTION
    strings: tuple[str, ...] = ()
    """With several pull-up strings, one line per string in pull order (:func:`string_lines`); empty for one."""


def string_lines(string_list: Any) -> tuple[str, ...]:
    """Each pull-up string in pull order, with where its two tails are, from ``metrics.json``'s ``string_list``.

    Empty for a lacing of one string (its tails are the colour stop's and the start's).
    """
    rows = list(string_list or ())
    if len(rows) < 2:
        return ()
    out = []
    for r in rows:
        tails = {t["end"]: t["where"] + (f" (the thread's end, leave {TAIL_MM / 10:g} cm by hand)" if t.get("by_hand") else "")
                 for t in r.get("tails", ())}
        areas = ", ".join(str(a) for a in r["areas"])
        out.append(f"string {r['string']} (lacing area{'s' if len(r['areas']) > 1 else ''} {areas}, "
                   f"{r['tunnels']} tunnels, about {r['pull_distance_mm'] / 10:.0f} cm to pull): tails at the "
                   f"{tails.get('start', '?')} and at the {tails.get('end', '?')}")
    return tuple(out)


@dataclass(frozen=True)
class StepTexts:
    """A step as the person at the machine reads it."""

    title: str
    summary: str
    checklist: tuple[str, ...]
    """What to do, in order, one action a line."""
    settings: tuple[tuple[str, str], ...]
    """The settings to use, as (label, value in words and units)."""

    def as_record(self) -> dict[str, Any]:
        """The texts as plain JSON values (``settings_text`` a list of [label, value])."""
        return {"title": self.title, "summary": self.summary, "checklist": list(self.checklist),
                "settings_text": [list(pair) for pair in self.settings]}


@dataclass(frozen=True)
class FabricationStep:
    """One step of making the object.

    Attributes
    ----------
    name : str
        Identifier (``laser_cut``): the step's and the job state's name.
    kind : StepKind
    device : str or None
        ``laser`` or ``embroidery`` for a machine step.
    title : str
    files : tuple of str
        Names of the export's files the step uses (those that were written).
    laser_setting : str or None
        ``cut`` or ``engrave``: the material's laser setting a laser step runs with.
    write : callable
        ``StepContext -> (summary, checklist, settings)`` for :meth:`texts`.
    """

    name: str
    kind: StepKind
    device: str | None
    title: str
    files: tuple[str, ...]
    laser_setting: str | None
    write: Callable[[StepContext], tuple[str, tuple[str, ...], tuple[tuple[str, str], ...]]]

    def texts(self, ctx: StepContext) -> StepTexts:
        """The step's operator texts for one job."""
        summary, checklist, settings = self.write(ctx)
        return StepTexts(self.title, summary, checklist, settings)


def laser_words(setting: LaserSetting) -> str:
    """A laser setting in words: ``30 % power, 100 % speed (1200 mm/min on G-code lasers), 500 Hz, 1 pass``."""
    passes = "1 pass" if setting.passes == 1 else f"{setting.passes} passes"
    return (f"{setting.power_pct:g} % power, {setting.speed_pct:g} % speed "
            f"({setting.speed_mm_min:g} mm/min on G-code lasers), {setting.frequency_hz:g} Hz, {passes}")


def material_words(material: Material) -> str:
    """``Felt (2 mm, 300 g/m²)``."""
    return f"{material.name} ({material.thickness_mm:g} mm, {material.weight_g_m2:g} g/m²)"


def _compute(ctx: StepContext):
    return ("The pipeline computes the pattern and writes the machine files.", (), ())


def _laser_cut(ctx: StepContext):
    m = ctx.material
    return (
        f"Cut the layout's contour from the {material_words(m)}.",
        (
            f"Lay a sheet of {m.name} flat on the laser bed, large enough to cover the layout.",
            "Trace the job's outline with the laser off (frame.gcode, or 'frame' on the dashboard) "
            "and check that the sheet covers it.",
            f"Cut with {laser_words(m.cut)}: cut.gcode, or laser.pdf page 1 at 100 % scale "
            "(no fit to page), or pattern.dxf.",
            "Do not move or take out the sheet after cutting: the stabiliser and the calibration "
            "cross go onto it where it lies.",
        ),
        (("Material", material_words(m)), ("Laser cut", laser_words(m.cut))),
    )


def _stabiliser(ctx: StepContext):
    return (
        "Stick the first layer of water-soluble stabiliser onto the cut sheet, in place.",
        (
            "Without moving the cut sheet, stick a layer of sticky water-soluble stabiliser "
            "directly onto it, covering the whole layout.",
            "Smooth it flat: no bubbles or folds over the cut lines.",
        ),
        (("Stabiliser", "sticky, water-soluble; layer 1 of 2, on top of the sheet"),),
    )


def _engrave(ctx: StepContext):
    e = ctx.material.engrave
    return (
        "Engrave the calibration rectangle and its centre cross onto the stabiliser, then "
        "sandwich the sheet with the second stabiliser layer.",
        (
            f"Engrave with {laser_words(e)} (engrave.gcode, or the black lines of laser.pdf), so "
            "that only the stabiliser is marked and the sheet underneath is not cut.",
            "Check that the sheet under the stabiliser is not cut through.",
            "Peel the excess sheet material (outside the cut contour) off the stabiliser.",
            "Stick a second layer of sticky water-soluble stabiliser underneath the cut sheet, "
            "sandwiching it.",
        ),
        (("Laser engrave", laser_words(e)),
         ("Stabiliser", "layer 2 of 2, beneath the sheet, after engraving")),
    )


def _embroider(ctx: StepContext):
    h = ctx.hoop
    hoop = f"{h.name} hoop ({h.width_mm:g} × {h.height_mm:g} mm)"
    return (
        f"Hoop the sandwich in the {hoop} and embroider the lacing (colour 1), then the tunnels (colour 2).",
        (
            "Check that the second stabiliser layer is beneath the sheet.",
            f"Hoop the sandwich in the {hoop}, layout centred.",
            "Align the machine's hoop centre with the engraved centre cross and its axes with the "
            "centre lines; set it as the design's origin.",
            "Thread the silk top thread for the lacing and the removable (or water-soluble) "
            "lacing bobbin.",
            "Set the machine to its lowest speed to limit drifting.",
            "Switch off the machine's automatic cutting of jump stitches and its securing "
            "stitches at jumps, so every lacing float stays one uncut thread.",
            "Embroider colour 1, the lacing (purple), from design.exp.",
            *((f"The lacing is {len(ctx.strings)} pull-up strings: the machine trims the thread at the end "
               "of each string's tail (the trims of the file, not jump-stitch cutting) and starts the next "
               "string at its tail.",) if ctx.strings else ()),
            f"At the colour stop: {ctx.colour_stop}",
            "Embroider colour 2, the tunnels (red).",
        ),
        (("Hoop", hoop), ("Speed", "the machine's lowest"),
         ("Jump-stitch cutting", "off (the lacing floats must stay uncut)"),
         ("Colour 1, lacing", "silk top thread; removable or water-soluble bobbin"),
         ("Colour 2, tunnels", "tunnel thread; normal bobbin")),
    )


def _wash(ctx: StepContext):
    return (
        "Wash out both stabiliser layers and the lacing bobbin thread, then pull the object up.",
        (
            "Take the work out of the hoop. Trim only the tunnel thread's connecting threads "
            "(red); never cut the lacing string (purple).",
            "Soak and rinse in lukewarm water until both stabiliser layers and the water-soluble "
            "lacing bobbin thread are gone (or cut the lacing bobbin thread once and pull it out).",
            "Dry flat.",
            *(_pull_lines(ctx.strings) or (
                "Pull the lacing string by its tail to form the object; pull long seams segment by segment.",)),
        ),
        (("Water", "lukewarm"),),
    )


def _pull_lines(strings: tuple[str, ...]) -> tuple[str, ...]:
    """The wash step's pull-up lines for several strings, one per string in pull order."""
    if not strings:
        return ()
    return (
        f"Pull up the object string by string, in this order; each string has a {TAIL_MM / 10:g} cm tail at "
        "both ends (purple, off the sheet; the report's lacing-route picture numbers each tail's end by its "
        "string): hold one tail and pull the other until that string's seams close.",
        *(f"{line[0].upper()}{line[1:]}." for line in strings),
    )


STEPS: tuple[FabricationStep, ...] = (
    FabricationStep("compute", StepKind.COMPUTE, None, "Compute the pattern", (), None, _compute),
    FabricationStep("laser_cut", StepKind.MACHINE, "laser", "Laser-cut the layout",
                    ("frame.gcode", "cut.gcode", "laser.pdf", "pattern.dxf", "pattern.svg"), "cut", _laser_cut),
    FabricationStep("stabiliser", StepKind.MANUAL, None, "First stabiliser layer", (), None, _stabiliser),
    FabricationStep("engrave", StepKind.MACHINE, "laser", "Engrave the calibration cross",
                    ("engrave.gcode", "laser.pdf"), "engrave", _engrave),
    FabricationStep("embroider", StepKind.MACHINE, "embroidery", "Embroider the lacing and the tunnels",
                    ("design.exp", "design.inf", "design.dst", "design.jef"), None, _embroider),
    FabricationStep("wash", StepKind.MANUAL, None, "Wash out and pull up", (), None, _wash),
)
"""Every step of a job, in order: the compute step, then the physical steps of paper 5.2."""


def physical_steps() -> tuple[FabricationStep, ...]:
    """The steps done at the machines and by hand, in order."""
    return tuple(s for s in STEPS if s.kind is not StepKind.COMPUTE)


def step(name: str) -> FabricationStep:
    """The step called ``name``; ``KeyError`` for an unknown name."""
    for s in STEPS:
        if s.name == name:
            return s
    raise KeyError(name)
