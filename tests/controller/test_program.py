"""Preparing G-code files for streaming."""

from __future__ import annotations

import pytest

from controller.grbl.gcode import GcodeSyntaxError, MotionState, apply, clean, words
from controller.grbl.program import load, prepare
from embroform.errors import InputError


def test_clean_strips_comments_and_spaces():
    assert clean("g1 x10 (move) y2 ; tail") == "G1X10Y2"
    assert clean("(only a comment)") == ""
    assert clean("  M3  S1000\r\n") == "M3S1000"


def test_words_and_their_errors():
    assert words("G1X-1.5Y.5F300") == [("G", 1.0), ("X", -1.5), ("Y", 0.5), ("F", 300.0)]
    with pytest.raises(GcodeSyntaxError) as bad_number:
        words("G1X")
    assert bad_number.value.code == 2
    with pytest.raises(GcodeSyntaxError) as no_letter:
        words("12")
    assert no_letter.value.code == 1


def test_motion_model_times():
    state = MotionState(rapid=(6000.0, 6000.0, 600.0))
    move = apply(state, words("G1X30F1800"))
    assert move.seconds == pytest.approx(1.0)
    move = apply(state, words("G0X90"))
    assert move.seconds == pytest.approx(0.6)
    move = apply(state, words("G4P0.25"))
    assert move.kind == 4 and move.seconds == pytest.approx(0.25)
    state.pos = [10.0, 0.0, 0.0]
    move = apply(state, words("G3X-10Y0I-10J0F600"))  # half circle of radius 10
    assert move.seconds == pytest.approx(3.14159265 * 10 / 600 * 60, rel=1e-6)
    with pytest.raises(GcodeSyntaxError) as unsupported:
        apply(state, words("G81X1"))
    assert unsupported.value.code == 20
    with pytest.raises(GcodeSyntaxError) as no_feed:
        apply(MotionState(), words("G1X1"))
    assert no_feed.value.code == 22


def test_prepare_keeps_source_line_numbers_bounds_and_power():
    program = prepare("; header\nG90\n\nM3 S700\nG0 X5 Y5\nG1 X15 Y5 F600\nG1 X15 Y25\nM5\n", name="a.gcode")
    assert [line.source_line for line in program.lines] == [2, 4, 5, 6, 7, 8]
    assert program.lines[3].text == "G1X15Y5F600"
    assert program.bounds == (5.0, 5.0, 15.0, 25.0)
    assert program.max_power == 700.0
    assert program.total_bytes == sum(len(line.text) + 1 for line in program.lines)
    assert program.est_seconds == pytest.approx(1.0 + 2.0 + 5 / 6000 * 60, rel=0.01)
    assert program.cumulative_seconds()[-1] == pytest.approx(program.est_seconds)


@pytest.mark.parametrize(
    ("line", "words_in_message"),
    [
        ("G1 X" + "1" * 80, "79"),
        ("G1 X1 Y2 ?", "realtime"),
        ("G1 X1 ~", "realtime"),
        ("G1 X1 Y\u00e9", "realtime"),
        ("G1 X1 Y", "not valid"),
        ("G1 X1 *5", "not valid"),
    ],
)
def test_prepare_refuses_lines_grbl_cannot_take(line, words_in_message):
    with pytest.raises(InputError) as err:
        prepare(f"G90\nG1 F100\n{line}\n", name="bad.gcode")
    assert "bad.gcode, line 3" in err.value.message
    assert words_in_message in err.value.message


def test_unknown_commands_are_left_to_grbl():
    program = prepare("G1X1F600\nG38.2Z-5F100\nG1X2\n")
    assert [line.text for line in program.lines] == ["G1X1F600", "G38.2Z-5F100", "G1X2"]
    assert program.lines[1].seconds == 0.0
    assert program.lines[2].seconds == pytest.approx(0.1)


def test_load_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load(tmp_path / "missing.gcode")
    path = tmp_path / "latin.gcode"
    path.write_bytes(b"G1 X1 F100 (caf\xe9)\n")
    with pytest.raises(InputError, match="not plain ASCII"):
        load(path)
    path.write_text("G1 X1 F100\n")
    assert load(path).name == "latin.gcode"
