"""STYLE.md's import rules, checked by reading every module's imports with ast."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PURE_PACKAGES = ["dani_hil/protocol", "dani_hil/mapping", "dani_hil/planning"]
FORBIDDEN_IN_PURE = {"serial", "threading", "textual", "matplotlib", "asyncio", "pymodbus"}


def imported_roots(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    roots: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            roots.add(node.module.split(".")[0])
    return roots


def python_files(folder: str) -> list[Path]:
    return sorted((ROOT / folder).rglob("*.py"))


def test_imported_roots_sees_both_import_forms(tmp_path: Path) -> None:
    sample = tmp_path / "m.py"
    sample.write_text("import serial.tools\nfrom textual.app import App\nfrom . import x\n")
    assert imported_roots(sample) == {"serial", "textual"}


@pytest.mark.parametrize("folder", PURE_PACKAGES)
def test_pure_packages_do_no_io_imports(folder: str) -> None:
    for path in python_files(folder):
        bad = imported_roots(path) & FORBIDDEN_IN_PURE
        assert not bad, f"{path.relative_to(ROOT)} imports {sorted(bad)}"


def test_host_never_imports_mock_device() -> None:
    files = python_files("dani_hil")
    assert files
    for path in files:
        assert "mock_device" not in imported_roots(path), path.relative_to(ROOT)


def test_mock_imports_only_protocol_from_host() -> None:
    allowed = ("dani_hil.protocol", "dani_hil.errors", "dani_hil.geometry")
    for path in python_files("mock_device"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                name = node.module
            elif isinstance(node, ast.Import):
                name = node.names[0].name
            else:
                continue
            if name.startswith("dani_hil") and name != "dani_hil":
                assert name.startswith(allowed), f"{path.relative_to(ROOT)} imports {name}"
