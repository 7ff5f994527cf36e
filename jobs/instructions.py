"""The operator's instructions for each physical step, from the fabrication catalogue.

Every step row carries a record ``{"title", "summary", "checklist",
"settings_text", "settings", "files"}`` built from
:data:`embroform.fabrication.STEPS` with the job's material (the database's
editable copy), hoop and output files, so the dashboard and ``embroform job
ID`` show what ``report.pdf`` prints: ``settings_text`` is what the operator
reads (label and value in words), ``settings`` the same as data (the material
row and the laser setting a laser step runs with).
"""

from __future__ import annotations

from typing import Any

from embroform import fabrication
from embroform.params import Hoop, LaserSetting, Material

from .states import StepName


def material_of_row(row: dict[str, Any]) -> Material:
    """A ``materials`` row of the job database as the pipeline's :class:`Material`.

    Raises ``TypeError`` or ``ValueError`` for a row whose settings do not fit.
    """
    return Material(
        key=row["key"], name=row["name"], thickness_mm=float(row["thickness_mm"]),
        weight_g_m2=float(row["weight_g_m2"]), bending_rigidity_mN_m=float(row["bending_rigidity_mN_m"]),
        cut=LaserSetting(**row["cut"]), engrave=LaserSetting(**row["engrave"]),
    )


def pick_files(files: list[dict[str, Any]], step: StepName) -> list[str]:
    """The job's output files the catalogue names for ``step`` (paths relative to the data folder)."""
    wanted = set(fabrication.step(str(step)).files)
    return sorted({a["path"] for a in files if a["path"].rsplit("/", 1)[-1] in wanted})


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
    entry = fabrication.step(str(step))
    texts = entry.texts(fabrication.StepContext(material_of_row(material), hoop))
    settings: dict[str, Any] = {"material": {k: material[k] for k in (
        "key", "name", "thickness_mm", "weight_g_m2", "bending_rigidity_mN_m", "cut", "engrave")}}
    if entry.laser_setting:
        settings[entry.laser_setting] = material[entry.laser_setting]
    return {**texts.as_record(), "settings": settings, "files": pick_files(files or [], StepName(step))}
