"""``embroform dashboard``: options, and which backend each starts (the app itself is not run)."""

from __future__ import annotations

import pytest

import tui.app
from tui.cli import main


def test_help_describes_the_mock_and_demo_modes(capsys) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["dashboard", "--help"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert "--mock" in out and "--demo" in out and "command palette" in out


@pytest.mark.parametrize("flag, kind", [("--demo", "FakeBackend"), ("--mock", "JobsBackend")])
def test_each_mode_builds_its_backend(flag, kind, tmp_path, monkeypatch) -> None:
    seen = []
    monkeypatch.setattr(tui.app, "run_dashboard", lambda backend, **kw: seen.append(backend))
    assert main(["--data-dir", str(tmp_path), "dashboard", flag, "--workers", "0"]) == 0
    (backend,) = seen
    assert type(backend).__name__ == kind
    if kind == "JobsBackend":
        assert (tmp_path / "jobs.db").is_file()
        assert sorted(backend.machines) == ["embroidery", "laser"]
        backend.close()


def test_without_mock_real_machines_are_not_configured_yet(tmp_path, capsys) -> None:
    assert main(["--data-dir", str(tmp_path), "dashboard"]) != 0
    assert "--mock" in capsys.readouterr().err
