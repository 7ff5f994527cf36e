"""Splitting a patch for the lacing: kept only when the layout laces less (fandisk, short schedules)."""

from __future__ import annotations

import pytest

from embroform.flatten import flatten
from embroform.graph import build_graph
from embroform.layout import lacing_split, layout
from embroform.layout.lacing import v_blockers
from embroform.layout.stage import prepare
from embroform.mesh import load_mesh
from embroform.params import Params
from embroform.segment import segment
from tests.conftest import shared_mesh

SHORT = {"anneal_max_iter": 300, "spanning_trees": 2, "workers": 1, "lacing_split_gain": 0.05}


@pytest.fixture(scope="module")
def fandisk():
    """fandisk at the default segmentation, laid out with a short schedule (it packs without splitting)."""
    params = Params().replace(layout=SHORT)
    mesh = load_mesh(shared_mesh("fandisk.obj"), params.mesh)
    seg = segment(mesh, params.segment, seed=params.seed)
    flat = flatten(mesh, seg, params.flatten)
    graph = build_graph(mesh, seg)
    return mesh, flat, graph, layout(flat, graph, mesh, params), params


def _cost(lay) -> float:
    """The lacing cost in mesh units (what a split is judged by)."""
    return lay.lacing_cost_mm / lay.scale_mm_per_unit


@pytest.mark.timeout(300)
def test_a_split_that_frees_a_corner_is_kept_when_it_laces_less(fandisk):
    mesh, flat, graph, lay, params = fandisk
    assert len(lay.seams_without_v)
    hinges = prepare(flat, graph, mesh, params).hinges
    lengths = {bd.index: bd.length for bd in graph.boundaries}
    ranked = v_blockers(hinges, lay.pruned, lay.seams_without_v, lengths)
    tried = [b for b, _charge in ranked[: params.layout.lacing_split_candidates]]
    got = lacing_split(lay, flat, graph, mesh, params, params)
    assert got is not None
    out, flat2, graph2, seg2, line = got
    assert line.startswith("for the lacing: ") and any(f"along boundary {b} " in line for b in tried)
    assert len(flat2.patches) == len(flat.patches) + 1 == seg2.n_patches
    assert flat2.rms_edge_error == pytest.approx(flat.rms_edge_error, rel=1e-9)  # both parts keep their uv
    assert out.overlap_area_mm2 == 0.0 and out.n_patches == len(flat2.patches)
    assert _cost(out) <= (1 - params.layout.lacing_split_gain) * _cost(lay)
    assert out.object_max_dim_mm >= params.layout.lacing_split_min_size * lay.object_max_dim_mm
    # asked for more than the split gives, nothing is split
    demanding = params.replace(layout={"lacing_split_gain": 1 - 0.99 * _cost(out) / _cost(lay)})
    assert lacing_split(lay, flat, graph, mesh, demanding, demanding) is None
