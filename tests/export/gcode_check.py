"""An independent reading of GRBL 1.1 G-code for the tests: words, line lengths, laser state."""

from __future__ import annotations

import re

# Words of GRBL 1.1's G-code (its documented set), independent of the module's own list.
GRBL_G = {"0", "1", "2", "3", "4", "10", "17", "18", "19", "20", "21", "28", "30", "38.2", "38.3", "38.4",
          "38.5", "40", "43.1", "49", "53", "54", "55", "56", "57", "58", "59", "61", "80", "90", "91",
          "91.1", "92", "93", "94"}  # fmt: skip
GRBL_M = {"0", "1", "2", "30", "3", "4", "5", "7", "8", "9"}


def run_gcode(text: str):
    """A tiny independent interpreter: returns segments [(x0, y0, x1, y1, power_on)] and checks words."""
    x = y = 0.0
    mode_on = False
    s = 0.0
    segs = []
    for line in text.splitlines():
        assert len(line.encode()) + 1 < 80, line
        code = re.sub(r"\([^)]*\)", "", line).strip()
        motion = None
        nx, ny = x, y
        for word in code.split():
            letter, value = word[0], word[1:]
            if letter == "G":
                assert value in GRBL_G, line
                motion = value if value in ("0", "1") else motion
            elif letter == "M":
                assert value in GRBL_M, line
                mode_on = value in ("3", "4")
            elif letter == "S":
                s = float(value)
            elif letter == "X":
                nx = float(value)
            elif letter == "Y":
                ny = float(value)
            else:
                assert letter == "F", line
        if motion is not None and (nx, ny) != (x, y):
            segs.append((x, y, nx, ny, motion, mode_on and s > 0, s))
        x, y = nx, ny
    return segs
