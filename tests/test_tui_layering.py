"""The screen never touches the link: only the controller modules import the driver."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

TUI = Path(__file__).resolve().parents[1] / "dani_hil" / "tui"
SCREEN_MODULES = [
    "app",
    "screens",
    "panels",
    "grid_view",
    "grid_render",
    "model",
    "controller",
    "telemetry",
    "feed",
    "synthetic",
]
LINK_MODULES = ("serial", "dani_hil.driver", "dani_hil.transport", "pymodbus")


def imported_modules(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("module", SCREEN_MODULES)
def test_screen_modules_import_nothing_that_talks_to_the_robot(module: str) -> None:
    names = imported_modules(TUI / f"{module}.py")
    bad = sorted(n for n in names if n.startswith(LINK_MODULES))
    assert not bad, f"dani_hil/tui/{module}.py imports {bad}"


def test_the_monitor_controller_is_where_the_driver_is_used() -> None:
    assert any(n.startswith("dani_hil.driver") for n in imported_modules(TUI / "monitor.py"))
    listed = set(SCREEN_MODULES) | {"monitor", "live_map", "__init__"}
    assert {p.stem for p in TUI.glob("*.py")} == listed, "classify new tui modules here"
