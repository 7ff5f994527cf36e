"""The saddle diagnosis that explains why a crumpled mesh does not pack."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from embroform._geometry_mesh import vertex_angle_sums
from embroform.errors import LayoutError
from embroform.mesh import load_mesh, mesh_from_arrays, saddle_advice, saddle_fraction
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
    knight = load_mesh(shared_mesh("decimated-knight.off"))
    spot = load_mesh(shared_mesh("spot.obj"))
    assert saddle_fraction(knight) > 0.4 and saddle_fraction(spot) < 0.05
    assert "saddles" in saddle_advice(knight) and saddle_advice(spot) == ""


@pytest.mark.timeout(120)
def test_the_unpackable_knight_says_why(tmp_path):
    from embroform.params import Params
    from embroform.pipeline import run_pipeline

    params = Params().replace(layout={"anneal_max_iter": 100, "spanning_trees": 2, "workers": 1})
    with pytest.raises(LayoutError) as err:
        run_pipeline(shared_mesh("decimated-knight.off"), tmp_path / "out", params, until="layout")
    assert "saddles" in err.value.hint and "--split-unpackable" in err.value.hint
    assert (tmp_path / "out" / "flat_patches.json").exists()  # the stages before are kept
