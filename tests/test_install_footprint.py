"""matplotlib is the ``plots`` extra: everything but the sonar calibration's figure works
without it, and that command says how to get the figure."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

WITHOUT_MATPLOTLIB = """
import importlib, pkgutil, sys
sys.modules["matplotlib"] = None  # import matplotlib now raises ImportError
import dani_hil
for info in pkgutil.walk_packages(dani_hil.__path__, "dani_hil."):
    if not info.name.endswith("__main__"):
        importlib.import_module(info.name)
from dani_hil.calibration.sonar_report import plotting_available
assert not plotting_available()
from dani_hil.cli.map import main
import numpy as np
from dani_hil.mapping.files import save_npz
from dani_hil.mapping.grid import OccupancyGrid
save_npz(OccupancyGrid(np.zeros((3, 3), np.float32)), sys.argv[1] + "/m.npz")
sys.exit(main(["convert", sys.argv[1] + "/m.npz", sys.argv[1] + "/m.png"]))
"""


def test_every_module_and_the_map_png_work_without_matplotlib(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-c", WITHOUT_MATPLOTLIB, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "m.png").stat().st_size > 0


def test_calibrate_sonar_says_how_to_get_the_plot(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from dani_hil.cli.calibrate import main

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    config, out = tmp_path / "robot.toml", tmp_path / "calib"
    code = main(
        ["sonar", "--port", str(tmp_path / "ttyNONE"), "--config", str(config), "--out", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 1  # no robot there: but the warning came first, before anything moved
    assert "matplotlib is not installed" in err and "pip install 'dani-hil[plots]'" in err


def test_matplotlib_is_an_extra_not_a_dependency() -> None:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    assert not any(d.startswith("matplotlib") for d in project["dependencies"])
    assert any(d.startswith("matplotlib") for d in project["optional-dependencies"]["plots"])
