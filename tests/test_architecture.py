"""The dependency direction of architecture.md, checked on every import
statement (module level and inside functions): tui -> jobs -> controller/embroform."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    # embroform is pure: no other package, no devices, no database, no UI.
    "embroform": {"controller", "jobs", "tui", "textual", "serial", "usb", "sqlite_utils", "sqlite3"},
    "controller": {"jobs", "tui", "textual"},
    "jobs": {"tui", "textual"},
}


def imported_roots(path: Path) -> set[tuple[str, int]]:
    tree = ast.parse(path.read_text("utf-8"), filename=str(path))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                found.add((alias.name.split(".")[0], node.lineno))
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.add((node.module.split(".")[0], node.lineno))
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module":
            if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                found.add((node.args[0].value.split(".")[0], node.lineno))
    return found


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_dependency_direction(package: str) -> None:
    files = sorted((REPO / package).rglob("*.py"))
    assert files, f"package {package} has no modules"
    violations = [
        f"{f.relative_to(REPO)}:{line} imports {root}"
        for f in files
        for root, line in sorted(imported_roots(f))
        if root in FORBIDDEN[package]
    ]
    assert not violations, "dependency rule broken:\n" + "\n".join(violations)


def test_checker_sees_function_level_imports(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text("def f():\n    import jobs.db\n    from tui import app\n")
    assert {r for r, _ in imported_roots(src)} == {"jobs", "tui"}
