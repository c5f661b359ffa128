"""Map accuracy against truth on a hand-counted case, across origins and resolutions; and the
`dani-hil map` command run as a subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dani_hil.mapping.evaluate import evaluate_map
from dani_hil.mapping.files import FREE, OCCUPIED, UNKNOWN, grid_from_classes, save_map
from dani_hil.mapping.grid import OccupancyGrid


def truth_classes() -> np.ndarray:
    """5 x 6 cells: the bottom row a wall, the rest free."""
    t = np.full((5, 6), FREE, np.int8)
    t[0, :] = OCCUPIED
    return t


def map_classes() -> np.ndarray:
    """Saw three free cells above the wall's left part, one wall cell, one false obstacle."""
    m = np.full((5, 6), UNKNOWN, np.int8)
    m[1, 0:3] = FREE
    m[0, 0] = OCCUPIED
    m[3, 5] = OCCUPIED
    return m


# Counted by hand: precision 1/2; walls seen = row 0 cols 0..3 (border the free cells), found =
# cols 0, 1 (near the map's wall cell): recall 2/4; free core = rows 2..4 (18 cells), observed
# only (3, 5), wrongly: free accuracy 0/1; coverage (3 + 1)/24.
EXPECTED = {
    "occupied_precision": 0.5,
    "occupied_recall": 0.5,
    "occupied_f1": 0.5,
    "free_accuracy": 0.0,
    "coverage": round(4 / 24, 6),
}


def scores_of(map_grid: OccupancyGrid, truth: OccupancyGrid) -> dict[str, object]:
    return evaluate_map(map_grid, truth).to_dict()


def test_hand_counted_scores() -> None:
    got = scores_of(
        grid_from_classes(map_classes(), 0.1, (0.0, 0.0)),
        grid_from_classes(truth_classes(), 0.1, (0.0, 0.0)),
    )
    assert {k: got[k] for k in EXPECTED} == EXPECTED
    counts = got["counts"]
    assert isinstance(counts, dict)
    assert counts["walls_seen"] == 4 and counts["walls_found"] == 2
    assert counts["occupied_matched"] == 1 and counts["truth_free"] == 24


def test_alignment_by_world_coordinates_origin_extent_and_resolution() -> None:
    truth = grid_from_classes(truth_classes(), 0.1, (0.0, 0.0))
    # The map on a bigger grid whose origin is 3 cells left and 2 below.
    big = np.full((9, 11), UNKNOWN, np.int8)
    big[2:7, 3:9] = map_classes()
    shifted = grid_from_classes(big, 0.1, (-0.3, -0.2))
    assert {k: scores_of(shifted, truth)[k] for k in EXPECTED} == EXPECTED
    # A truth twice as fine (each cell 2 x 2) gives the same scores.
    fine = grid_from_classes(np.kron(truth_classes(), np.ones((2, 2), np.int8)), 0.05, (0.0, 0.0))
    assert {k: scores_of(shifted, fine)[k] for k in EXPECTED} == EXPECTED


def test_perfect_map_and_empty_map() -> None:
    truth = grid_from_classes(truth_classes(), 0.1, (1.0, 2.0))
    perfect = scores_of(truth.copy(), truth)
    assert perfect["occupied_precision"] == 1.0 and perfect["occupied_recall"] == 1.0
    assert perfect["coverage"] == 1.0 and perfect["free_accuracy"] == 1.0
    empty = scores_of(OccupancyGrid.empty(0.6, 0.5, 0.1, (1.0, 2.0)), truth)
    assert empty["occupied_precision"] is None and empty["occupied_recall"] is None
    assert empty["coverage"] == 0.0


def dani_hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "map", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


@pytest.fixture()
def saved(tmp_path: Path) -> Path:
    save_map(grid_from_classes(map_classes(), 0.1, (0.0, 0.0)), tmp_path / "map.npz")
    save_map(grid_from_classes(truth_classes(), 0.1, (0.0, 0.0)), tmp_path / "truth.yaml")
    return tmp_path


def test_cli_eval_convert_show(saved: Path) -> None:
    conv = dani_hil("convert", str(saved / "map.npz"), str(saved / "map.yaml"))
    assert conv.returncode == 0, conv.stderr
    assert (saved / "map.pgm").exists()
    result = dani_hil("eval", str(saved / "map.yaml"), "--truth", str(saved / "truth.yaml"))
    assert result.returncode == 0, result.stderr
    got = json.loads(result.stdout)
    assert {k: got[k] for k in EXPECTED} == EXPECTED
    show = dani_hil("show", str(saved / "truth.yaml"), "--color", "never")
    assert show.returncode == 0, show.stderr
    lines = show.stdout.splitlines()
    assert lines[4] == "######"  # the wall is the bottom row, drawn last
    assert lines[0] == "......"
    coloured = dani_hil("show", str(saved / "map.npz"), "--color", "always", "--width", "3")
    assert coloured.returncode == 0 and "\x1b[38;2;" in coloured.stdout and "▀" in coloured.stdout


def test_cli_errors_are_one_line(saved: Path) -> None:
    missing = dani_hil("eval", str(saved / "nope.yaml"), "--truth", str(saved / "truth.yaml"))
    assert missing.returncode == 1
    assert len(missing.stderr.strip().splitlines()) == 1 and "nope.yaml" in missing.stderr
    bad_suffix = dani_hil("convert", str(saved / "map.npz"), str(saved / "map.bmp"))
    assert bad_suffix.returncode == 1 and "unknown map format" in bad_suffix.stderr
    no_truth = dani_hil("eval", str(saved / "map.npz"))
    assert no_truth.returncode == 2 and len(no_truth.stderr.strip().splitlines()) == 1


def test_terminal_downsampling_keeps_thin_walls() -> None:
    from dani_hil.cli.map import downsample_classes

    classes = np.full((4, 6), FREE, np.int8)
    classes[:, 4] = OCCUPIED  # a one-cell wall
    classes[0:2, 0:2] = UNKNOWN
    small = downsample_classes(classes, 2)
    assert small.tolist() == [[UNKNOWN, FREE, OCCUPIED], [FREE, FREE, OCCUPIED]]
