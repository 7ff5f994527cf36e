"""The operator's instructions for each physical step (paper section 5.2).

Every step row carries a dict ``{"title", "summary", "checklist", "settings",
"files"}`` built here from the job's material (the database's editable copy),
hoop and output files, so the dashboard and ``embroform job ID`` show exactly
what to do and with which settings.
"""

from __future__ import annotations

from typing import Any

from embroform.params import Hoop

from .states import StepName


def _laser(setting: dict[str, Any]) -> str:
    return (f"{setting['power_pct']:g} % power, {setting['speed_pct']:g} % speed "
            f"({setting['speed_mm_min']:g} mm/min on G-code lasers), "
            f"{setting['frequency_hz']:g} Hz, {setting['passes']} pass(es)")


def pick_files(files: list[dict[str, Any]], step: StepName) -> list[str]:
    """The job's output files an operator needs for ``step`` (paths relative to the data folder)."""
    def match(a: dict[str, Any], kinds: tuple[str, ...], words: tuple[str, ...] = ()) -> bool:
        name = a["path"].rsplit("/", 1)[-1].lower()
        return a["kind"] in kinds and (not words or any(w in name for w in words))

    if step == StepName.LASER_CUT:
        chosen = [a for a in files if match(a, ("pdf", "gcode", "dxf", "svg"), ("cut", "laser"))]
    elif step == StepName.ENGRAVE:
        chosen = [a for a in files if match(a, ("pdf", "gcode", "svg"), ("engrave", "grid", "calib"))]
    elif step == StepName.EMBROIDER:
        chosen = [a for a in files if match(a, ("embroidery",))]
    else:
        chosen = []
    return sorted({a["path"] for a in chosen})


def step_instructions(step: StepName, material: dict[str, Any], hoop: Hoop,
                      files: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """Instructions and settings for one physical step.

    Parameters
    ----------
    step : StepName
    material : dict
        A ``materials`` row (``cut`` and ``engrave`` as dicts).
    hoop : Hoop
    files : list of dict, optional
        The job's current ``artifacts`` rows.
    """
    out = _step_instructions(StepName(step), material, hoop, pick_files(files or [], StepName(step)))
    out["settings"]["material"] = {k: material[k] for k in (
        "key", "name", "thickness_mm", "weight_g_m2", "bending_rigidity_mN_m", "cut", "engrave")}
    return out


def _step_instructions(step: StepName, material: dict[str, Any], hoop: Hoop, chosen: list[str]) -> dict[str, Any]:
    mat = f"{material['name']} ({material['thickness_mm']:g} mm, {material['weight_g_m2']:g} g/m²)"
    if step == StepName.LASER_CUT:
        return {
            "title": "Laser-cut the layout",
            "summary": f"Cut the layout from {mat}.",
            "checklist": [
                f"Lay a sheet of {material['name']} flat on the laser bed; it must cover the layout.",
                f"Cut with {_laser(material['cut'])}.",
                "Do not move or take out the sheet after cutting: the stabiliser and the "
                "calibration grid go on in place.",
            ],
            "settings": {"cut": material["cut"]},
            "files": chosen,
        }
    if step == StepName.STABILISER:
        return {
            "title": "Stabiliser layers",
            "summary": "Two layers of sticky water-soluble stabiliser sandwich the cut sheet.",
            "checklist": [
                "Layer 1 (now, on top): without moving the cut sheet, stick a layer of sticky "
                "water-soluble stabiliser directly onto it, covering the whole layout.",
                "Layer 2 (after engraving, beneath): peel the excess sheet material off the "
                "stabiliser, then stick a second layer underneath the cut patch.",
            ],
            "settings": {"layers": [
                {"order": 1, "position": "top", "when": "after laser_cut, before engrave"},
                {"order": 2, "position": "beneath", "when": "after engrave and peeling the excess sheet, before embroider"},
            ]},
            "files": chosen,
        }
    if step == StepName.ENGRAVE:
        return {
            "title": "Engrave the calibration grid",
            "summary": "Engrave the grid and cross onto the stabiliser without cutting the sheet below.",
            "checklist": [
                f"Engrave with {_laser(material['engrave'])} (paper: 2 % power, 100 % speed, 500 Hz).",
                "Check that the sheet under the stabiliser is not cut through.",
                "Then peel off the excess sheet and apply stabiliser layer 2 beneath (see the stabiliser step).",
            ],
            "settings": {"engrave": material["engrave"]},
            "files": chosen,
        }
    if step == StepName.EMBROIDER:
        return {
            "title": "Embroider the lacing and the tunnels",
            "summary": f"Hoop the sandwich in the {hoop.name} hoop ({hoop.width_mm:g} × {hoop.height_mm:g} mm) and embroider.",
            "checklist": [
                "Check that stabiliser layer 2 is beneath the patch.",
                f"Hoop the sandwich in the {hoop.name} hoop, layout centred.",
                "Calibrate: move the needle onto the engraved cross and set it as the design's origin.",
                "Thread block 1 (lacing): silk top thread; water-soluble bobbin thread.",
                "Set the machine to its lowest speed to limit drifting.",
                "At the colour stop: change the top thread for the tunnel thread and the bobbin "
                "for a regular bobbin thread, then continue with block 2 (tunnels).",
            ],
            "settings": {"hoop": {"name": hoop.name, "width_mm": hoop.width_mm, "height_mm": hoop.height_mm},
                         "speed": "lowest",
                         "colour_blocks": ["lacing (water-soluble bobbin)", "tunnels (regular bobbin)"]},
            "files": chosen,
        }
    return {
        "title": "Wash out the support",
        "summary": "Wash away both stabilisers and the lacing bobbin thread.",
        "checklist": [
            "Take the work out of the hoop and trim the jump threads.",
            "Soak and rinse in lukewarm water until both stabiliser layers and the water-soluble "
            "lacing bobbin thread are gone (or cut the lacing bobbin thread once and pull it out).",
            "Dry flat; then pull the lacing string to form the object.",
        ],
        "settings": {"water": "lukewarm"},
        "files": chosen,
    }
