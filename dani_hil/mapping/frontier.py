"""The reported map's free-space frontier: a free cell stays free only when its eight neighbours
are all known (free or occupied).

Why: a smooth face that the sonar only ever met at a shallow incidence never echoes (specular),
so the free cones that passed along it leave free cells against it while the face itself stays
unknown. Those free cells lie on the frontier of the free region. Dropping that one ring keeps a
saved map from claiming free space right against a wall it never saw, at the price of one cell
of known area along every frontier (measured with scripts/bench_mission.py: README, "Running a
mission"). The live grid, which the planner reads, keeps every cell.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dani_hil.mapping.evaluate import dilate
from dani_hil.mapping.files import FREE, FREE_THRESH, OCCUPIED_THRESH, UNKNOWN, classify
from dani_hil.mapping.grid import OccupancyGrid


def free_frontier(
    grid: OccupancyGrid,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> NDArray[np.bool_]:
    """Mask of the free cells with an unknown cell (or the grid's edge) among their neighbours."""
    classes = classify(grid, occupied_thresh, free_thresh)
    unknown = np.pad(classes == UNKNOWN, 1, constant_values=True)
    frontier: NDArray[np.bool_] = (classes == FREE) & dilate(unknown)[1:-1, 1:-1]
    return frontier


def trim_free_frontier(
    grid: OccupancyGrid,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> OccupancyGrid:
    """A copy of ``grid`` whose frontier free cells are unknown again (log-odds 0)."""
    out = grid.copy()
    out.log_odds[free_frontier(grid, occupied_thresh, free_thresh)] = 0.0
    return out
