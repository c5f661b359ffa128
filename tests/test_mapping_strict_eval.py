"""The strict map scores against a scene's geometry, on hand-built maps counted by hand; the
geometry file the mock writes and `dani-hil map eval` reading it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.mapping.evaluate import evaluate_map, evaluate_strict_classes, solid_cells
from dani_hil.mapping.files import FREE, OCCUPIED, UNKNOWN, grid_from_classes, save_map
from dani_hil.mapping.truth_geometry import SceneGeometry, load_geometry


def square(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], float)


def test_a_cell_that_only_touches_an_edge_is_not_solid() -> None:
    # A box exactly on cell edges (x 0.2..0.4, y 0.2..0.3): its two cells, not their neighbours.
    geometry = SceneGeometry(1.0, 0.5, (square(0.2, 0.2, 0.4, 0.3),))
    solid = solid_cells(geometry, (5, 10), 0.1, (0.0, 0.0))
    assert sorted(zip(*np.nonzero(solid), strict=True)) == [(2, 2), (2, 3)]
    # Shifted by half a cell it covers parts of 3 x 2 cells.
    shifted = SceneGeometry(1.0, 0.5, (square(0.25, 0.15, 0.45, 0.25),))
    solid = solid_cells(shifted, (5, 10), 0.1, (0.0, 0.0))
    assert sorted(zip(*np.nonzero(solid), strict=True)) == [
        (1, 2), (1, 3), (1, 4), (2, 2), (2, 3), (2, 4),
    ]  # fmt: skip
    # The room's walls lie on cell edges: only cells beyond them are solid.
    room = solid_cells(geometry, (7, 12), 0.1, (-0.1, -0.1))
    assert room[0].all() and room[-1].all() and room[:, 0].all() and room[:, -1].all()
    assert not room[1, 1:-1].any() and not room[1:-1, 1].any()


def test_an_oblique_edge_marks_the_cells_it_crosses() -> None:
    # A triangle under the diagonal y = x from (0.1, 0.1) to (0.4, 0.4): the diagonal crosses
    # three cells' interiors; the cells above it touch it at a corner only.
    triangle = np.array([[0.1, 0.1], [0.4, 0.1], [0.4, 0.4]])
    solid = solid_cells(SceneGeometry(0.5, 0.5, (triangle,)), (5, 5), 0.1, (0.0, 0.0))
    assert sorted(zip(*np.nonzero(solid), strict=True)) == [
        (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3),
    ]  # fmt: skip


def hand_map() -> np.ndarray:
    """10 x 5 cells on the room 1.0 x 0.5 m: the bottom row drawn as wall, rows 1..3 of
    columns 1..8 free, one false obstacle at (row 2, col 5)."""
    m = np.full((5, 10), UNKNOWN, np.int8)
    m[1:4, 1:9] = FREE
    m[0, :] = OCCUPIED
    m[2, 5] = OCCUPIED
    return m


def test_hand_counted_strict_scores() -> None:
    scores = evaluate_strict_classes(hand_map(), 0.1, (0.0, 0.0), SceneGeometry(1.0, 0.5))
    # Precision: the 10 bottom cells border the solid row below the room; the false one does
    # not: 10/11. Recall: solid within two cells of free = row -1 and row 5 over cols -1..10
    # (12 each) and cols -1 and 10 over rows 0..4 (5 each): 34; detected (an occupied cell
    # within two) = row -1 (12) and rows 0..2 of cols -1 and 10 (3 + 3): 18.
    assert scores.counts["solid_beside_free"] == 34
    assert scores.counts["solid_beside_free_detected"] == 18
    assert scores.strict_precision == round(10 / 11, 6)
    assert scores.strict_recall == round(18 / 34, 6)
    p, r = 10 / 11, 18 / 34
    assert scores.strict_f1 == pytest.approx(2 * p * r / (p + r), abs=1e-6)
    # Distances: the ten wall cells' centres are 0.05 m from y = 0, the false one 0.25 m.
    assert scores.surface_distance_median_m == pytest.approx(0.05)
    assert scores.surface_distance_p90_m == pytest.approx(0.05)
    assert scores.surface_within_0_05_m == round(10 / 11, 6)
    assert scores.surface_within_0_10_m == round(10 / 11, 6)


def test_a_wall_drawn_a_cell_in_front_fails_precision_and_distance() -> None:
    # The same wall drawn on the second row (0.15 m from y = 0): not within a cell of solid.
    m = np.full((5, 10), UNKNOWN, np.int8)
    m[2:4, 1:9] = FREE
    m[1, :] = OCCUPIED
    scores = evaluate_strict_classes(m, 0.1, (0.0, 0.0), SceneGeometry(1.0, 0.5))
    # only the end cells (cols 0 and 9) touch the side walls' solid
    assert scores.strict_precision == 0.2
    assert scores.surface_within_0_10_m == 0.2
    assert scores.surface_distance_median_m == pytest.approx(0.15)


def test_an_empty_map_has_no_scores_and_evaluate_map_carries_them() -> None:
    empty = evaluate_strict_classes(
        np.full((5, 10), UNKNOWN, np.int8), 0.1, (0.0, 0.0), SceneGeometry(1.0, 0.5)
    )
    assert empty.strict_precision is None and empty.strict_recall is None
    assert empty.strict_f1 is None and empty.surface_distance_median_m is None
    grid = grid_from_classes(hand_map(), 0.1, (0.0, 0.0))
    truth = grid_from_classes(np.full((5, 10), FREE, np.int8), 0.1, (0.0, 0.0))
    assert evaluate_map(grid, truth).strict is None
    with_geometry = evaluate_map(grid, truth, geometry=SceneGeometry(1.0, 0.5)).strict
    assert with_geometry is not None and with_geometry.strict_precision == round(10 / 11, 6)


def test_bad_geometry_files_are_one_line_errors(tmp_path: Path) -> None:
    bad = tmp_path / "bad.geometry.json"
    bad.write_text('{"room_m": [1.0]}')
    with pytest.raises(ConfigError, match="not a scene geometry"):
        load_geometry(bad)
    bad.write_text("{")
    with pytest.raises(ConfigError, match="invalid JSON"):
        load_geometry(bad)
    bad.write_text('{"room_m": [1, -1], "obstacles": []}')
    with pytest.raises(ConfigError, match="room must be positive"):
        load_geometry(bad)


def test_the_mock_writes_the_geometry_and_map_eval_reads_it(tmp_path: Path) -> None:
    truth_dir = tmp_path / "truth"
    subprocess.run(
        [sys.executable, "-m", "mock_device", "truth", "paper-2", "--resolution", "0.1",
         "--out", str(truth_dir)], capture_output=True, text=True, check=True, timeout=60,
    )  # fmt: skip
    geometry = load_geometry(truth_dir / "truth.geometry.json")
    assert (geometry.width_m, geometry.height_m) == (6.0, 4.0) and len(geometry.obstacles) >= 1
    # a map that holds exactly the true solid cells inside the room, the rest free
    solid = solid_cells(geometry, (40, 60), 0.1, (0.0, 0.0))
    classes = np.where(solid, OCCUPIED, FREE).astype(np.int8)
    save_map(grid_from_classes(classes, 0.1, (0.0, 0.0)), tmp_path / "map.npz")
    done = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "map", "eval", str(tmp_path / "map.npz"),
         "--truth", str(truth_dir / "truth.yaml")], capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    strict = json.loads(done.stdout)["strict"]
    assert strict["strict_precision"] == 1.0
    # the room's walls are not drawn (they lie beyond the map's cells): found by the next
    # solid cells only where the boxes are; the room walls beside free cells are missed
    assert 0.0 < strict["strict_recall"] < 1.0
    explicit = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "map", "eval", str(tmp_path / "map.npz"),
         "--truth", str(truth_dir / "truth.yaml"), "--geometry", str(tmp_path / "nope.json")],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert explicit.returncode == 1 and len(explicit.stderr.strip().splitlines()) == 1


NEW_SCENES = ("grazing-wall", "two-rooms", "hall-boxes", "split-room")


@pytest.mark.parametrize("name", NEW_SCENES)
def test_the_scene_files_for_new_shapes_are_solvable_and_their_solid_lies_in_the_truth(
    name: str,
) -> None:
    from mock_device.scene import DEFAULT_ROBOT_RADIUS_M, load_scene, path_exists
    from mock_device.truth import geometry_json, truth_grid

    scene = load_scene(str(Path(__file__).parent / "scenes" / f"{name}.toml"))
    assert path_exists(scene, DEFAULT_ROBOT_RADIUS_M + 0.05)
    geometry = SceneGeometry.from_dict(json.loads(geometry_json(scene)))
    touched, origin = truth_grid(scene, 0.1)
    solid = solid_cells(geometry, touched.shape, 0.1, origin)
    # the strict solid is the truth grid's occupied cells less those that only touch an edge;
    # the truth grid samples edges every res / 8 and misses a cell an edge clips by less (the
    # oblique wall clips two corners by 2 mm), which the exact test counts
    assert int((solid & ~touched).sum()) <= 2
    assert 0 < int((touched & ~solid).sum()) < int(touched.sum())
