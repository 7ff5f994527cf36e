"""The command line: help, the run command, and one-paragraph errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import shared_mesh
from tui.cli import main


def test_help_lists_every_command(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    for cmd in ("run", "example", "--data-dir"):
        assert cmd in out


def test_run_help_names_the_developable_option(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--developable" in out and "developable_hausdorff" in out


def test_run_until_mesh_writes_metrics(tmp_path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["-q", "run", "example:pebble", "--out", str(out), "--until", "mesh"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["stages"] == ["mesh"]
    assert metrics["faces"] == 1280
    assert set(metrics["timings_s"]) == {"mesh", "total"}
    assert (out / "mesh.json").exists() and (out / "mesh.npz").exists()


def test_run_says_when_it_subdivided_the_mesh_and_obeys_subdivide(tmp_path, capsys) -> None:
    knight = str(shared_mesh("decimated-knight.off"))
    assert main(["run", knight, "--out", str(tmp_path / "a"), "--until", "mesh"]) == 0
    out = capsys.readouterr().out
    assert "mesh: Loop-subdivided 2 times (16000 faces)" in out
    assert main(["run", knight, "--out", str(tmp_path / "b"), "--until", "mesh", "--subdivide", "0"]) == 0
    assert "Loop-subdivided" not in capsys.readouterr().out
    assert json.loads((tmp_path / "b" / "metrics.json").read_text())["faces"] == 1000
    assert main(["run", knight, "--out", str(tmp_path / "c"), "--until", "mesh", "--subdivide", "1"]) == 0
    assert json.loads((tmp_path / "c" / "metrics.json").read_text())["mesh_subdivisions"] == 1


def one_line(err: str) -> str:
    """An error paragraph as one line: the command line wraps it wherever a long path ends."""
    return " ".join(err.split())


def test_refused_mesh_is_one_paragraph_without_traceback(tmp_path, capsys) -> None:
    code = main(["run", str(shared_mesh("teapot.obj")), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2
    assert err.startswith("error: The mesh 'teapot' cannot become a pull-up object")
    assert "Traceback" not in err
    assert "\n\n" not in err.strip()


def test_debug_shows_the_exception(tmp_path) -> None:
    from embroform.errors import MeshError

    with pytest.raises(MeshError):
        main(["--debug", "run", str(shared_mesh("camelhead.off")), "--out", str(tmp_path / "o")])


@pytest.mark.parametrize(
    "argv, text",
    [
        (["--hoop", "banana"], "Unknown hoop 'banana'"),
        (["--set", "layout"], "is not GROUP.KEY=VALUE"),
        (["--set", "nosuch.x=1"], "Unknown parameter group 'nosuch'"),
        (["--set", "layout.nosuch=1"], "Unknown parameter in 'layout'"),
        (["--size-mm", "-5"], "must be positive"),
        (["--set", "mesh.subdivide=1.5"], "mesh.subdivide must be a whole number"),
        (["--developable", "--set", "developable.max_displacement=0.2"], "developable.max_displacement must be a fraction"),
    ],
)
def test_bad_options_are_refused(tmp_path, capsys, argv, text) -> None:
    code = main(["run", "example:egg", "--out", str(tmp_path / "o"), *argv])
    assert code == 2
    assert text in one_line(capsys.readouterr().err)


def test_missing_mesh(tmp_path, capsys) -> None:
    assert main(["run", str(tmp_path / "none.obj"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in one_line(capsys.readouterr().err)


def test_unknown_example(tmp_path, capsys) -> None:
    assert main(["run", "example:dragon", "--out", str(tmp_path / "o")]) == 2
    assert "no built-in example 'dragon'" in one_line(capsys.readouterr().err)


def test_console_module_runs(tmp_path) -> None:
    p = subprocess.run([sys.executable, "-m", "tui", "example", "cone", "--out", str(tmp_path / "c.obj")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "c.obj").read_text().startswith("# EmbroForm built-in example 'cone'")
