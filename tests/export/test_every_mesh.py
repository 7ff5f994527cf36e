"""Every embroidery and laser file of every test mesh, read back independently.

Each mesh runs the whole pipeline (short layout schedule); then the files on
disk are read with the project's own decoders and G-code reader, not with the
code that wrote them, and checked against the stitch plan: every penetration
where the plan puts one, every record within the format's reach, one colour
change, no trim inside the lacing block, the design centred on the hoop and
inside it, the laser off on every travel move.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from embroform.export.decode import decode_dst, decode_exp, decode_jef
from embroform.export.embroidery import FORMATS, plan_units
from embroform.params import Params
from embroform.results import load_result
from embroform.stitches import StitchKind as K
from embroform.stitches import StitchPlan
from tests.conftest import run_short

from .gcode_check import run_gcode

DECODERS = {"exp": decode_exp, "dst": decode_dst, "jef": decode_jef}
MESHES = ["example:cone", "example:egg", "example:pebble", "fandisk.obj"]


@pytest.fixture(scope="module", params=MESHES)
def run(request, tmp_path_factory):
    out = run_short(request.param, tmp_path_factory)
    metrics = json.loads((out / "metrics.json").read_text())
    plan = load_result(StitchPlan, out, "stitches").translated(np.array(metrics["recentre_mm"]))
    return out, metrics, plan


@pytest.mark.timeout(300)
def test_every_embroidery_file_matches_the_plan(run):
    out, m, plan = run
    assert "exp" in m["formats_written"]
    for fmt in ("exp", "dst", "jef", "pes", "vp3"):
        path = out / f"design.{fmt}"
        if fmt not in m["formats_written"]:
            assert not path.exists(), f"{fmt} was refused but a file is there"
            continue
        d = DECODERS[fmt](path.read_bytes())
        assert np.array_equal(d.penetrations(), plan_units(plan)[plan.kinds == K.STITCH]), fmt
        moving = np.isin(d.kinds, (K.STITCH, K.JUMP))
        assert np.abs(d.deltas[moving]).max() <= FORMATS[fmt].max_move_units, fmt
        assert d.count(K.COLOR_CHANGE) == 1, fmt
        st = np.flatnonzero(d.kinds == K.STITCH)
        n_lace = plan.figures["lacing_stitches"]
        lacing = d.kinds[st[0] : st[n_lace - 1]].tolist()
        assert K.TRIM not in lacing and K.COLOR_CHANGE not in lacing, fmt
        pos = d.xy[moving] / 10.0
        hoop = Params().hoop
        assert np.all(np.abs(pos) <= [hoop.width_mm / 2, hoop.height_mm / 2]), fmt
        assert np.hypot(*(pos.min(axis=0) + pos.max(axis=0)) / 2) <= 0.1, fmt
    assert m["stitches"] == int((plan.kinds == K.STITCH).sum())
    assert m["colour_changes"] == 1


@pytest.mark.timeout(300)
def test_every_laser_program_is_safe_and_registered(run):
    out, m, plan = run
    for name in ("cut.gcode", "engrave.gcode", "frame.gcode"):
        text = (out / name).read_text("ascii")
        segs = run_gcode(text)  # words GRBL 1.1 accepts, lines under 80 bytes
        assert not any(on for *_, motion, on, _ in segs if motion == "0"), name
        assert text.splitlines()[-2:] == ["M5", "M2"], name
        if name == "frame.gcode":
            assert not any(on for *_, on, _ in segs)
    # the engraved cross meets at the embroidery origin
    eng = [s for s in run_gcode((out / "engrave.gcode").read_text("ascii")) if s[5]]
    assert len([s for s in eng if s[0] == s[2] == 0.0 or s[1] == s[3] == 0.0]) == 2
    # every tunnel has fabric under its tie-ins (spot keeps a few spikes; see docs/machine-files.md)
    assert m["tie_in_min_depth_mm"] > -0.5 * Params().tunnel.d_in_mm
    assert m["tunnels_shallow_tie_in"] <= 0.03 * m["tunnels"]


def test_the_lacing_check_is_that_of_the_figures_read_from_the_files(run):
    _, m, _ = run
    checks = {c["figure"]: c for c in m["lacing_targets"]}
    for figure, c in checks.items():
        assert c["value"] == m[figure] and c["met"] == (c["value"] <= c["limit"]), c
        assert bool(c["blame"]) == (not c["met"]) or figure == "lacing_over_sheet_fraction", c
    assert m["lacing_targets_missed"] == [f for f, c in checks.items() if not c["met"]]
    assert m["lacing_penetrations_in_sheet"] == len(m["lacing_penetrations_in_sheet_list"])
