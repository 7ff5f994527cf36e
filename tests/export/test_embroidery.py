"""Embroidery files: golden bytes, read-back checks, long floats, refusals, atomic writing."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pyembroidery
import pytest

from embroform.export import MachineFiles, centre_design, tie_in_depths, write_machine_files
from embroform.export.decode import decode_dst, decode_exp, decode_jef
from embroform.export.embroidery import (
    ENCODER_SETTINGS,
    FORMATS,
    encode_verified,
    float_limit_mm,
    plan_units,
    to_pattern,
    verify,
)
from embroform.export.errors import ExportError, FormatRefused, VerificationError
from embroform.export.laser import contour_rings
from embroform.params import Hoop, Params
from embroform.stitches import StitchKind as K
from embroform.stitches import TunnelSpec, build_stitch_plan

from .designs import circle_tunnels, long_float_plan, short_plan, small_plan, zigzag_lacing

GOLDEN = Path(__file__).parent / "golden"
UPDATE = os.environ.get("EMBROFORM_UPDATE_GOLDEN") == "1"
P = Params()
GOLDEN_FILES = [
    "design.exp", "design.inf", "design.dst",
    "cut.gcode", "engrave.gcode", "frame.gcode", "pattern.dxf", "pattern.svg",
]  # fmt: skip
SHORT_FILES = ["design.exp", "design.inf", "design.dst", "design.jef"]


@pytest.fixture(scope="module")
def small_files(tmp_path_factory) -> tuple[Path, MachineFiles]:
    out = tmp_path_factory.mktemp("small")
    plan, contour = small_plan()
    return out, write_machine_files(out, plan, contour, P)


@pytest.fixture(scope="module")
def short_files(tmp_path_factory) -> tuple[Path, MachineFiles]:
    out = tmp_path_factory.mktemp("short")
    plan, contour = short_plan()
    return out, write_machine_files(out, plan, contour, P)


def _golden(path: Path, golden: Path) -> None:
    data = path.read_bytes()
    if UPDATE:
        golden.parent.mkdir(parents=True, exist_ok=True)
        golden.write_bytes(data)
    assert data == golden.read_bytes(), f"{path.name} differs from {golden}"


@pytest.mark.parametrize("name", GOLDEN_FILES)
def test_golden_files_small(small_files, name):
    _golden(small_files[0] / name, GOLDEN / "small" / name)


@pytest.mark.parametrize("name", SHORT_FILES)
def test_golden_files_short_floats(short_files, name):
    _golden(short_files[0] / name, GOLDEN / "short" / name)


def test_short_floats_keep_every_verified_format(short_files):
    _, mf = short_files
    assert mf.figures["formats_written"] == ["exp", "dst", "jef"]
    assert mf.figures["longest_float_mm"] < 12.7


def test_small_design_writes_exp_dst_jef_and_refuses_pes_vp3(small_files):
    out, mf = small_files
    names = sorted(p.name for p in mf.paths)
    assert names == sorted([*GOLDEN_FILES, "laser.pdf"])
    assert mf.figures["formats_written"] == ["exp", "dst"]
    assert set(mf.refused) == {"jef", "pes", "vp3"}
    assert "cut the lacing" in mf.refused["jef"]
    for fmt in ("pes", "vp3"):
        assert not (out / f"design.{fmt}").exists()
        assert "no " in mf.refused[fmt] and "decoder" in mf.refused[fmt]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary leftovers


@pytest.mark.parametrize(
    "design, fmt, decoder",
    [
        ("small", "exp", decode_exp),
        ("small", "dst", decode_dst),
        ("short", "dst", decode_dst),
        ("short", "jef", decode_jef),
    ],
)
def test_every_file_read_back_matches_the_plan(small_files, short_files, design, fmt, decoder):
    out, mf = small_files if design == "small" else short_files
    d = decoder((out / f"design.{fmt}").read_bytes())
    plan = mf.plan
    want = plan_units(plan)[plan.kinds == K.STITCH]
    assert np.array_equal(d.penetrations(), want)
    moving = np.isin(d.kinds, (K.STITCH, K.JUMP))
    assert np.abs(d.deltas[moving]).max() <= FORMATS[fmt].max_move_units
    assert d.count(K.COLOR_CHANGE) == 1
    st = np.flatnonzero(d.kinds == K.STITCH)
    n_lace = mf.plan.figures["lacing_stitches"]
    lacing = d.kinds[st[0] : st[n_lace - 1]]
    assert K.TRIM not in lacing.tolist() and K.COLOR_CHANGE not in lacing.tolist()
    pos = d.xy[moving]
    centre = (pos.min(axis=0) + pos.max(axis=0)) / 20.0
    assert np.hypot(*centre) <= 0.1  # centred on the hoop centre (0.1 mm grid)


def test_long_floats_reach_the_machine_as_jumps_ending_in_one_stitch(tmp_path):
    plan, contour = long_float_plan(60.0)
    mf = write_machine_files(tmp_path, plan, contour, P)
    d = decode_exp((tmp_path / "design.exp").read_bytes())
    st = np.flatnonzero(d.kinds == K.STITCH)
    n_lace = mf.plan.figures["lacing_stitches"]
    between = [d.kinds[a + 1 : b] for a, b in zip(st[: n_lace - 1], st[1:n_lace], strict=True)]
    assert all(set(r.tolist()) <= {K.JUMP} for r in between)  # only jumps between two penetrations
    longest = max(len(r) for r in between)
    lace = plan_units(mf.plan)[mf.plan.kinds == K.STITCH][:n_lace]
    axis = np.abs(np.diff(lace, axis=0)).max()
    assert axis > 500  # the 60 mm float
    assert longest == int(np.ceil(axis / 127)) - 1  # as many jumps as needed, then one stitch
    # DST would need 4 jumps in a row (read as a trim) and JEF any jump: both refused.
    assert "dst" in mf.refused and "cut the lacing" in mf.refused["dst"]
    assert "jef" in mf.refused and "cut the lacing" in mf.refused["jef"]
    assert not (tmp_path / "design.dst").exists() and not (tmp_path / "design.jef").exists()


def test_dst_keeps_floats_needing_two_jumps():
    limit = float_limit_mm(FORMATS["dst"])
    assert limit == pytest.approx(36.3)
    plan, contour = long_float_plan(34.0)
    plan, _, _ = centre_design(plan, contour_rings(contour))
    data, figures = encode_verified(plan, "dst", P.hoop)
    d = decode_dst(data)
    st = np.flatnonzero(d.kinds == K.STITCH)
    n_lace = plan.figures["lacing_stitches"]
    gaps = np.diff(st[:n_lace]) - 1
    assert gaps.max() == 2  # two jump records then the stitch: no trim
    with pytest.raises(FormatRefused):
        encode_verified(centre_design(*long_float_plan(40.0)[:1], [contour])[0], "dst", P.hoop)


def _encode_with(plan, writer, **settings) -> bytes:
    buf = io.BytesIO()
    pyembroidery.EmbPattern.write_embroidery(
        writer, to_pattern(plan), buf, {**ENCODER_SETTINGS, **settings}
    )
    return buf.getvalue()


@pytest.mark.parametrize(
    "settings",
    [
        {"long_stitch_contingency": pyembroidery.CONTINGENCY_LONG_STITCH_NONE},
        {"encode": False},
        {"max_stitch": 10_000},
        {"tie_on": pyembroidery.CONTINGENCY_TIE_ON_THREE_SMALL},
    ],
)
def test_the_check_catches_pyembroidery_settings_that_corrupt_floats(settings):
    plan, contour = long_float_plan(60.0)
    plan, _, _ = centre_design(plan, contour_rings(contour))
    data = _encode_with(plan, pyembroidery.ExpWriter, **settings)
    with pytest.raises(VerificationError):
        verify(decode_exp(data), plan, FORMATS["exp"], P.hoop)


def test_the_check_catches_a_tampered_file():
    plan, contour = small_plan()
    plan, _, _ = centre_design(plan, contour_rings(contour))
    data, _ = encode_verified(plan, "exp", P.hoop)
    i, seen_stitch = 0, False
    while not (seen_stitch and data[i : i + 2] == b"\x80\x04"):  # first jump after a lacing stitch
        seen_stitch = seen_stitch or data[i] != 0x80
        i += 4 if data[i] == 0x80 else 2
    tampered = (
        data[:i] + b"\x80\x80\x07\x00" + data[i + 4 :]
    )  # a jump inside the lacing becomes a trim
    with pytest.raises(VerificationError, match="trim"):
        verify(decode_exp(tampered), plan, FORMATS["exp"], P.hoop)


def test_design_outside_the_hoop_is_refused_and_nothing_is_written(tmp_path):
    plan, contour = small_plan()
    small_hoop = P.replace(hoop=Hoop("tiny", 50.0, 50.0))
    with pytest.raises(ExportError, match="outside the 50 x 50 mm field"):
        write_machine_files(tmp_path / "out", plan, contour, small_hoop)
    assert not (tmp_path / "out").exists()


def test_off_centre_design_is_recentred_with_its_contour(tmp_path):
    plan, contour = small_plan()
    offset = np.array([12.34, -7.0])
    mf = write_machine_files(tmp_path, plan.translated(offset), contour + offset, P)
    assert mf.figures["recentre_mm"] == pytest.approx([-12.3, 7.0], abs=0.051)
    x0, y0, x1, y1 = mf.plan.needle_extent()
    assert abs(x0 + x1) / 2 <= 0.05 and abs(y0 + y1) / 2 <= 0.05
    # The contour moved with the plan: the tie-ins are still d_in inside it.
    assert mf.figures["tie_in_min_depth_mm"] == pytest.approx(P.tunnel.d_in_mm, abs=0.1)
    assert mf.figures["tunnels_shallow_tie_in"] == 0


def test_unknown_format_is_an_error(tmp_path):
    plan, contour = small_plan()
    with pytest.raises(ExportError, match="Unknown"):
        write_machine_files(tmp_path, plan, contour, P, formats=("exp", "xyz"))


def test_inf_lists_the_two_thread_colours(small_files):
    out, mf = small_files
    data = (out / "design.inf").read_bytes()
    assert int.from_bytes(data[12:16], "big") == 2
    assert (
        bytes.fromhex(mf.plan.colours[0][1:]) in data
        and bytes.fromhex(mf.plan.colours[1][1:]) in data
    )


def test_the_check_reads_the_dst_header():
    plan, contour = small_plan()
    plan, _, _ = centre_design(plan, contour_rings(contour))
    data, _ = encode_verified(plan, "dst", P.hoop)
    assert b"CO:  1" in data
    with pytest.raises(VerificationError, match="colour changes"):
        verify(decode_dst(data.replace(b"CO:  1", b"CO:  3", 1)), plan, FORMATS["dst"], P.hoop)
    i = data.index(b"+X:")
    wrong = data[: i + 3] + b"  999" + data[i + 8 :]
    with pytest.raises(VerificationError, match="extents"):
        verify(decode_dst(wrong), plan, FORMATS["dst"], P.hoop)


def test_tunnel_on_a_convex_corner_is_reported_shallow(tmp_path):
    square = np.array([[-30.0, -30.0], [30.0, -30.0], [30.0, 30.0], [-30.0, 30.0]])
    diag = np.array([1.0, 1.0]) / np.sqrt(2)
    tunnels = [
        TunnelSpec([30.0, 30.0], diag, [-diag[1], diag[0]], 0),  # on the corner
        TunnelSpec([-30.0, 0.0], [-1.0, 0.0], [0.0, -1.0], 0),  # on an edge
    ]
    lace = np.array([[35.0, 38.0], [-38.0, 5.0], [-38.0, -5.0]])
    plan = build_stitch_plan(lace, np.ones(3, bool), tunnels, P)
    mf = write_machine_files(tmp_path, plan, square, P)
    depths = tie_in_depths(mf.plan, mf.rings)
    assert sorted(np.round(depths, 2).tolist()) == [0.28, 2.0]
    assert mf.figures["tunnels_shallow_tie_in"] == 1


def test_cancel_stops_before_anything_is_written(tmp_path):
    from embroform.errors import Cancelled
    from embroform.progress import CancelToken

    plan, contour = small_plan()
    token = CancelToken()
    token.cancel("test")
    with pytest.raises(Cancelled):
        write_machine_files(tmp_path / "out", plan, contour, P, cancel=token)
    assert not (tmp_path / "out").exists()
    xy, mask = zigzag_lacing()
    with pytest.raises(Cancelled):
        build_stitch_plan(xy, mask, circle_tunnels(), P, cancel=token)
