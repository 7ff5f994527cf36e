"""GRBL 1.1 message tables: error codes, alarm codes, realtime bytes, settings.

The texts follow GRBL 1.1's interface documentation (``doc/csv/*.csv`` in the
firmware), written out here in our own words where they were terse.
"""

from __future__ import annotations

from enum import IntEnum

RX_BUFFER_SIZE = 128
"""Bytes in GRBL's serial receive buffer (ATmega328p build)."""

LINE_BUFFER_SIZE = 80
"""GRBL's line buffer, terminating null included."""

MAX_LINE_CHARS = LINE_BUFFER_SIZE - 1
"""Longest line GRBL executes (after removing spaces and comments); ``error:11`` beyond it."""

PLANNER_BLOCKS = 15
"""Planner blocks a 328p build reports free when empty (``Bf:15,128``)."""

ERRORS: dict[int, str] = {
    1: "expected command letter: a G-code word has no letter",
    2: "bad number format: a value is missing or not a number",
    3: "invalid statement: a '$' system command was not recognised",
    4: "negative value where a positive one is expected",
    5: "homing is not enabled in the settings ($22)",
    6: "step pulse time must be at least 3 microseconds",
    7: "EEPROM read failed; settings were restored to defaults",
    8: "'$' command only allowed while GRBL is idle",
    9: "G-code is locked out during an alarm or jog",
    10: "soft limits need homing enabled",
    11: "line overflow: more than 79 characters in a line; it was not executed",
    12: "a setting would make the step rate exceed 30 kHz",
    13: "safety door is open",
    14: "build info or startup line too long for EEPROM",
    15: "jog target exceeds machine travel; jog ignored",
    16: "invalid jog command",
    17: "laser mode needs PWM output",
    20: "unsupported or invalid G-code command in the line",
    21: "more than one command of the same modal group in the line",
    22: "feed rate not set",
    23: "command needs an integer value",
    24: "more than one command in the line needs axis words",
    25: "a word is repeated in the line",
    26: "no axis words for a command that needs them",
    27: "invalid line number",
    28: "command is missing a required value word",
    29: "G59.x work coordinate systems are not supported",
    30: "G53 is only allowed with G0 and G1",
    31: "axis words where no command uses them",
    32: "G2/G3 arc needs at least one in-plane axis word",
    33: "motion target is invalid",
    34: "arc radius value is invalid",
    35: "G2/G3 arc needs at least one in-plane offset word",
    36: "unused value words in the line",
    37: "G43.1 offset is not on the configured tool length axis",
    38: "tool number greater than supported",
}

ALARMS: dict[int, str] = {
    1: "hard limit triggered; machine position is likely lost, re-home",
    2: "motion target exceeds machine travel (soft limit); position retained",
    3: "reset while in motion; position may be lost, re-home",
    4: "probe fail: probe not in the expected initial state",
    5: "probe fail: probe did not contact within the programmed travel",
    6: "homing fail: reset during the homing cycle",
    7: "homing fail: safety door opened during homing",
    8: "homing fail: pull-off did not clear the limit switch",
    9: "homing fail: limit switch not found within the search distance",
    10: "homing fail: second switch of a dual axis not found",
}


def error_meaning(code: int) -> str:
    """Meaning of ``error:code`` (an 'unknown' text for codes outside GRBL 1.1)."""
    return ERRORS.get(code, f"unknown GRBL error code {code}")


def alarm_meaning(code: int) -> str:
    """Meaning of ``ALARM:code``."""
    return ALARMS.get(code, f"unknown GRBL alarm code {code}")


class Realtime(IntEnum):
    """Realtime command bytes. GRBL acts on them the moment they arrive; they
    never enter the receive buffer, so they are sent outside the line queue and
    outside the character count."""

    STATUS = ord("?")
    HOLD = ord("!")
    RESUME = ord("~")
    RESET = 0x18
    SAFETY_DOOR = 0x84
    JOG_CANCEL = 0x85
    FEED_100 = 0x90
    FEED_PLUS_10 = 0x91
    FEED_MINUS_10 = 0x92
    FEED_PLUS_1 = 0x93
    FEED_MINUS_1 = 0x94
    RAPID_100 = 0x95
    RAPID_50 = 0x96
    RAPID_25 = 0x97
    SPINDLE_100 = 0x99
    SPINDLE_PLUS_10 = 0x9A
    SPINDLE_MINUS_10 = 0x9B
    SPINDLE_PLUS_1 = 0x9C
    SPINDLE_MINUS_1 = 0x9D
    SPINDLE_STOP = 0x9E
    FLOOD_TOGGLE = 0xA0
    MIST_TOGGLE = 0xA1


REALTIME_BYTES = frozenset(int(r) for r in Realtime)

SETTING_NAMES: dict[int, str] = {
    0: "step pulse, us",
    1: "step idle delay, ms",
    10: "status report mask",
    11: "junction deviation, mm",
    12: "arc tolerance, mm",
    13: "report inches",
    20: "soft limits",
    21: "hard limits",
    22: "homing cycle",
    30: "maximum spindle speed / laser power (S value for 100 %)",
    31: "minimum spindle speed",
    32: "laser mode",
    100: "X steps/mm",
    101: "Y steps/mm",
    102: "Z steps/mm",
    110: "X max rate, mm/min",
    111: "Y max rate, mm/min",
    112: "Z max rate, mm/min",
    120: "X acceleration, mm/s^2",
    121: "Y acceleration, mm/s^2",
    122: "Z acceleration, mm/s^2",
    130: "X max travel, mm",
    131: "Y max travel, mm",
    132: "Z max travel, mm",
}
