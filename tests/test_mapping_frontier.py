"""The reported map drops the free cells on the frontier of the free region
(dani_hil.mapping.frontier): two or more unknown neighbours, the grid's edge counting as unknown."""

from __future__ import annotations

import numpy as np

from dani_hil.mapping.files import FREE, OCCUPIED, UNKNOWN, classify
from dani_hil.mapping.frontier import free_frontier, trim_free_frontier, unknown_neighbours
from dani_hil.mapping.grid import OccupancyGrid

LOG_ODDS = {".": -3.0, "#": 3.0, " ": 0.0}  # free, occupied, unknown


def grid_of(rows: list[str]) -> OccupancyGrid:
    """Rows top-down as drawn: '.' free, '#' occupied, ' ' unknown."""
    cells = np.array([[LOG_ODDS[c] for c in row] for row in reversed(rows)], np.float32)
    return OccupancyGrid(cells, 0.1, (-1.0, 2.0))


def drawn(grid: OccupancyGrid) -> list[str]:
    glyph = {FREE: ".", OCCUPIED: "#", UNKNOWN: " "}
    return ["".join(glyph[int(v)] for v in row) for row in reversed(classify(grid))]


def test_the_frontier_goes_and_a_pinhole_stays() -> None:
    grid = grid_of([
        "########",
        "#......#",
        "#.. ...#",
        "#......#",
        "#......#",
        "#....  #",
        "#..... #",
        "########",
    ])  # fmt: skip
    assert drawn(trim_free_frontier(grid)) == [
        "########",
        "#......#",  # around the pinhole: one unknown neighbour each
        "#.. ...#",
        "#......#",
        "#....  #",  # next to the unknown patch: two or three unknown neighbours
        "#....  #",
        "#....  #",
        "########",
    ]


def test_cells_beyond_the_edge_count_as_unknown() -> None:
    grid = grid_of(["....", "....", "....", "...."])
    counts = unknown_neighbours(classify(grid))
    assert counts[0, 0] == 5 and counts[0, 1] == 3 and counts[1, 1] == 0
    assert drawn(trim_free_frontier(grid)) == ["    ", " .. ", " .. ", "    "]


def test_occupied_and_unknown_cells_are_untouched_and_the_input_is_not_changed() -> None:
    grid = grid_of(["# . .", ".....", "..#..", ".....", "....."])
    before = grid.log_odds.copy()
    trimmed = trim_free_frontier(grid)
    np.testing.assert_array_equal(grid.log_odds, before)
    dropped = free_frontier(grid)
    assert dropped.any() and (classify(trimmed)[dropped] == UNKNOWN).all()
    np.testing.assert_array_equal(trimmed.log_odds[~dropped], before[~dropped])
    assert trimmed.origin_xy_m == grid.origin_xy_m and trimmed.resolution_m == grid.resolution_m


def test_a_free_region_enclosed_by_known_cells_is_kept_whole() -> None:
    grid = grid_of(["#####", "#...#", "#...#", "#...#", "#####"])
    assert not free_frontier(grid).any()
    np.testing.assert_array_equal(trim_free_frontier(grid).log_odds, grid.log_odds)


def test_two_passes_leave_two_cells_before_an_unseen_boundary_unknown() -> None:
    # a room drawn on three sides; its right side never echoed (unknown beyond the free cells)
    grid = grid_of([
        "#######   ",
        "#.......  ",
        "#........ ",
        "#........ ",
        "#.......  ",
        "#######   ",
    ])  # fmt: skip
    assert drawn(trim_free_frontier(grid, passes=2)) == [
        "#######   ",
        "#.....    ",
        "#......   ",
        "#......   ",
        "#.....    ",
        "#######   ",
    ]
    # beside a drawn wall nothing goes, however many passes
    walled = grid_of(["#####", "#...#", "#...#", "#####"])
    assert drawn(trim_free_frontier(walled, passes=3)) == drawn(walled)
