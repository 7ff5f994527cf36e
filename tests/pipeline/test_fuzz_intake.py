"""Bad input: every kind of mutated mesh file ends in acceptance or one clear message.

The short version of ``benchmarks/fuzz_intake.py``: one case of each mutation,
through ``embroform run --until mesh`` and ``embroform submit`` in-process.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from embroform.errors import MeshError
from embroform.mesh import load_mesh
from tui.cli import main

_SPEC = importlib.util.spec_from_file_location(
    "fuzz_intake", Path(__file__).resolve().parents[2] / "benchmarks" / "fuzz_intake.py")
fuzz = importlib.util.module_from_spec(_SPEC)
sys.modules["fuzz_intake"] = fuzz  # dataclasses look their module up
_SPEC.loader.exec_module(fuzz)

ACCEPTED = {"intact", "zero_area", "duplicate", "flipped", "non_utf8_name"}


@pytest.mark.timeout(240)
def test_every_mutation_is_accepted_or_refused_with_a_message(tmp_path, capsys, monkeypatch) -> None:
    cases_dir = tmp_path / "cases"
    cases_dir.mkdir()
    monkeypatch.setenv("EMBROFORM_DATA", str(tmp_path / "data"))
    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", str(tmp_path))
    verdicts = {}
    for case in fuzz.make_cases(len(fuzz.MUTATIONS), seed=3, folder=cases_dir):
        path = os.fsdecode(case.path)
        for command in (["run", path, "--out", str(tmp_path / f"out-{case.name}"), "--until", "mesh"],
                        ["submit", path]):
            code = main(command)
            captured = capsys.readouterr()
            outcome = fuzz.Outcome(case, command[0], code, 0.0, captured.out + captured.err)
            verdicts[(case.mutation, command[0])] = fuzz.judge(outcome)
            assert verdicts[(case.mutation, command[0])] in ("accepted", "refused"), outcome
    for (mutation, _command), verdict in verdicts.items():
        assert (verdict == "accepted") == (mutation in ACCEPTED), (mutation, verdict)


def _sphere(tmp_path: Path, name: str) -> Path:
    path = tmp_path / name
    trimesh.creation.icosphere(subdivisions=2).export(path)
    return path


def test_a_fifo_is_refused_without_reading_it(tmp_path) -> None:
    path = tmp_path / "pipe.obj"
    os.mkfifo(path)
    with pytest.raises(MeshError, match="not a regular file"):
        load_mesh(path)


def test_a_file_name_that_is_not_utf8_is_read(tmp_path) -> None:
    sphere = _sphere(tmp_path, "sphere.stl")
    raw = os.fsencode(tmp_path) + b"/ball\xff.stl"
    with open(raw, "wb") as fh:
        fh.write(sphere.read_bytes())
    mesh = load_mesh(os.fsdecode(raw))
    assert mesh.n_faces == 320 and mesh.name == "ball\ufffd"


def test_coordinates_far_out_are_refused_by_name(tmp_path) -> None:
    sphere = trimesh.creation.icosphere(subdivisions=1)
    v = np.array(sphere.vertices)
    v[7, 2] = 1e30
    path = tmp_path / "far.obj"
    trimesh.Trimesh(v, sphere.faces, process=False).export(path)
    with pytest.raises(MeshError, match=r"1 vertices with coordinates beyond 1e\+09 units \(the first, vertex 7"):
        load_mesh(path)


def test_a_file_in_another_format_than_its_extension_says(tmp_path) -> None:
    obj = _sphere(tmp_path, "sphere.obj")
    path = tmp_path / "sphere.stl"
    path.write_bytes(obj.read_bytes())
    with pytest.raises(MeshError, match="could be read as STL") as info:
        load_mesh(path)
    assert "that format's extension" in info.value.hint
