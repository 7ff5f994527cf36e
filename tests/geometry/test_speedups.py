"""The segmenter's shortcuts give what the plain computation gives, to the last bit.

The compiled kernels are compared with the vectorised formulas they replace
(kept here as the reference), and the flattening cache with flattening
afresh.
"""

from __future__ import annotations

import numpy as np
import pytest

import embroform.segment.flatcache as flatcache
from embroform.flatten import flatten_faces
from embroform.segment.arap import _max_safe_step
from embroform.segment.flatcache import FlatCache
from embroform.segment.topology import build_topology, chart_shape

from .helpers import primitive


def reference_step(uv: np.ndarray, step: np.ndarray, tris: np.ndarray) -> float:
    """The flip-free step as one vectorised computation over all triangles."""
    t0, t1, t2 = tris[:, 0], tris[:, 1], tris[:, 2]
    ea, eb = uv[t1] - uv[t0], uv[t2] - uv[t0]
    da, db = step[t1] - step[t0], step[t2] - step[t0]
    q0 = ea[:, 0] * eb[:, 1] - ea[:, 1] * eb[:, 0]
    q2 = da[:, 0] * db[:, 1] - da[:, 1] * db[:, 0]
    q1 = ea[:, 0] * db[:, 1] - ea[:, 1] * db[:, 0] + da[:, 0] * eb[:, 1] - da[:, 1] * eb[:, 0]
    dips = (q2 > 0) & (q1 < 0) & (-q1 < 2 * q2)
    bad = (q0 + q1 + q2 <= 0) | (dips & (4 * q0 * q2 - q1 * q1 <= 0))
    if not bad.any():
        return 1.0
    q0, q1, q2 = q0[bad], q1[bad], q2[bad]
    with np.errstate(divide="ignore", invalid="ignore"):
        sq = np.sqrt(np.maximum(q1 * q1 - 4 * q2 * q0, 0.0))
        quad = np.abs(q2) > 1e-14 * np.maximum(np.abs(q1), np.abs(q0))
        r1 = np.where(quad, (-q1 - sq) / (2 * q2), -q0 / q1)
        r2 = np.where(quad, (-q1 + sq) / (2 * q2), np.inf)
    roots = np.concatenate([r1, r2])
    roots = roots[np.isfinite(roots) & (roots > 0)]
    return 1.0 if len(roots) == 0 else float(min(1.0, 0.8 * roots.min()))


def grid(n: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat n x n grid of counter-clockwise triangles, slightly jittered."""
    rng = np.random.default_rng(n)
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0))
    uv = np.stack([x.ravel(), y.ravel()], axis=1) + rng.uniform(-0.2, 0.2, ((n + 1) ** 2, 2))
    v = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = v[:-1, :-1].ravel(), v[:-1, 1:].ravel(), v[1:, 1:].ravel(), v[1:, :-1].ravel()
    return uv, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


@pytest.mark.parametrize("scale", [0.0, 0.05, 0.4, 1.0, 3.0, 30.0])
def test_compiled_step_equals_the_vectorised_formula(scale):
    uv, tris = grid(12)
    rng = np.random.default_rng(int(scale * 10))
    for _ in range(20):
        step = scale * rng.normal(size=uv.shape)
        step[rng.random(len(step)) < 0.3] = 0.0  # corners that stay put
        assert _max_safe_step(uv, step, tris) == reference_step(uv, step, tris)


def test_compiled_step_on_a_collapse_and_on_nan():
    uv, tris = grid(6)
    assert _max_safe_step(uv, -uv, tris) == reference_step(uv, -uv, tris)  # every area reaches zero at 1
    step = np.zeros_like(uv)
    step[3] = np.nan
    with np.errstate(invalid="ignore"):
        assert _max_safe_step(uv, step, tris) == reference_step(uv, step, tris)


def reference_loops(half: np.ndarray) -> list[list[int]]:
    nxt = dict(zip(half[:, 0].tolist(), half[:, 1].tolist(), strict=True))
    loops, seen = [], set()
    for s in half[:, 0].tolist():
        if s not in seen:
            loop, cur = [s], nxt[s]
            while cur != s:
                loop.append(cur)
                cur = nxt[cur]
            seen.update(loop)
            loops.append(loop)
    return loops


def test_chart_shape_traces_every_loop_in_order():
    import trimesh

    from embroform.segment.topology import chart_boundary_halfedges

    torus = trimesh.creation.torus(1.0, 0.35, major_sections=24, minor_sections=8)  # intake refuses genus 1; the chart tables do not
    topo = build_topology(torus.vertices, torus.faces)
    angle = np.arctan2(topo.centroids[:, 1], topo.centroids[:, 0])
    for mask in (angle > 0.3, np.abs(angle) > 1.0, (np.abs(angle) > 1.0) & (np.abs(angle) < 2.0)):
        shape = chart_shape(topo, mask)
        assert [loop.tolist() for loop in shape.loops] == reference_loops(chart_boundary_halfedges(topo, mask))
    assert len(chart_shape(topo, angle > 0.3).loops) == 2  # a tube: one loop at each end


@pytest.fixture
def capsule_topo():
    mesh = primitive("capsule")
    return build_topology(mesh.vertices, mesh.faces)


def test_cached_flattening_is_the_fresh_one(capsule_topo):
    topo = capsule_topo
    fids = np.flatnonzero(topo.centroids[:, 2] > 0.2)
    cache = FlatCache(topo, (10, 5, False))
    first = cache.flatten(fids, 3)
    again = cache.flatten(fids.copy(), 7)
    fresh = flatten_faces(topo, fids, 7, 10, 5, False)
    assert again.index == 7 and first.index == 3
    assert np.array_equal(again.uv, fresh.uv) and np.array_equal(again.boundary, fresh.boundary)
    assert again.rms_edge_error == fresh.rms_edge_error and again.max_edge_error == fresh.max_edge_error


def test_cache_forgets_the_least_recently_used_beyond_its_limit(capsule_topo, monkeypatch):
    topo = capsule_topo
    calls = []
    real = flatcache.flatten_faces

    def counting(topo, fids, *args, **kwargs):
        calls.append(len(fids))
        return real(topo, fids, *args, **kwargs)

    monkeypatch.setattr(flatcache, "flatten_faces", counting)
    z = topo.centroids[:, 2]
    top, bottom = np.flatnonzero(z > 0.2), np.flatnonzero(z < -0.2)
    cache = FlatCache(topo, (10, 5, False), limit=len(top) + len(bottom) - 1)
    cache.flatten(top, 0)
    cache.flatten(bottom, 1)  # over the limit: the top is forgotten
    cache.flatten(bottom, 1)
    assert len(calls) == 2
    cache.flatten(top, 0)
    assert len(calls) == 3


def test_the_sameness_check_names_each_kind_of_difference():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("same_geometry", Path(__file__).resolve().parents[2] / "benchmarks" / "same_geometry.py")
    same = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(same)
    saved = {"labels": np.array([0, 0, 1]), "uv0": np.zeros((3, 2)), "vertices0": np.arange(3), "triangles0": np.array([[0, 1, 2]])}
    assert same.difference(saved, {k: v.copy() for k, v in saved.items()}) == "IDENTICAL"
    moved = dict(saved, uv0=saved["uv0"] + 1e-12)
    assert same.difference(saved, moved).startswith("labels identical, uv differ by up to 1e-12")
    assert same.difference(saved, dict(saved, labels=np.array([0, 1, 1]))) == "DIFFERENT labels on 1 faces"
    assert same.difference(saved, dict(saved, triangles0=np.array([[0, 2, 1]]))) == "DIFFERENT triangles0"
