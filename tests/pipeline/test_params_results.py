"""Params (the paper's defaults, overrides, round trip) and result save/load."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass

import numpy as np
import pytest

from embroform.errors import Cancelled, ParamsError
from embroform.params import CRITERIA, HOOPS, Params, parse_hoop
from embroform.progress import CancelToken
from embroform.results import load_result, save_result


def test_paper_defaults() -> None:
    p = Params()
    assert (p.hoop.width_mm, p.hoop.height_mm) == (260.0, 400.0)
    assert (p.tunnel.width_mm, p.tunnel.stitch_gap_mm, p.tunnel.length_mm) == (3.0, 0.8, 3.2)
    assert (p.tunnel.d_in_mm, p.tunnel.d_out_mm, p.tunnel.skirt_margin_mm, p.tunnel.detour_offset_mm) == (2.0, 2.0, 1.5, 0.8)
    assert (p.points.top_fraction, p.points.max_spacing_mm, p.points.window_mesh_units) == (0.10, 20.0, 3)
    assert (p.layout.spanning_trees, p.layout.anneal_t0, p.layout.anneal_cooling, p.layout.anneal_max_iter) == (20, 1.0, 0.995, 5000)
    assert (p.areas.anneal_t0, p.areas.anneal_cooling, p.areas.anneal_max_iter) == (1.0, 0.99, 3000)
    assert p.material_preset.engrave.power_pct == 2.0 and p.material_preset.engrave.frequency_hz == 500.0
    assert p.clearance_mm == pytest.approx(7.0)
    assert [CRITERIA[k].max_spacing_mm for k in ("top10", "top10-20mm", "top10-10mm")] == [None, 20.0, 10.0]


def test_params_frozen_and_replace() -> None:
    p = Params()
    with pytest.raises(FrozenInstanceError):
        p.seed = 3  # type: ignore[misc]
    q = p.replace(layout={"anneal_max_iter": 10}, seed=4)
    assert q.layout.anneal_max_iter == 10 and q.seed == 4 and q.layout.anneal_cooling == 0.995
    assert p.layout.anneal_max_iter == 5000
    assert Params.from_dict(q.to_dict()) == q


def test_hoops() -> None:
    assert parse_hoop("bernina-jumbo") is HOOPS["bernina-jumbo"]
    h = parse_hoop("150x200")
    assert (h.name, h.width_mm, h.height_mm) == ("custom", 150.0, 200.0)
    for bad in ("0x10", "axb", "huge"):
        with pytest.raises(ParamsError):
            parse_hoop(bad)


def test_unknown_material() -> None:
    with pytest.raises(ParamsError, match="Unknown material"):
        Params(material="steel")


@dataclass(frozen=True)
class _Inner:
    a: np.ndarray
    n: int


@dataclass(frozen=True)
class _Outer:
    items: tuple[_Inner, ...]
    table: dict[str, float]
    grid: np.ndarray
    note: str | None = None


def test_result_round_trip(tmp_path) -> None:
    r = _Outer((_Inner(np.arange(3), 1), _Inner(np.eye(2), 2)), {"k": 1.5}, np.zeros((2, 3)), None)
    files = save_result(r, tmp_path, "r")
    assert [f.name for f in files] == ["r.json", "r.npz"]
    back = load_result(_Outer, tmp_path, "r")
    assert back.items[1].n == 2 and np.array_equal(back.items[1].a, np.eye(2))
    assert back.table == {"k": 1.5} and back.grid.shape == (2, 3) and back.note is None
    assert not list(tmp_path.glob(".*")), "no temporary files left behind"
    with pytest.raises(TypeError):
        load_result(_Inner, tmp_path, "r")


def test_cancel_token_polls_its_check_function() -> None:
    calls = []
    tok = CancelToken(check_fn=lambda: calls.append(1) or len(calls) >= 2, interval=1)
    tok.check()
    with pytest.raises(Cancelled):
        tok.check()
    assert tok.cancelled
