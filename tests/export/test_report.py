"""report.pdf: pictures, figures, material and the checklist of section 5.2."""

from __future__ import annotations

import re

from embroform.export import write_report
from embroform.export.report import fabrication_steps, report_pdf
from embroform.params import HOOPS, MATERIALS, Params
from embroform.stitches import draw_stitch_plan

from .designs import small_plan


def test_report_has_pictures_figures_material_and_checklist(tmp_path):
    plan, contour = small_plan()
    png = draw_stitch_plan(plan, contour).to_png(300)
    (tmp_path / "route.png").write_bytes(draw_stitch_plan(plan).to_png(200))
    figures = {"tunnels": 6, "embroidery_minutes": 3.5, "stitches": plan.figures["stitches"],
               "object_max_dim_mm": 120.5, "lacing_length_mm": 2000.0, "tunnel_thread_mm": 500.0,
               "lacing_minutes": 1.2, "tunnel_minutes": 0.3, "laser_cut_minutes": 2.25,
               "laser_engrave_minutes": 0.5, "merge_long_gaps": 0}
    data = report_pdf(
        [("Stitch plan", png), ("route", tmp_path / "route.png")], figures, MATERIALS["felt"], HOOPS["bernina-jumbo"]
    )
    assert data.startswith(b"%PDF")
    assert len(re.findall(rb"/Subtype /Image", data)) >= 2
    for text in (
        b"At the machine",
        b"120.50 mm across when pulled up",
        b"at least 2.6 m",  # 2 m of lacing, 20 % spare, two 10 cm tails
        b"at least 0.6 m",
        b"colour 1 1.20 min, colour 2 0.30 min",
        b"cut 2.25 min, engrave 0.50 min",
        b"Fabrication steps",
        b"Embroidery time",
        b"merge_long_gaps",
        b"polyester felt",
        b"Peel the excess",
        b"500 Hz",
    ):
        assert text in data, text
    assert data.index(b"At the machine") < data.index(b"Fabrication steps") < data.index(b"Appendix")


def test_checklist_follows_section_5_2():
    steps = [line for title, lines in fabrication_steps(MATERIALS["tpu"], HOOPS["bernina-jumbo"])
             for line in (title, *lines)]
    order = ["Laser-cut", "stabiliser directly", "Engrave", "Peel", "stabiliser underneath", "Hoop", "lowest speed",
             "automatic cutting", "lacing (purple)", "colour stop", "tunnels (red)", "Wash", "Pull"]  # fmt: skip
    pos = [next(i for i, s in enumerate(steps) if key in s) for key in order]
    assert pos == sorted(pos)
    assert any("bobbin" in s and "normal thread" in s for s in steps)
    assert any("10 cm" in s for s in steps)


def test_write_report_is_atomic(tmp_path):
    path = write_report(tmp_path / "report.pdf", [], {"tunnels": 1}, Params())
    assert path.read_bytes().startswith(b"%PDF")
    assert [p.name for p in tmp_path.iterdir()] == ["report.pdf"]
