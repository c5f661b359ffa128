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


def host_modules_imported(path: Path) -> set[str]:
    """Every dani_hil module ``path`` imports; ``from dani_hil import x`` counts as dani_hil.x."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "dani_hil":
                names.update(f"dani_hil.{alias.name}" for alias in node.names)
            else:
                names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return {n for n in names if n == "dani_hil" or n.startswith("dani_hil.")}


def test_host_modules_imported_sees_every_form(tmp_path: Path) -> None:
    sample = tmp_path / "m.py"
    sample.write_text(
        "import os, dani_hil.driver\nfrom dani_hil import mission, errors\n"
        "from dani_hil.protocol.messages import Hello\n"
    )
    assert host_modules_imported(sample) == {
        "dani_hil.driver",
        "dani_hil.mission",
        "dani_hil.errors",
        "dani_hil.protocol.messages",
    }


def test_mock_imports_only_protocol_from_host() -> None:
    allowed = ("dani_hil.protocol", "dani_hil.errors", "dani_hil.limits")
    for path in python_files("mock_device"):
        for name in host_modules_imported(path):
            ok = any(name == a or name.startswith(a + ".") for a in allowed)
            assert ok, f"{path.relative_to(ROOT)} imports {name}"
