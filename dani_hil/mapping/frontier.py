"""The reported map's free-space frontier: a free cell with two or more unknown cells among its
eight neighbours (cells beyond the grid's edge count as unknown) is unknown again.

Why: a smooth face that the sonar only ever met at a shallow incidence never echoes (specular),
so the free cones that passed along it leave free cells against it while the face itself stays
unknown. Those free cells lie on the frontier of the free region (a straight frontier cell has
three unknown neighbours). Dropping them keeps a saved map from claiming free space right
against a wall it never saw. A free cell with a single unknown neighbour stays: that is a
pinhole between two sonar rays inside the free region, not its edge. Measured with
``python -m scripts.bench mission`` (docs/mapping-design.md). The live grid, which the planner
reads, keeps every cell. More than one pass (``passes``) leaves the free cells within that many
cells of an unseen boundary unknown: the strict scores count a wall as missed when the map
claims free space within two cells of it with no occupied cell near.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dani_hil.mapping.files import FREE, UNKNOWN, classify
from dani_hil.mapping.grid import OccupancyGrid

#: A free cell with at least this many unknown neighbours is on the frontier.
FRONTIER_UNKNOWN_NEIGHBOURS = 2


def unknown_neighbours(classes: NDArray[np.int8]) -> NDArray[np.int64]:
    """Per cell: how many of its eight neighbours are unknown (beyond the edge counts)."""
    unknown = np.pad(classes == UNKNOWN, 1, constant_values=True).astype(np.int64)
    rows, cols = classes.shape
    count = np.zeros((rows, cols), np.int64)
    for dr in range(3):
        for dc in range(3):
            if dr != 1 or dc != 1:
                count += unknown[dr : dr + rows, dc : dc + cols]
    return count


def free_frontier(grid: OccupancyGrid) -> NDArray[np.bool_]:
    """Mask of the free cells (the map files' thresholds) with at least
    ``FRONTIER_UNKNOWN_NEIGHBOURS`` unknown neighbours."""
    classes = classify(grid)
    frontier: NDArray[np.bool_] = classes == FREE
    frontier &= unknown_neighbours(classes) >= FRONTIER_UNKNOWN_NEIGHBOURS
    return frontier


def trim_free_frontier(grid: OccupancyGrid, passes: int = 1) -> OccupancyGrid:
    """A copy of ``grid`` whose frontier free cells are unknown again (log-odds 0), ``passes``
    times over (each pass takes the frontier the one before left)."""
    out = grid.copy()
    for _ in range(passes):
        frontier = free_frontier(out)
        if not frontier.any():
            break
        out.log_odds[frontier] = 0.0
    return out
