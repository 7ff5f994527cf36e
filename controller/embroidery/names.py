"""File names an embroidery machine's FAT32 volume (and its firmware) can take.

Long names (VFAT) are checked; with the 8.3 option a name is turned into a
short ``NAME.EXT`` that any machine's file browser shows. Names are kept to
printable ASCII: many machines' displays cannot show anything else.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

from ..errors import DeliveryError

FORBIDDEN = set('"*/:<>?\\|')
"""Characters FAT32 long names cannot contain (besides control characters)."""

SHORT_ALLOWED = set("ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789!#$%&'()-@^_`{}~")
"""Characters an 8.3 short name can contain."""

RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(1, 10)), *(f"LPT{i}" for i in range(1, 10))}
"""Device names that no file may be called (with any extension)."""

MAX_LONG = 255


def check_fat_name(name: str) -> str:
    """Return ``name`` if it is a safe FAT32 file name, else raise :class:`DeliveryError`.

    Safe: one path component, printable ASCII, none of ``"*/:<>?\\|``, no
    trailing dot or space, not a reserved device name, at most 255 characters.
    """
    problem = None
    if not name or name in (".", ".."):
        problem = "is empty or a folder reference"
    elif "/" in name or "\\" in name:
        problem = "contains a folder separator (nothing is written outside the target volume)"
    elif any(ord(ch) < 32 or ord(ch) > 126 for ch in name):
        problem = "contains control or non-ASCII characters"
    elif FORBIDDEN & set(name):
        problem = f"contains {''.join(sorted(FORBIDDEN & set(name)))!r}, which FAT32 forbids"
    elif name[-1] in ". ":
        problem = "ends with a dot or a space"
    elif name.split(".")[0].upper().rstrip() in RESERVED:
        problem = "is a reserved device name"
    elif len(name) > MAX_LONG:
        problem = f"is longer than {MAX_LONG} characters"
    if problem:
        raise DeliveryError(
            f"The file name {name!r} {problem}.",
            "Choose a plain name such as 'POUCH.EXP', or use the 8.3 option to have one made.",
        )
    return name


def is_short_name(name: str) -> bool:
    """Whether ``name`` is already a valid 8.3 short name (upper case)."""
    base, dot, ext = name.partition(".")
    return (
        0 < len(base) <= 8 and len(ext) <= 3 and "." not in ext and (dot or not ext)
        and set(base) <= SHORT_ALLOWED and set(ext) <= SHORT_ALLOWED
        and base.upper() not in RESERVED
    )


def to_short_name(name: str, taken: Iterable[str] = ()) -> str:
    """An 8.3 name for ``name``, unique among ``taken`` (case-insensitive).

    ``"My pouch v2.exp"`` becomes ``"MYPOUCHV.EXP"``; if that is taken,
    ``"MYPOUC~1.EXP"``, ``"MYPOUC~2.EXP"``...

    Raises
    ------
    DeliveryError
        If nothing usable is left of the name (no letter or digit).
    """
    stem, _, ext = name.rpartition(".") if "." in name else (name, "", "")
    base = re.sub(r"[^A-Z0-9_\-]", "", stem.upper())
    ext = re.sub(r"[^A-Z0-9]", "", ext.upper())[:3]
    if not base:
        raise DeliveryError(
            f"No 8.3 name can be made from {name!r}: it has no letters or digits.",
            "Give a name with letters or digits.",
        )
    if base in RESERVED:
        base = base + "_"
    taken_upper = {t.upper() for t in taken}
    suffix = f".{ext}" if ext else ""
    candidate = base[:8] + suffix
    number = 1
    while candidate in taken_upper:
        tag = f"~{number}"
        candidate = base[: 8 - len(tag)] + tag + suffix
        number += 1
        if number > 999_999:
            raise DeliveryError("No free 8.3 name is left on the volume.", "Delete old designs.")
    return candidate
