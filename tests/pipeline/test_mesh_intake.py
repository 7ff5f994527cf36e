"""Mesh intake: the shared meshes that must be accepted or refused, and each
defect on a generated mesh, with its message."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from embroform.errors import MeshError
from embroform.mesh import _nonmanifold_vertices, _split_bowties, genus, load_mesh, mesh_from_arrays
from embroform.params import MeshParams
from tests.conftest import shared_mesh


@pytest.mark.parametrize(
    "name, faces",
    [("spot.obj", 5856), ("bunny.off", 6966), ("decimated-knight.off", 1000), ("fandisk.obj", 12946)],
)
def test_accepts_closed_shared_meshes(name: str, faces: int) -> None:
    mesh = load_mesh(shared_mesh(name), MeshParams(subdivide=0))
    assert mesh.n_faces == faces
    tm = mesh.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent
    assert tm.volume > 0, "faces must point outward"
    assert len(tm.split(only_watertight=False)) == 1


def test_spot_uv_seams_are_welded() -> None:
    mesh = load_mesh(shared_mesh("spot.obj"))
    assert len(mesh.vertices) == 2930
    assert any("welded" in r for r in mesh.repairs)


@pytest.mark.parametrize(
    "name, expected",
    [
        ("teapot.obj", ["not closed", "6 holes", "4 separate bodies"]),
        ("suzanne.obj", ["non-manifold edges", "not closed", "3 separate bodies"]),
        ("camelhead.off", ["not closed", "1 hole"]),
    ],
)
def test_refuses_open_or_multi_body_meshes(name: str, expected: list[str]) -> None:
    with pytest.raises(MeshError) as info:
        load_mesh(shared_mesh(name))
    text = str(info.value)
    for part in expected:
        assert part in text
    assert "--repair" in info.value.hint


def box(**kw) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=(1.0, 2.0, 3.0), **kw)


def test_generated_box_is_accepted_and_oriented_outward() -> None:
    b = box()
    m = mesh_from_arrays(b.vertices, b.faces[:, ::-1])  # inverted winding on input
    assert m.to_trimesh().volume == pytest.approx(6.0)
    assert "turned faces outward" in m.repairs


def test_hole_is_reported_with_its_length() -> None:
    b = trimesh.creation.icosphere(subdivisions=2)
    with pytest.raises(MeshError, match=r"not closed: 1 hole with a boundary [0-9.]+ units long"):
        mesh_from_arrays(b.vertices, b.faces[1:])


def test_repair_fills_a_small_hole() -> None:
    b = trimesh.creation.icosphere(subdivisions=5)  # one face is well under 5 % of the size
    m = mesh_from_arrays(b.vertices, b.faces[1:], repair=True)
    assert any("filled 1 hole" in r for r in m.repairs)
    assert m.to_trimesh().is_watertight


def test_repair_does_not_fill_a_large_hole() -> None:
    b = trimesh.creation.icosphere(subdivisions=2)
    keep = b.triangles_center[:, 2] < 0.5  # cut the cap away: a big hole
    with pytest.raises(MeshError, match="not closed") as info:
        mesh_from_arrays(b.vertices, b.faces[keep], repair=True)
    assert "--repair kept the largest body" in info.value.hint


def test_two_bodies_refused_then_repaired() -> None:
    a = trimesh.creation.icosphere(subdivisions=2)
    s = trimesh.creation.icosphere(subdivisions=1, radius=0.2)
    both = trimesh.util.concatenate([a, s.apply_translation((3, 0, 0))])
    with pytest.raises(MeshError, match="2 separate bodies"):
        mesh_from_arrays(both.vertices, both.faces)
    m = mesh_from_arrays(both.vertices, both.faces, repair=True)
    assert m.n_faces == len(a.faces)
    assert any("kept the largest of 2 bodies" in r for r in m.repairs)


def test_non_manifold_edge() -> None:
    b = box()
    extra = trimesh.creation.box(extents=(1.0, 2.0, 3.0)).apply_translation((1.0, 0, 0))
    # Two boxes sharing a face region through one common edge-fin: add a fin triangle.
    v = np.vstack([b.vertices, [[5.0, 5.0, 5.0]]])
    e0, e1 = b.faces[0, 0], b.faces[0, 1]
    f = np.vstack([b.faces, [[e0, e1, len(v) - 1]]])
    with pytest.raises(MeshError, match="non-manifold edges"):
        mesh_from_arrays(v, f)
    del extra


def test_non_manifold_vertex() -> None:
    a = trimesh.creation.icosphere(subdivisions=1)
    top = int(np.argmax(a.vertices[:, 2]))
    b = a.copy()
    b.apply_translation(-2 * a.vertices[top] * np.array([0, 0, 1]))  # b's bottom touches a's top
    bottom = int(np.argmin(b.vertices[:, 2]))
    v = np.vstack([a.vertices, b.vertices])
    fb = b.faces + len(a.vertices)
    fb[fb == bottom + len(a.vertices)] = top
    f = np.vstack([a.faces, fb])
    with pytest.raises(MeshError, match="non-manifold vertices"):
        mesh_from_arrays(v, f)


def test_a_pinched_sphere_parts_at_its_pinch() -> None:
    # the bottom vertex of a sphere made one with the top: one body whose two fans touch at one point
    a = trimesh.creation.icosphere(subdivisions=2)
    top, bottom = int(np.argmax(a.vertices[:, 2])), int(np.argmin(a.vertices[:, 2]))
    f = np.where(a.faces == bottom, top, a.faces)
    assert list(_nonmanifold_vertices(f, len(a.vertices))) == [top]
    v, parted, n = _split_bowties(a.vertices, f)
    assert n == 1 and len(v) == len(a.vertices) + 1
    assert len(_nonmanifold_vertices(parted, len(v))) == 0
    assert np.array_equal(v[-1], v[top])  # the copy sits where the vertex was
    assert (parted == len(v) - 1).sum() == (a.faces == bottom).sum()  # one fan moved to it, whole
    assert genus(parted) == 0  # a sphere again


def test_the_cow_is_refused_then_parted_at_its_pinch_by_repair() -> None:
    with pytest.raises(MeshError) as info:
        load_mesh(shared_mesh("cow.obj"), MeshParams(subdivide=0))
    assert "1 non-manifold vertices where separate surface sheets touch at one point" in str(info.value)
    assert "part surface sheets that touch at a vertex" in info.value.hint
    mesh = load_mesh(shared_mesh("cow.obj"), MeshParams(subdivide=0), repair=True)
    assert "parted the surface sheets touching at 1 vertex (one copy of the vertex per sheet)" in mesh.repairs
    tm = mesh.to_trimesh()
    assert tm.is_watertight and tm.volume > 0 and len(tm.split(only_watertight=False)) == 1
    assert genus(mesh.faces) == 0 and mesh.n_faces == 5804


def test_nan_coordinates() -> None:
    b = box()
    v = b.vertices.copy()
    v[3, 1] = np.nan
    with pytest.raises(MeshError, match="NaN or infinite"):
        mesh_from_arrays(v, b.faces)


def test_zero_volume() -> None:
    # A closed but flat "pillow": two coincident triangles fans facing opposite ways.
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]])
    with pytest.raises(MeshError):
        mesh_from_arrays(v, f)


def test_face_limit() -> None:
    b = trimesh.creation.icosphere(subdivisions=3)
    with pytest.raises(MeshError, match="more than the limit of 100"):
        mesh_from_arrays(b.vertices, b.faces, params=MeshParams(max_faces=100))


def test_degenerate_and_duplicate_faces_dropped() -> None:
    b = box()
    f = np.vstack([b.faces, b.faces[:2], [[0, 0, 1]]])
    m = mesh_from_arrays(b.vertices, f)
    assert m.n_faces == 12
    assert any("duplicate" in r for r in m.repairs) and any("degenerate" in r for r in m.repairs)


@pytest.mark.parametrize("content, match", [(b"", "is empty"), (b"garbage that is not a mesh\n", "could not be read|no triangles")])
def test_unreadable_files(tmp_path, content: bytes, match: str) -> None:
    p = tmp_path / "bad.obj"
    p.write_bytes(content)
    with pytest.raises(MeshError, match=match):
        load_mesh(p)


def test_missing_and_unknown_format(tmp_path) -> None:
    with pytest.raises(MeshError, match="does not exist"):
        load_mesh(tmp_path / "nope.obj")
    p = tmp_path / "mesh.xyz"
    p.write_text("1 2 3\n")
    with pytest.raises(MeshError, match="not in a mesh format"):
        load_mesh(p)


@pytest.mark.parametrize("ext", ["stl", "ply", "off", "glb", "obj"])
def test_reads_every_format(tmp_path, ext: str) -> None:
    b = trimesh.creation.icosphere(subdivisions=2)
    p = tmp_path / f"sphere.{ext}"
    b.export(p)
    m = load_mesh(p)
    assert m.n_faces == len(b.faces)
    assert m.to_trimesh().is_watertight


def test_torus_refused_at_intake_with_its_genus(tmp_path) -> None:
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.35)
    with pytest.raises(MeshError, match="genus 1") as info:
        mesh_from_arrays(torus.vertices, torus.faces)
    assert "1 handle" in info.value.message and "genus 0" in info.value.hint
    path = tmp_path / "ring.stl"
    torus.export(path)
    with pytest.raises(MeshError, match="genus 1"):
        load_mesh(path)


def test_genus_of_a_sphere_and_a_box_is_zero() -> None:
    from embroform.mesh import genus

    assert genus(trimesh.creation.icosphere(subdivisions=2).faces) == 0
    assert genus(box().faces) == 0
