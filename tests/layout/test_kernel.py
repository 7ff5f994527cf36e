"""The compiled annealing kernels compute what the vectorised numpy reference computes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from embroform import jit
from embroform.layout import kernel, prepare
from embroform.layout.anneal import BIG, Annealer
from embroform.params import Params

from .layout_shapes import box, random_rigid


@pytest.fixture(scope="module")
def problem_case():
    mesh, _labels, flat, graph = box((1.0, 1.5, 2.0), cells=3)
    params = Params().replace(layout={"spanning_trees": 2, "workers": 1})
    return prepare(flat, graph, mesh, params)


def _reference_move(ann: Annealer, state, e: int, delta: np.ndarray, adj: np.ndarray, ex: np.ndarray):
    """One move measured the numpy way: the reference for :func:`kernel.move` and :func:`kernel.pairs_and_cost`."""
    t, ext, dmin, ov = state
    s = ann.sub[e]
    t_n = t.copy()
    t_n[s] = np.einsum("ij,sjk->sik", delta, t[s])
    ext_n = ext.copy()
    ext_n[s] = ann.extents(t_n, s)
    size_n = ann.size_of(ext_n)
    i, j = ann.candidates(ext_n, s, ann.rest_mask[e], adj)
    d, o = ann.near_pair_terms(t_n, ext_n, size_n, i, j)
    rest = ann.rest_mask[e]
    dmin_n, ov_n = dmin.copy(), ov.copy()
    inside = ~rest
    block = inside[:, None] & rest[None, :]
    block |= block.T
    dmin_n[block] = BIG
    ov_n[block] = 0.0
    dmin_n[i, j] = dmin_n[j, i] = d
    ov_n[i, j] = ov_n[j, i] = o
    base, pen = ann.cost(size_n, dmin_n, ov_n, ex, adj)
    return t_n, ext_n, size_n, dmin_n, ov_n, base, pen, len(i)


@pytest.mark.parametrize(("objective", "fixed_scale"), [("bbox", 0.0), ("overlap", 0.0), ("bbox", 40.0)])
def test_kernels_match_the_numpy_reference_on_random_moves(problem_case, objective, fixed_scale):
    prep = problem_case
    # fixed_scale: a requested object size, so the clearance in mesh units no longer follows the box
    ann = Annealer(replace(prep.problem, fixed_scale=fixed_scale), prep.trees[0], objective)
    rng = np.random.default_rng(7)
    side = float(np.sqrt(prep.problem.area / ann.n))
    seen_overlap = seen_pairs = 0
    for _ in range(60):
        choice = np.asarray([rng.integers(len(al)) for al in ann.allowed], dtype=np.int64)
        t, ext, dmin, ov, ex, _size, _base, _pen = ann.evaluate(choice)
        t_k = np.empty_like(t)
        kernel.place(ann.tree.root, ann.k_eu, ann.k_ev, ann.k_mot, choice, t_k)
        assert np.allclose(t_k, t, atol=1e-12)
        e = int(rng.integers(len(ann.tree.edges)))
        delta = random_rigid(rng, side)
        adj = ann.adj
        ref = _reference_move(ann, (t, ext, dmin, ov), e, delta, adj, ex)
        t_n, ext_n, dmin_n, ov_n = (np.empty_like(x) for x in (t, ext, dmin, ov))
        size_n = kernel.move(t, ext, ann.sub[e], delta, ann.k_hulls, ann.k_dirs, ann.k_box, ann.k_scal, t_n, ext_n)
        base, pen = kernel.pairs_and_cost(
            t_n, ext_n, size_n, ann.in_sub[e], adj, ex, dmin, ov, ann.k_fpar, ann.k_values,
            ann.k_samples, ann.k_srange, ann.k_gsafe, ann.k_scal, dmin_n, ov_n,
        )
        assert np.allclose(t_n, ref[0], atol=1e-12)
        assert np.allclose(ext_n, ref[1], atol=1e-12)
        assert size_n == pytest.approx(ref[2], rel=1e-12)
        assert np.allclose(dmin_n, ref[3], rtol=1e-9, atol=1e-12)
        assert np.allclose(ov_n, ref[4], rtol=1e-9, atol=1e-12)
        assert base == pytest.approx(ref[5], rel=1e-12, abs=1e-15)
        assert pen == pytest.approx(ref[6], rel=1e-9, abs=1e-12)
        seen_overlap += bool(ov_n.max() > 0)
        seen_pairs += ref[7]
    # the draws did exercise sampled pairs and overlaps, not only far-apart patches
    assert seen_overlap >= 5 and seen_pairs >= 15


def test_hinge_delta_is_the_rigid_re_hinging_motion():
    rng = np.random.default_rng(3)
    for _ in range(20):
        tp, m, tc = random_rigid(rng, 5.0), random_rigid(rng, 5.0), random_rigid(rng, 5.0)
        assert np.allclose(kernel.hinge_delta(tp, m, tc), tp @ m @ np.linalg.inv(tc), atol=1e-12)


def test_kernels_still_compile_where_no_cache_folder_can_be_written(monkeypatch):
    calls = []

    def fake_njit(**options):
        calls.append(options)
        if options.get("cache"):
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x.py'")
        return lambda fn: fn

    monkeypatch.setattr(jit, "njit", fake_njit)
    f = jit.compiled(lambda x: x + 1)
    assert f(1) == 2
    assert calls == [{"cache": True, "nogil": True}, {"nogil": True}]
