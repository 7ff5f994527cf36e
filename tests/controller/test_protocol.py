"""Parsing GRBL replies, and the tables of codes."""

from __future__ import annotations

import pytest

from controller.grbl.codes import (
    ALARMS,
    ERRORS,
    REALTIME_BYTES,
    Realtime,
    alarm_meaning,
    error_meaning,
)
from controller.grbl.protocol import (
    AlarmReply,
    Banner,
    ErrorReply,
    Feedback,
    Message,
    Ok,
    SettingLine,
    StatusReport,
    Unknown,
    parse_line,
)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("ok", Ok()),
        ("error:20", ErrorReply(20)),
        ("ALARM:3", AlarmReply(3)),
        ("Grbl 1.1h ['$' for help]", Banner("1.1h")),
        ("[MSG:Caution: Unlocked]", Message("Caution: Unlocked")),
        ("[GC:G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0]", Feedback("GC", "G0 G54 G17 G21 G90 G94 M5 M9 T0 F0 S0")),
        ("[VER:1.1h.20190825:]", Feedback("VER", "1.1h.20190825:")),
        ("$32=1", SettingLine(32, 1.0)),
        ("$11=0.010", SettingLine(11, 0.01)),
        ("\x07#%ok?garbage", Unknown("\x07#%ok?garbage")),
        ("error:x", Unknown("error:x")),
        ("o", Unknown("o")),
    ],
)
def test_parse_line(text, expected):
    assert parse_line(text) == expected


def test_meanings_come_from_the_tables():
    assert ErrorReply(9).meaning == ERRORS[9]
    assert "alarm" in error_meaning(9)
    assert AlarmReply(3).meaning == ALARMS[3]
    assert "reset while in motion" in alarm_meaning(3)
    assert "unknown" in error_meaning(99) and "unknown" in alarm_meaning(99)
    assert set(range(1, 39)) - set(ERRORS) == {18, 19}


def test_full_status_report():
    report = parse_line("<Hold:0|MPos:10.000,-2.500,0.000|Bf:13,100|Ln:7|FS:1500,800|WCO:1.000,1.000,0.000|Ov:110,50,90|A:S>")
    assert isinstance(report, StatusReport)
    assert report.state == "Hold" and report.substate == 0
    assert report.mpos == (10.0, -2.5, 0.0)
    assert (report.planner_free, report.rx_free) == (13, 100)
    assert report.line_no == 7
    assert (report.feed, report.spindle) == (1500.0, 800.0)
    assert report.overrides == (110, 50, 90)
    assert report.accessories == "S"
    assert report.work_position() == (9.0, -3.5, 0.0)


def test_wpos_report_and_old_wco():
    report = parse_line("<Run|WPos:1.000,2.000,3.000|F:500>")
    assert report.wpos == (1.0, 2.0, 3.0) and report.feed == 500.0 and report.mpos is None
    assert report.work_position((5.0, 5.0, 5.0)) == (1.0, 2.0, 3.0)
    report = parse_line("<Idle|MPos:5.000,5.000,0.000|FS:0,0>")
    assert report.work_position((1.0, 2.0, 0.0)) == (4.0, 3.0, 0.0)


@pytest.mark.parametrize("bad", ["<Idle|MPos:1,2,x>", "<Idle|Bf:1>", "<1dle|MPos:0,0,0>", "<Idle"])
def test_malformed_status_is_unknown(bad):
    assert isinstance(parse_line(bad), Unknown)


def test_realtime_bytes():
    assert Realtime.STATUS == ord("?") and Realtime.HOLD == ord("!") and Realtime.RESUME == ord("~")
    assert Realtime.RESET == 0x18
    assert all(b in REALTIME_BYTES for b in (0x90, 0x91, 0x95, 0x99, 0x9E))
    assert ord("G") not in REALTIME_BYTES and ord("\n") not in REALTIME_BYTES
