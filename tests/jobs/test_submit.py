"""Submissions: batches, and refusals at submit time with nothing queued."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import trimesh

from jobs import queue
from jobs.errors import SubmitError


def _nothing_queued(db):
    assert db.jobs() == []
    assert not (db.data_dir / "jobs").exists() or not any((db.data_dir / "jobs").iterdir())


def test_single_job_copies_mesh_into_its_folder(db, meshes):
    sub = queue.submit(db, [meshes / "ball.obj"], roots=[meshes], material="tpu", hoop="260x400", priority=3)
    assert sub.batch_id is None and len(sub.job_ids) == 1
    job = db.job(sub.job_ids[0])
    assert job["folder"] == f"jobs/{job['id']:06d}-{job['mesh_sha256'][:12]}"
    copy = db.data_dir / job["mesh_file"]
    assert copy.read_bytes() == (meshes / "ball.obj").read_bytes()
    assert copy.name == "mesh.obj"
    assert (job["material"], job["hoop"], job["priority"], job["state"]) == ("tpu", "260x400", 3, "queued")
    assert [s["name"] for s in db.steps(job["id"])] == ["compute", "laser_cut", "stabiliser", "engrave", "embroider", "wash"]


def test_folder_and_glob_are_batches(db, meshes):
    sub = queue.submit(db, [meshes], roots=[meshes])
    assert sub.batch_id and len(sub.job_ids) == 2
    assert {j["batch_id"] for j in db.jobs()} == {sub.batch_id}
    sub2 = queue.submit(db, [str(meshes / "*.obj")], roots=[meshes])
    assert sub2.batch_id not in (None, sub.batch_id) and len(sub2.job_ids) == 1


def test_user_file_name_never_becomes_a_file_name(db, tmp_path):
    weird = tmp_path / "in"
    weird.mkdir()
    trimesh.creation.icosphere(subdivisions=1).export(weird / "..; rm -rf ~ .obj")
    job = db.job(queue.submit(db, [weird / "..; rm -rf ~ .obj"], roots=[weird]).job_ids[0])
    assert Path(job["mesh_file"]).name == "mesh.obj"
    assert job["name"] == "..; rm -rf ~ "


def _garbage(d: Path) -> Path:
    (d / "garbage.obj").write_bytes(b"\x00\xffnot a mesh at all")
    return d / "garbage.obj"


def _empty(d: Path) -> Path:
    (d / "empty.stl").write_bytes(b"")
    return d / "empty.stl"


def _open(d: Path) -> Path:
    trimesh.Trimesh(*_open_box()).export(d / "open.obj")
    return d / "open.obj"


def _text(d: Path) -> Path:
    (d / "notes.txt").write_text("hello")
    return d / "notes.txt"


@pytest.mark.parametrize(
    "make, match",
    [(_garbage, "refused"), (_empty, "refused"), (_open, "refused"), (_text, "not a mesh file")],
    ids=["unreadable", "empty", "open-mesh", "wrong-extension"],
)
def test_bad_mesh_is_refused(db, meshes, make, match):
    bad = make(meshes)
    with pytest.raises(SubmitError, match=match):
        queue.submit(db, [meshes / "ball.obj", bad], roots=[meshes])
    _nothing_queued(db)


def _open_box():
    box = trimesh.creation.box()
    return box.vertices, box.faces[:-2]


def test_missing_file_is_refused(db, meshes):
    with pytest.raises(SubmitError, match="does not exist"):
        queue.submit(db, [meshes / "nope.obj"], roots=[meshes])
    _nothing_queued(db)


@pytest.mark.parametrize("opt, match", [({"material": "cardboard"}, "Unknown material"),
                                        ({"hoop": "enormous"}, "Unknown hoop"),
                                        ({"until": "magic"}, "Unknown stage")])
def test_bad_option_is_refused(db, meshes, opt, match):
    with pytest.raises(SubmitError, match=match):
        queue.submit(db, [meshes], roots=[meshes], **opt)
    _nothing_queued(db)


def test_path_outside_allowed_folders_is_refused(db, meshes, tmp_path):
    other = tmp_path / "elsewhere"
    other.mkdir()
    trimesh.creation.icosphere(subdivisions=1).export(other / "x.obj")
    with pytest.raises(SubmitError, match="outside the folders"):
        queue.submit(db, [meshes / "ball.obj", other / "x.obj"], roots=[meshes])
    # a symlink inside the allowed folder that points outside it is refused too
    (meshes / "link.obj").symlink_to(other / "x.obj")
    with pytest.raises(SubmitError, match="outside"):
        queue.submit(db, [meshes / "link.obj"], roots=[meshes])
    with pytest.raises(SubmitError, match="outside"):
        queue.submit(db, [meshes / ".." / "elsewhere" / "x.obj"], roots=[meshes])
    _nothing_queued(db)


def test_roots_from_environment(db, meshes, tmp_path, monkeypatch):
    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", str(tmp_path / "nowhere"))
    with pytest.raises(SubmitError, match="outside"):
        queue.submit(db, [meshes / "ball.obj"])
    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", f"{tmp_path / 'nowhere'}{os.pathsep}{meshes}")
    assert queue.submit(db, [meshes / "ball.obj"]).job_ids


def test_empty_folder_and_unmatched_glob(db, tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(SubmitError, match="no mesh files"):
        queue.submit(db, [tmp_path / "empty"], roots=[tmp_path])
    with pytest.raises(SubmitError, match="matches no file"):
        queue.submit(db, [str(tmp_path / "*.ply")], roots=[tmp_path])
    _nothing_queued(db)


def test_mesh_changed_after_the_check_is_refused(db, meshes):
    mesh = queue.check_mesh(meshes / "ball.obj", [meshes])
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "ball.obj")
    with pytest.raises(SubmitError, match="changed while"):
        queue.enqueue(db, [mesh])
    _nothing_queued(db)


def test_unavailable_stage_is_refused(db, meshes, monkeypatch):
    monkeypatch.setattr(queue, "available_stages", lambda: ("mesh", "segment"))
    with pytest.raises(SubmitError, match="not available"):
        queue.submit(db, [meshes / "ball.obj"], roots=[meshes], until="export")
    _nothing_queued(db)


def test_the_recipe_of_run_is_stored_and_the_worker_builds_the_same_params(db, meshes, monkeypatch):
    from embroform.params import params_from_recipe
    from jobs.worker import job_params
    from tui.cli import build_parser, main
    from tui.cli.pipeline_cmds import recipe_from_args

    options = ["--criteria", "top10-10mm", "--size-mm", "90", "--subdivide", "1", "--seed", "7",
               "--set", "layout.anneal_max_iter=300", "--set", "stitch.machine_speed_spm=500", "--hoop", "200x200"]
    monkeypatch.setenv("EMBROFORM_MESH_ROOTS", str(meshes))
    assert main(["--data-dir", str(db.data_dir), "submit", str(meshes / "ball.obj"), *options]) == 0
    job = db.jobs()[0]
    assert job["params"]["criteria"] == "top10-10mm" and job["params"]["set"][0] == "layout.anneal_max_iter=300"
    run_args = build_parser().parse_args(["run", "x.obj", "--out", "o", *options])
    expected = params_from_recipe(recipe_from_args(run_args), hoop="200x200", material="felt")
    built = job_params(db, job)
    assert built.replace(material_settings=None) == expected
    assert (built.layout.size_mm, built.layout.anneal_max_iter, built.mesh.subdivide, built.seed) == (90.0, 300, 1, 7)


@pytest.mark.parametrize("recipe, match", [
    ({"set": ["layout.no_such_field=1"]}, "Unknown parameter in 'layout'"),
    ({"set": ["nonsense"]}, "is not GROUP.KEY=VALUE"),
    ({"criteria": "top50"}, "Unknown merge-point criteria"),
    ({"size_mm": -5}, "size"),
])
def test_a_bad_recipe_is_refused_before_anything_is_queued(db, meshes, recipe, match):
    with pytest.raises(SubmitError, match=match):
        queue.submit(db, [meshes / "ball.obj"], roots=[meshes], recipe=recipe)
    _nothing_queued(db)
