"""Importing an external segmentation (EvoDevelop's one-integer-per-face format)."""

from __future__ import annotations

import numpy as np
import pytest

from embroform.errors import LabelsError
from embroform.flatten import flatten
from embroform.labels import read_labels
from embroform.params import FlattenParams, SegmentParams
from embroform.segment import segment, segmentation_from_labels

from .helpers import primitive


def _box_face_labels(mesh):
    # one label per box side, from the face normal, with arbitrary gapped values
    from embroform.segment.topology import build_topology

    n = build_topology(mesh.vertices, mesh.faces).normals
    axis = np.argmax(np.abs(n), axis=1)
    side = axis * 2 + (n[np.arange(len(n)), axis] > 0)
    return side * 10 + 3


def test_read_labels_whitespace_and_newlines(tmp_path):
    path = tmp_path / "labels.txt"
    path.write_text("0 0 1\n2\t2\n\n3\n")
    assert read_labels(path).tolist() == [0, 0, 1, 2, 2, 3]
    assert read_labels(path).dtype == np.int64


def test_round_trip_of_builtin_segmentation(tmp_path):
    mesh = primitive("cylinder", sections=16)
    seg = segment(mesh, SegmentParams())
    path = tmp_path / "seg.txt"
    path.write_text("\n".join(str(v) for v in seg.labels.tolist()) + "\n")
    again = segmentation_from_labels(mesh, read_labels(path))
    assert again.method == "labels-file"
    assert np.array_equal(again.labels, seg.labels)
    assert flatten(mesh, again, FlattenParams()).max_edge_error < 1e-6


def test_gapped_labels_are_renumbered():
    mesh = primitive("box")
    seg = segmentation_from_labels(mesh, _box_face_labels(mesh))
    assert seg.n_patches == 6
    assert np.array_equal(np.unique(seg.labels), np.arange(6))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "is empty"),
        ("0 1 x 2", "line 1: 'x' is not an integer"),
        ("0\n1\n2.5\n", "line 3: '2.5' is not an integer"),
        ("0 -1", "label -1 is negative"),
    ],
)
def test_read_labels_errors(tmp_path, text, match):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(LabelsError, match=match) as info:
        read_labels(path)
    assert info.value.hint


def test_missing_labels_file(tmp_path):
    with pytest.raises(LabelsError, match="does not exist"):
        read_labels(tmp_path / "none.txt")


def test_wrong_count():
    mesh = primitive("box")
    with pytest.raises(LabelsError, match="give 11 values but the mesh has 12 faces"):
        segmentation_from_labels(mesh, np.zeros(11, dtype=int))


def test_negative_and_non_integer_labels():
    mesh = primitive("box")
    labels = _box_face_labels(mesh)
    labels[4] = -2
    with pytest.raises(LabelsError, match="Face 4 has the negative label -2"):
        segmentation_from_labels(mesh, labels)
    with pytest.raises(LabelsError, match="not an integer"):
        segmentation_from_labels(mesh, np.full(12, 0.5))


def test_patch_in_two_pieces_is_named():
    mesh = primitive("box")
    labels = _box_face_labels(mesh)
    first = labels[0]
    # give one face of the opposite side the label of the first side
    from embroform.segment.topology import build_topology

    n = build_topology(mesh.vertices, mesh.faces).normals
    opposite = int(np.flatnonzero(n @ n[0] < -0.5)[0])
    labels[opposite] = first
    with pytest.raises(LabelsError, match=f"Patch {first} \\(3 faces\\) is not connected"):
        segmentation_from_labels(mesh, labels)


def test_whole_closed_mesh_as_one_patch_is_refused():
    mesh = primitive("icosphere", subdivisions=1)
    with pytest.raises(LabelsError, match="Patch 0 .* closed surface with no boundary"):
        segmentation_from_labels(mesh, np.zeros(len(mesh.faces), dtype=int))


def test_ring_patch_is_refused():
    mesh = primitive("cylinder", sections=16)
    from embroform.segment.topology import build_topology

    n = build_topology(mesh.vertices, mesh.faces).normals
    labels = np.where(n[:, 2] > 0.5, 0, np.where(n[:, 2] < -0.5, 1, 2))
    with pytest.raises(LabelsError, match="Patch 2 .* 2 boundary loops"):
        segmentation_from_labels(mesh, labels)
