"""Segmenting a large mesh on a simplified copy: labels carried back stay disks and flatten within bound."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.flatten import flatten
from embroform.mesh import load_mesh
from embroform.params import Params
from embroform.segment import segment
from embroform.segment.coarse import _face_ring, join_fragments, simplify, unpinch
from embroform.segment.topology import build_topology, chart_shape
from tests.conftest import shared_mesh
from tests.geometry.helpers import assert_all_disks, primitive


def test_a_cut_off_piece_joins_the_neighbour_it_shares_most_edges_with():
    mesh = primitive("icosphere", subdivisions=2)
    topo = build_topology(mesh.vertices, mesh.faces)
    labels = (topo.centroids[:, 2] > 0).astype(np.int64)  # two caps
    stray = int(np.argmax(topo.centroids[:, 2]))  # a face deep inside cap 1 given label 0
    labels[stray] = 0
    out = join_fragments(topo, labels)
    assert out[stray] == 1 and np.array_equal(np.delete(out, stray), np.delete(labels, stray))
    assert_all_disks(mesh, out)


def test_a_patch_touching_itself_at_a_vertex_gives_a_fan_away():
    mesh = primitive("icosphere", subdivisions=2)
    topo = build_topology(mesh.vertices, mesh.faces)
    ring = _face_ring(topo, 0)
    assert len(ring) >= 5 and set(ring.tolist()) == set(np.flatnonzero((topo.faces == 0).any(axis=1)).tolist())
    labels = np.zeros(topo.n_faces, dtype=np.int64)
    labels[[ring[1], ring[3]]] = 1  # label 0 passes v twice: a pinch
    assert not chart_shape(topo, labels == 0).is_disk
    out = unpinch(topo, labels)
    assert_all_disks(mesh, out)


def test_the_simplified_copy_is_closed_and_remembers_where_its_faces_came_from():
    mesh = primitive("icosphere", subdivisions=4)
    topo = build_topology(mesh.vertices, mesh.faces)
    coarse, birth = simplify(topo, 1000)
    assert abs(coarse.n_faces - 1000) <= 10 and len(birth) == coarse.n_faces
    assert len(np.unique(birth)) == len(birth) and birth.max() < topo.n_faces
    # a face of the copy lies where the face it was made from lies
    gap = np.linalg.norm(coarse.centroids - topo.centroids[birth], axis=1)
    assert np.median(gap) < 3 * np.median(coarse.edge_lengths)


def test_a_ring_carried_back_from_the_copy_is_split_into_disks_on_the_full_mesh():
    from embroform.params import SegmentParams
    from embroform.progress import NEVER, no_progress
    from embroform.segment.charts import Segmenter
    from embroform.segment.grow import DualGraph

    mesh = primitive("icosphere", subdivisions=3)
    topo = build_topology(mesh.vertices, mesh.faces)
    z = topo.centroids[:, 2]
    labels = np.where(z > 0.4, 0, np.where(z < -0.4, 2, 1)).astype(np.int64)  # two caps and the band between
    assert len(chart_shape(topo, labels == 1).loops) == 2
    out = Segmenter(topo, DualGraph(topo), SegmentParams(), 0, no_progress, NEVER).refine(labels)
    assert_all_disks(mesh, out)
    assert out.max() + 1 >= 4  # the band became at least two patches


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_subdivided_knight_segmented_on_a_copy_gives_disks_that_flatten_as_well_as_its_own():
    params = Params().replace(segment={"coarse_above": 10_000, "coarse_faces": 6_000})
    mesh = load_mesh(shared_mesh("decimated-knight.off"), params.mesh)  # subdivided to 16 000 faces
    assert len(mesh.faces) > params.segment.coarse_above
    seg = segment(mesh, params.segment, seed=0)
    assert_all_disks(mesh, seg.labels)
    assert seg.n_patches > 1  # charts invalid on the full mesh are split even past max_patches, as in segment()
    flat = flatten(mesh, seg, params.flatten)
    # the full mesh segmented itself gives 25 patches at RMS 0.038 (README); the copy 27 at 0.025
    assert flat.rms_edge_error <= 0.038
    assert flat.flipped == 0 and flat.self_crossing == 0


def test_the_copy_s_error_fraction_must_be_a_fraction():
    from embroform.errors import ParamsError

    for bad in (0.0, -0.5, 1.5):
        with pytest.raises(ParamsError, match="coarse_rms_fraction"):
            Params().replace(segment={"coarse_rms_fraction": bad})
    assert Params().replace(segment={"coarse_rms_fraction": 1.0}).segment.coarse_rms_fraction == 1.0
