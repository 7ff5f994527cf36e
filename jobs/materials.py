"""Editing the shop's copy of the sheet materials (``FIELD=VALUE`` changes, checked)."""

from __future__ import annotations

from typing import Any

from .db import JobDB
from .errors import JobError

NUMBERS = ("thickness_mm", "weight_g_m2", "bending_rigidity_mN_m")
LASER_FIELDS = ("power_pct", "speed_mm_min", "speed_pct", "passes", "frequency_hz")


def _number(field: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise JobError(f"'{field}' must be a number, not '{text}'.") from None
    if not value > 0 and not (field.endswith("power_pct") and value == 0):
        raise JobError(f"'{field}' must be positive, not {text}.")
    if field.endswith("_pct") and value > 100:
        raise JobError(f"'{field}' is a percentage (0..100), not {text}.")
    return value


def edit_material(db: JobDB, key: str, changes: dict[str, str]) -> dict[str, Any]:
    """Apply ``{"cut.power_pct": "40", "name": "felt 2 mm"}``-style changes to a material.

    Raises
    ------
    JobError
        For an unknown field or a value out of range; nothing is changed.
    """
    mat = db.material(key)
    fields: dict[str, Any] = {}
    for name, text in changes.items():
        group, _, sub = name.partition(".")
        if name == "name":
            fields["name"] = text.strip() or mat["name"]
        elif name in NUMBERS:
            fields[name] = _number(name, text)
        elif group in ("cut", "engrave") and sub in LASER_FIELDS:
            setting = dict(fields.get(group, mat[group]))
            value = _number(name, text)
            setting[sub] = int(value) if sub == "passes" else value
            fields[group] = setting
        else:
            allowed = ["name", *NUMBERS] + [f"{g}.{f}" for g in ("cut", "engrave") for f in LASER_FIELDS]
            raise JobError(f"Materials have no field '{name}'.", f"Editable: {', '.join(allowed)}.")
    return db.update_material(key, **fields)
