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


#: Which dani_hil packages each lower layer may import (a top-level module is its own
#: "package"). Algorithms know nothing of the mission; the mission knows no UI, no recording
#: format and no transport (a recorder reaches it through ``MissionRecorder``).
ALLOWED_HOST_IMPORTS = {
    "mapping": {"angles", "atomic_file", "errors", "limits", "mapping"},
    "planning": {"angles", "errors", "planning"},
    "robot": {"angles", "atomic_file", "errors", "robot"},
    "mission": {
        *("angles", "atomic_file", "driver", "errors", "limits", "mapping", "mission"),
        *("planning", "protocol", "robot"),
    },
}

#: Inside the mission package, the modules each module may import: one direction, from the
#: loop down to its settings (the package's __init__ only re-exports).
MISSION_MODULE_IMPORTS = {
    "setting_table": set[str](),
    "settings": {"setting_table"},
    "mapper": {"settings"},
    "report": {"settings"},
    "safety": {"settings"},
    "sweep": set[str](),
    "progress": {"settings"},
    "pilot": {"mapper", "safety", "settings"},
    "track": {"mapper", "progress", "settings"},
    "loop": {"mapper", "pilot", "progress", "settings", "sweep", "track"},
    "__init__": {"loop", "progress", "settings"},
}


def host_package(name: str) -> str:
    """``dani_hil.mapping.grid`` -> ``mapping``; ``dani_hil`` itself -> ``""``."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else ""


@pytest.mark.parametrize("package", sorted(ALLOWED_HOST_IMPORTS))
def test_lower_layers_import_only_what_is_below_them(package: str) -> None:
    files = python_files(f"dani_hil/{package}")
    assert files
    allowed = ALLOWED_HOST_IMPORTS[package]
    for path in files:
        for name in host_modules_imported(path):
            assert host_package(name) in allowed, f"{path.relative_to(ROOT)} imports {name}"


def test_mission_modules_import_one_way() -> None:
    folder = ROOT / "dani_hil" / "mission"
    assert {p.stem for p in folder.glob("*.py")} == set(MISSION_MODULE_IMPORTS)
    for path in folder.glob("*.py"):
        inside = {
            n.split(".")[2]
            for n in host_modules_imported(path)
            if n.startswith("dani_hil.mission.")
        }
        assert "dani_hil.mission" not in host_modules_imported(path) or path.stem == "__init__"
        extra = inside - MISSION_MODULE_IMPORTS[path.stem]
        assert not extra, f"{path.relative_to(ROOT)} imports dani_hil.mission.{sorted(extra)}"


def test_the_mission_lives_in_one_package() -> None:
    loose = ("mission.py", "mission_settings.py", "mission_mapping.py", "mission_report.py")
    assert not [name for name in loose if (ROOT / "dani_hil" / name).exists()]
    assert not (ROOT / "dani_hil" / "sim_scene.py").exists()
