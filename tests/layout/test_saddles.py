"""The saddle diagnosis that explains why a crumpled mesh does not pack."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from embroform.errors import LayoutError, MeshError, ParamsError
from embroform.mesh import load_mesh, mesh_from_arrays, saddle_advice, saddle_fraction
from embroform.params import MeshParams, Params
from embroform.segment.topology import vertex_angle_sums
from tests.conftest import shared_mesh


def test_angle_sums_of_a_cube_and_a_flat_grid():
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    sums = np.degrees(vertex_angle_sums(box.vertices, box.faces))
    assert np.allclose(sums, 270.0)  # eight cone corners, no saddle
    flat = trimesh.creation.box((1.0, 1.0, 1.0)).subdivide()
    inner = np.degrees(vertex_angle_sums(flat.vertices, flat.faces))
    assert np.isclose(inner, 360.0).sum() == len(flat.vertices) - 8  # face and edge midpoints are flat
    assert saddle_fraction(mesh_from_arrays(box.vertices, box.faces, "box")) == 0.0


def test_a_saddle_vertex_is_counted():
    # a vertex ringed by six neighbours going up and down: a monkey-saddle-like crown, sum > 370 degrees
    ring = [(np.cos(a), np.sin(a), 0.8 * (-1) ** k) for k, a in enumerate(np.linspace(0, 2 * np.pi, 7)[:-1])]
    v = np.array([(0.0, 0.0, 0.0), *ring])
    f = np.array([(0, 1 + k, 1 + (k + 1) % 6) for k in range(6)])
    assert np.degrees(vertex_angle_sums(v, f))[0] > 370.0


def test_the_knight_is_diagnosed_and_spot_is_not():
    knight = load_mesh(shared_mesh("decimated-knight.off"), MeshParams(subdivide=0))
    spot = load_mesh(shared_mesh("spot.obj"))
    assert saddle_fraction(knight) > 0.4 and saddle_fraction(spot) < 0.05
    assert "saddles" in saddle_advice(knight) and saddle_advice(spot) == ""


def test_a_crumpled_mesh_is_subdivided_until_smooth_and_a_smooth_one_is_left_alone():
    raw = load_mesh(shared_mesh("decimated-knight.off"), MeshParams(subdivide=0))
    knight = load_mesh(shared_mesh("decimated-knight.off"))
    assert knight.subdivisions == 2 and knight.n_faces == 16 * raw.n_faces
    assert saddle_fraction(knight) < MeshParams().smooth_saddle_fraction
    assert saddle_advice(knight) == ""
    # close to the file's surface: under 0.5 % on average, under 5 % at the sharpest tips
    assert 0 < knight.deviation_mean < 0.005 and knight.deviation_mean < knight.deviation < 0.05
    assert "Loop-subdivided 2 times" in knight.repairs[-1]
    tm = knight.to_trimesh()
    assert tm.is_watertight and tm.is_winding_consistent and tm.volume > 0
    spot = load_mesh(shared_mesh("spot.obj"))
    assert spot.subdivisions == 0 and spot.n_faces == 5856 and spot.deviation == 0.0


def test_automatic_subdivision_stops_at_its_face_limit_and_says_so():
    knight = load_mesh(shared_mesh("decimated-knight.off"), MeshParams(auto_subdivide_max_faces=10_000))
    assert knight.subdivisions == 1 and knight.n_faces == 4000
    assert "stopped short of 5% saddles by the 10000 face limit" in knight.repairs[-1]


def test_subdivision_levels_can_be_forced_and_are_bounded():
    box = trimesh.creation.box((1.0, 1.0, 1.0))
    once = mesh_from_arrays(box.vertices, box.faces, "box", MeshParams(subdivide=1))
    assert once.subdivisions == 1 and once.n_faces == 48
    with pytest.raises(MeshError, match="more than the limit of 100"):
        mesh_from_arrays(box.vertices, box.faces, "box", MeshParams(subdivide=2, max_faces=100))
    for bad in (-1, 5, 1.5, True):
        with pytest.raises(ParamsError, match="mesh.subdivide"):
            Params().replace(mesh={"subdivide": bad})


def test_a_labels_file_keeps_the_file_faces(tmp_path):
    from embroform.pipeline import run_pipeline

    labels = tmp_path / "labels.txt"
    labels.write_text("\n".join("0" for _ in range(1000)))
    with pytest.raises(MeshError, match="cannot also be subdivided"):
        run_pipeline(shared_mesh("decimated-knight.off"), tmp_path / "a", Params().replace(mesh={"subdivide": 1}),
                     until="mesh", labels_path=labels)
    run_pipeline(shared_mesh("decimated-knight.off"), tmp_path / "b", Params(), until="mesh", labels_path=labels)
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["faces"] == 1000


@pytest.mark.timeout(120)
def test_the_unpackable_knight_says_why(tmp_path):
    from embroform.pipeline import run_pipeline

    params = Params().replace(mesh={"subdivide": 0}, layout={"anneal_max_iter": 100, "spanning_trees": 2, "workers": 1, "split": "never"})
    with pytest.raises(LayoutError) as err:
        run_pipeline(shared_mesh("decimated-knight.off"), tmp_path / "out", params, until="layout")
    assert "saddles" in err.value.hint and "--split auto" in err.value.hint
    assert "--subdivide 2" in err.value.hint
    # the failed run leaves its figures and why it stopped
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["stages"] == ["mesh", "segment", "flatten", "graph"] and m["failed"]["stage"] == "layout"
    assert m["failed"]["message"] == err.value.message and "saddles" in m["failed"]["hint"]
    assert m["mesh_saddle_fraction"] > 0.4 and m["failed"]["cancelled"] is False
    assert (tmp_path / "out" / "flat_patches.json").exists()  # the stages before are kept
