"""``--developable``: the surface moves toward piecewise developable, within its cap, and the run reports it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from embroform.errors import ParamsError
from embroform.mesh import mesh_from_arrays
from embroform.params import DevelopableParams, Params, params_from_recipe
from embroform.pipeline import run_pipeline
from embroform.segment.developable import develop, hausdorff
from tests.geometry.helpers import primitive
from tui.cli import main

SHORT = DevelopableParams(enabled=True, provisional_rms_edge_error=0.06, rounds=2, local_steps=10, hausdorff_samples=2000)


def bumpy_sphere():
    """An icosphere (1 280 faces) with six bumps: far from developable, smooth enough to flatten."""
    sphere = primitive("icosphere", subdivisions=3)
    v = np.asarray(sphere.vertices)
    bumps = 1.0 + 0.08 * np.sin(3.0 * v[:, 0]) * np.sin(3.0 * v[:, 1]) * np.sin(3.0 * v[:, 2] + 0.5)
    return mesh_from_arrays(v * bumps[:, None], sphere.faces, name="bumpy")


@pytest.fixture(scope="module")
def bumpy_developed():
    mesh = bumpy_sphere()
    return mesh, develop(mesh, SHORT, Params().segment, seed=3)


def test_the_provisional_patches_flatten_better_and_the_surface_stays_within_the_cap(bumpy_developed) -> None:
    mesh, dev = bumpy_developed
    assert dev.rms_after < 0.97 * dev.rms_before
    assert dev.steps == SHORT.rounds * SHORT.local_steps
    assert 0.5 * SHORT.max_displacement < dev.max_displacement <= SHORT.max_displacement * (1 + 1e-9)
    assert 0.0 < dev.hausdorff <= dev.max_displacement * (1 + 1e-9)
    assert dev.vertices.shape == mesh.vertices.shape and not dev.vertices.flags.writeable
    assert dev.flipped_faces == 0


def test_a_looser_cap_moves_further_and_flattens_better(bumpy_developed) -> None:
    mesh, tight = bumpy_developed
    loose = develop(mesh, DevelopableParams(**{**SHORT.__dict__, "max_displacement": 0.05}), Params().segment, seed=3)
    assert loose.max_displacement > 1.5 * tight.max_displacement
    assert loose.rms_after < tight.rms_after


def test_the_same_seed_gives_the_same_surface(bumpy_developed) -> None:
    mesh, dev = bumpy_developed
    again = develop(mesh, SHORT, Params().segment, seed=3)
    np.testing.assert_array_equal(again.vertices, dev.vertices)
    assert again.hausdorff == dev.hausdorff


def test_hausdorff_of_a_shifted_surface_is_the_shift() -> None:
    mesh = primitive("icosphere", subdivisions=2)
    v = np.asarray(mesh.vertices)
    assert hausdorff(v, v, mesh.faces, 500, 0) < 1e-12
    # a sphere grown by 2 %: every point of either surface is 0.02 from the other
    assert hausdorff(v, 1.02 * v, mesh.faces, 500, 0) == pytest.approx(0.02, rel=0.05)


@pytest.mark.parametrize(
    "setting, text",
    [
        ("developable.max_displacement=0.2", "developable.max_displacement must be a fraction of the diagonal in (0, 0.05]"),
        ("developable.max_displacement=0", "developable.max_displacement must be"),
        ("developable.provisional_rms_edge_error=0.5", "developable.provisional_rms_edge_error must be an edge error in (0, 0.2]"),
        ("developable.rounds=0", "developable.rounds must be a whole number"),
        ("developable.fidelity_weight=0", "developable.fidelity_weight must be positive"),
        ("developable.enabled=maybe", "developable.enabled must be true or false"),
    ],
)
def test_bad_values_are_refused_with_the_name_and_an_example(setting, text) -> None:
    with pytest.raises(ParamsError, match=text.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")) as err:
        params_from_recipe({"set": [setting]})
    assert "--set developable." in err.value.hint


def test_the_option_turns_it_on_and_set_reaches_its_parameters() -> None:
    assert not params_from_recipe({}).developable.enabled
    params = params_from_recipe({"developable": True, "set": ["developable.max_displacement=0.005"]})
    assert params.developable.enabled and params.developable.max_displacement == 0.005


def test_run_with_the_option_reports_the_hausdorff_distance_and_segments_the_moved_mesh(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    argv = ["run", "example:pebble", "--out", str(out), "--until", "flatten", "--developable",
            "--set", "developable.rounds=1", "--set", "developable.local_steps=5"]
    assert main(argv) == 0
    assert "developable: Hausdorff" in capsys.readouterr().out
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0.0 < metrics["developable_hausdorff"] <= 0.01
    assert metrics["developable_rms_after"] < metrics["developable_rms_before"]
    assert (out / "developable.json").exists() and (out / "developable.npz").exists()
    plain = run_pipeline(out / "example-pebble.obj", tmp_path / "plain", Params(), until="flatten").metrics
    assert "developable_hausdorff" not in plain
    assert metrics["flatten_rms_edge_error"] != plain["flatten_rms_edge_error"]  # the later stages saw the moved mesh
