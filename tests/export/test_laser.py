"""Laser G-code, PDF, SVG and DXF; registration of cut, engraving and embroidery."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import shapely.geometry as sg

from embroform.export import write_machine_files
from embroform.export.decode import decode_exp
from embroform.export.errors import ExportError
from embroform.export.laser import (
    check_gcode,
    contour_rings,
    cut_program,
    engrave_program,
    frame_program,
)
from embroform.params import MATERIALS, Params
from embroform.stitches import StitchKind as K

from .designs import circle_contour, small_plan
from .gcode_check import run_gcode

P = Params()
@pytest.fixture(scope="module")
def files(tmp_path_factory):
    out = tmp_path_factory.mktemp("laser")
    plan, contour = small_plan()
    return out, write_machine_files(out, plan, contour, P)


@pytest.mark.parametrize("name", ["cut.gcode", "engrave.gcode", "frame.gcode"])
def test_gcode_words_lines_and_laser_off_on_travel(files, name):
    out, _ = files
    text = (out / name).read_text("ascii")
    segs = run_gcode(text)
    assert all(
        not on for *_, motion, on, _ in segs if motion == "0"
    )  # G0 always with the laser off
    assert text.splitlines()[-2:] == ["M5", "M2"]
    assert "$32=1" in text and "$30=1000" in text
    if name == "frame.gcode":
        assert not any(on for *_, on, _ in segs)  # zero power throughout


def test_cut_uses_the_material_preset(files):
    out, mf = files
    cut = MATERIALS[P.material].cut
    text = (out / "cut.gcode").read_text("ascii")
    segs = run_gcode(text)
    burning = [seg for seg in segs if seg[5]]
    assert {seg[6] for seg in burning} == {round(cut.power_pct * 10)}
    assert "M4" in text and "M3" not in text
    assert f"F{cut.speed_mm_min:g}" in text
    assert text.count("(pass ") == cut.passes
    # The burnt path is the contour (shifted with the design).
    pts = np.array([(a[2], a[3]) for a in burning])
    assert np.allclose(np.hypot(*(pts - np.array(mf.figures["recentre_mm"])).T), 30.0, atol=0.01)


def test_a_shop_edited_material_drives_the_cut_and_the_pdf_note(tmp_path):
    """``Params.material_settings`` (the job database's edited copy) wins over the preset."""
    import dataclasses

    from embroform.errors import ParamsError
    from embroform.params import LaserSetting

    plan, contour = small_plan()
    edited = dataclasses.replace(MATERIALS["felt"], cut=LaserSetting(51.0, 700.0, 25.0, 3, 1000.0))
    params = P.replace(material="felt", material_settings=edited)
    write_machine_files(tmp_path, plan, contour, params)
    text = (tmp_path / "cut.gcode").read_text("ascii")
    burning = [seg for seg in run_gcode(text) if seg[5]]
    assert {seg[6] for seg in burning} == {510.0}
    assert "F700" in text and text.count("(pass ") == 3
    with pytest.raises(ParamsError, match="not usable"):  # an edit the laser cannot run
        P.replace(material_settings=dataclasses.replace(edited, cut=LaserSetting(150.0, 700.0, 25.0)))


def test_faux_leather_two_passes_and_s_scaled_to_s_max():
    m = MATERIALS["faux-leather"]
    text = cut_program(circle_contour(), m, s_max=255)
    assert text.count("(pass ") == 2
    assert f"S{round(m.cut.power_pct / 100 * 255)}" in text


def test_engrave_is_two_percent_and_draws_rectangle_and_cross(files):
    out, mf = files
    text = (out / "engrave.gcode").read_text("ascii")
    segs = run_gcode(text)
    burning = [s for s in segs if s[5]]
    assert {s[6] for s in burning} == {20.0}  # 2 % of $30=1000
    horizontal = [s for s in burning if s[1] == s[3] == 0.0]
    vertical = [s for s in burning if s[0] == s[2] == 0.0]
    assert len(horizontal) == 1 and len(vertical) == 1
    h, v = horizontal[0], vertical[0]
    # The centre lines cross at the origin, which is the embroidery origin.
    assert min(h[0], h[2]) < 0 < max(h[0], h[2]) and min(v[1], v[3]) < 0 < max(v[1], v[3])
    assert len(burning) == 6  # four rectangle sides and two centre lines


def test_registration_tie_ins_d_in_inside_the_cut_and_cross_on_embroidery_origin(files):
    out, mf = files
    # The cut contour as the laser runs it.
    segs = run_gcode((out / "cut.gcode").read_text("ascii"))
    ring = np.array([(s[2], s[3]) for s in segs if s[5]])
    cut = sg.Polygon(ring)
    # The tie-in stitches as the machine reads them from design.exp (start = hoop centre).
    d = decode_exp((out / "design.exp").read_bytes())
    pens = d.penetrations() / 10.0
    n_lace = mf.plan.figures["lacing_stitches"]
    tunnel_pens = pens[n_lace:]
    ties = tunnel_pens.reshape(-1, 15, 2)[:, :3].reshape(-1, 2)
    depth = np.array([cut.exterior.distance(sg.Point(p)) for p in ties])
    assert all(cut.contains(sg.Point(p)) for p in ties)
    assert np.allclose(depth, P.tunnel.d_in_mm, atol=0.1)
    # The embroidery origin is where the machine starts (0, 0); the engraved cross is there too.
    assert d.xy[0].tolist() != [0, 0] and d.kinds[0] == K.JUMP  # the first record leaves the origin
    eng = [s for s in run_gcode((out / "engrave.gcode").read_text("ascii")) if s[5]]
    lines = [s for s in eng if s[0] == s[2] == 0.0 or s[1] == s[3] == 0.0]
    assert len(lines) == 2
    # The calibration rectangle is the design's bounding box, centred on the same origin.
    xs = [c for s in eng for c in (s[0], s[2])]
    allpos = d.xy[np.isin(d.kinds, (K.STITCH, K.JUMP))] / 10.0
    assert max(xs) == pytest.approx(np.abs(allpos[:, 0]).max(), abs=0.11)


def test_check_gcode_rejects_unsafe_or_unknown_programs():
    good = "G21 G90 G94\nM5 S0\nG0 X1 Y1\nM4 S100\nG1 X2 Y2 F100\nM5\nM2\n"
    check_gcode(good)
    for bad in (
        "M4 S100\nG0 X5 Y5\nM5\nM2\n",  # travel with the laser on
        "M3 S100\nM5\nM2\n",  # constant-power M3 is not used
        "G1 X1 X2\nM5\nM2\n",  # repeated word
        "G1 X" + "1" * 90 + "\nM5\nM2\n",  # longer than the line buffer
        "G28\nM5\nM2\n",
        "G1 X1 Y1\n",  # no M5 M2 at the end
        "G1 X1 Y1 ; comment\nM5\nM2\n",
    ):
        with pytest.raises(ExportError):
            check_gcode(bad)


def test_contour_with_a_hole_is_cut_inside_first():
    outer = sg.Point(0, 0).buffer(40, 32)
    poly = outer.difference(sg.Point(0, 0).buffer(10, 32))
    rings = contour_rings(poly)
    assert len(rings) == 2 and np.hypot(*rings[0].T).max() < 11  # the hole first
    text = cut_program(poly, MATERIALS["felt"])
    check_gcode(text)
    with pytest.raises(ExportError):
        contour_rings(np.zeros((2, 2)))


def test_frame_refuses_a_contour_bigger_than_the_hoop():
    with pytest.raises(ExportError, match="hoop"):
        frame_program(circle_contour(300.0), P.hoop)
    engrave_program((10.0, 10.0), MATERIALS["tpu"])


def test_pdf_is_one_to_one_with_settings(files):
    out, _ = files
    data = (out / "laser.pdf").read_bytes()
    assert data.startswith(b"%PDF")
    boxes = re.findall(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", data)
    w, h = (float(v) for v in boxes[0])
    assert w == pytest.approx(P.hoop.width_mm / 25.4 * 72, abs=1e-3)
    assert h == pytest.approx(P.hoop.height_mm / 25.4 * 72, abs=1e-3)
    assert b"1 0 0 RG" in data  # the red cut line
    assert b" .028346 w" in data or b"\n.028346 w" in data  # hairline 0.01 mm = 0.028346 pt
    assert b"0 0 0 RG" in data  # black engraving
    for text in (b"2% power", b"100% speed", b"500 Hz"):
        assert text in data


def _dxf_pairs(text: str) -> list[tuple[int, str]]:
    lines = text.splitlines()
    return [(int(lines[i]), lines[i + 1]) for i in range(0, len(lines) - 1, 2)]


def test_dxf_r12_with_the_contour_and_cross(files):
    out, mf = files
    pairs = _dxf_pairs((out / "pattern.dxf").read_text("ascii"))
    assert (1, "AC1009") in pairs and pairs[-1] == (0, "EOF")
    ents = pairs[pairs.index((2, "ENTITIES")) :]
    names = [v for c, v in ents if c == 0]
    assert names.count("POLYLINE") == 1 and names.count("SEQEND") == 1
    assert names.count("LINE") == 6 and "LWPOLYLINE" not in names
    vx = [float(v) for c, v in ents if c == 10][1:]  # skip the POLYLINE's own point
    vy = [float(v) for c, v in ents if c == 20][1:]
    ring = np.column_stack([vx[:120], vy[:120]])
    assert np.allclose(ring, mf.rings[-1][:-1], atol=1e-4)


def test_svg_has_layers_in_mm(files):
    out, _ = files
    root = ET.fromstring((out / "pattern.svg").read_text("utf-8"))
    assert (
        root.get("width") == f"{P.hoop.width_mm:g}mm"
        and root.get("height") == f"{P.hoop.height_mm:g}mm"
    )
    ids = {g.get("id") for g in root.iter("{http://www.w3.org/2000/svg}g")}
    assert {"cut", "engrave", "lacing", "tunnels"} <= ids


def test_files_are_written_only_inside_out_dir(tmp_path):
    plan, contour = small_plan()
    out = tmp_path / "job"
    mf = write_machine_files(out, plan, contour, P)
    assert all(Path(p).parent == out for p in mf.paths)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["job"]
