"""The one tunnel geometry: the paper's figures, its boxes, and the check made when Params is made."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Point

from embroform.errors import ParamsError
from embroform.params import Params, TunnelParams, params_from_recipe
from embroform.stitches import tunnel_local_points
from embroform.tunnel import TunnelGeometry

GEO = Params().tunnel.geometry


def test_paper_defaults_and_derived_sizes() -> None:
    assert (GEO.width_mm, GEO.stitch_gap_mm, GEO.length_mm) == (3.0, 0.8, 3.2)
    assert (GEO.d_in_mm, GEO.d_out_mm, GEO.skirt_margin_mm, GEO.detour_offset_mm) == (2.0, 2.0, 1.5, 0.8)
    assert GEO.half_length_mm == pytest.approx(1.6)
    assert GEO.gaps == 4
    assert np.allclose(GEO.stations_mm, [-1.6, -0.8, 0.0, 0.8, 1.6])
    # entry and exit stitches: half a length, a skirt margin and half a gap from the centre
    assert GEO.reach_mm == pytest.approx(1.6 + 1.5 + 0.4)
    assert GEO.pass_offset_mm == pytest.approx(1.0)
    assert np.allclose(GEO.box(), [-1.6, 1.6, -2.0, 2.0])
    assert np.allclose(GEO.skirt_box, [-3.1, 3.1, -3.5, 3.5])
    assert np.allclose(GEO.box(edge=False), [-1.6, 1.6, -1.5, 1.5])
    assert GEO.spacing_mm == pytest.approx(7.0)
    assert GEO.facing_gap_mm == pytest.approx(4.0)
    assert GEO.clearance_mm == pytest.approx(7.0) == Params().clearance_mm
    assert GEO.allowance_mm == pytest.approx(4.3)
    assert GEO.shallow_tie_in_mm == pytest.approx(1.0)
    assert GEO.full_room_mm == pytest.approx(2.0)
    assert TunnelGeometry.from_params(TunnelParams()) == GEO


def test_boxes_in_the_hoop_frame() -> None:
    centre, along = np.array([[10.0, 5.0]]), np.array([[0.0, 1.0]])  # outward normal (1, 0)
    corners = GEO.corners(centre, along)
    assert corners.shape == (1, 4, 2)
    assert np.allclose(corners[0], [[8.0, 3.4], [8.0, 6.6], [12.0, 6.6], [12.0, 3.4]])
    foot, skirt = GEO.footprints(centre, along)[0], GEO.footprints(centre, along, GEO.skirt_margin_mm)[0]
    assert foot.area == pytest.approx(3.2 * 4.0) and skirt.area == pytest.approx(6.2 * 7.0)
    assert foot.contains(Point(11.9, 5.0)) and not foot.contains(Point(12.1, 5.0))
    # the entry and exit stitches lie on the string's line, just outside the tunnel's own skirt box
    for sign in (-1.0, 1.0):
        end = Point(*(centre[0] + GEO.pass_offset_mm * np.array([1.0, 0.0]) + sign * GEO.reach_mm * along[0]))
        assert not skirt.contains(end) and skirt.distance(end) == pytest.approx(0.4)
    flipped = GEO.corners(centre, along, across=np.array([[-1.0, 0.0]]))
    assert np.allclose(flipped[0, 0], [12.0, 3.4])


@pytest.mark.parametrize(
    ("length", "gap", "use"),
    [(3.0, 0.8, "tunnel.length_mm=3.2"), (2.4, 0.8, "tunnel.length_mm=3.2"), (0.8, 0.8, "tunnel.length_mm=1.6")],
)
def test_length_not_an_even_multiple_of_the_gap_is_refused_when_params_are_made(length, gap, use) -> None:
    with pytest.raises(ParamsError) as err:
        Params().replace(tunnel={"length_mm": length, "stitch_gap_mm": gap})
    assert f"tunnel length {length:g} mm is not an even multiple of the stitch gap {gap:g} mm" in err.value.message
    assert use in err.value.hint
    with pytest.raises(ParamsError, match="not an even multiple"):
        params_from_recipe({"set": [f"tunnel.length_mm={length}", f"tunnel.stitch_gap_mm={gap}"]})
    with pytest.raises(ParamsError, match="not an even multiple"):
        Params.from_dict({"tunnel": {"length_mm": length, "stitch_gap_mm": gap}})


def test_refusal_suggests_a_gap_that_works() -> None:
    with pytest.raises(ParamsError) as err:
        TunnelParams(length_mm=3.0)
    assert "tunnel.stitch_gap_mm=0.75" in err.value.hint
    assert TunnelParams(stitch_gap_mm=0.75, length_mm=3.0).geometry.gaps == 4


@pytest.mark.parametrize("field", ["length_mm", "stitch_gap_mm", "width_mm", "d_in_mm", "d_out_mm"])
def test_dimensions_must_be_positive(field) -> None:
    with pytest.raises(ParamsError, match=f"tunnel.{field} must be a positive number"):
        Params().replace(tunnel={field: 0.0})
    with pytest.raises(ParamsError, match=f"tunnel.{field} must be a positive number"):
        Params().replace(tunnel={field: "wide"})


@pytest.mark.parametrize("field", ["skirt_margin_mm", "detour_offset_mm"])
def test_margins_may_be_zero_but_not_negative(field) -> None:
    assert getattr(Params().replace(tunnel={field: 0.0}).tunnel.geometry, field) == 0.0
    with pytest.raises(ParamsError, match=f"tunnel.{field} must be zero or a positive number"):
        Params().replace(tunnel={field: -0.5})


def test_other_even_multiples_reach_the_stitches() -> None:
    tp = Params().replace(tunnel={"length_mm": 4.8}).tunnel
    assert tp.geometry.gaps == 6
    local = tunnel_local_points(tp)
    assert len(local) == 3 + 6 + 1 + 6 + 3
    assert np.allclose(np.unique(local[:, 0]), tp.geometry.stations_mm)


TUNNEL_DIMENSION = re.compile(r"\b(?:tp|tun|tunnel|tunnel_params)\.(?:width|stitch_gap|length|d_in|d_out|skirt_margin|detour_offset)_mm\b")


def test_stages_read_tunnel_dimensions_through_the_geometry() -> None:
    root = Path(__file__).resolve().parents[2] / "embroform"
    found = [
        f"{path.relative_to(root)}:{k}: {line.strip()}"
        for path in sorted(root.rglob("*.py"))
        if path.name not in ("tunnel.py", "params.py")
        for k, line in enumerate(path.read_text("utf-8").splitlines(), 1)
        if TUNNEL_DIMENSION.search(line)
    ]
    assert not found, "tunnel dimensions read beside embroform.tunnel.TunnelGeometry:\n" + "\n".join(found)
