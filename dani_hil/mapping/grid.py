"""The occupancy grid: a log-odds float32 array on a regular world-aligned lattice.

Conventions (shared with the planner and the map files):

- ``log_odds[row, col]``: row index grows with world y, column index with world x, so row 0 is
  the *bottom* of the map (image files flip it; see ``files.py``).
- ``origin_xy_m`` is the world position of the lower-left corner of cell ``[0, 0]``; cell
  ``[row, col]`` covers ``[ox + col*res, ox + (col+1)*res) x [oy + row*res, oy + (row+1)*res)``.
- Log-odds 0 is the prior (p = 0.5, unknown); probability is the logistic function
  ``p = 1 - 1/(1 + e^l)`` (Eq. 12 with its sign fixed).

The grid grows by padding whole blocks of cells on the side that is needed; the origin moves by
a whole number of cells, so every existing cell keeps its world coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.errors import ConfigError
from dani_hil.limits import check_cells

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: Cells added at a time when the grid grows (per side that needs it), so a robot that drives
#: along an edge does not reallocate the array at every reading.
GROW_BLOCK_CELLS = 32


def logistic(log_odds: ArrayLike) -> FloatArray:
    """Probability from log-odds: ``p = 1 - 1/(1 + e^l)`` (numerically stable form)."""
    arr = np.asarray(log_odds, dtype=np.float64)
    out: FloatArray = 0.5 * (1.0 + np.tanh(0.5 * arr))
    return out


def logit(p: ArrayLike) -> FloatArray:
    """Log-odds of a probability: ``l = log(p / (1 - p))`` (Eq. 11)."""
    arr = np.asarray(p, dtype=np.float64)
    out: FloatArray = np.log(arr / (1.0 - arr))
    return out


@dataclass
class OccupancyGrid:
    """Log-odds occupancy grid; see the module docstring for the conventions."""

    log_odds: NDArray[np.float32]
    resolution_m: float = 0.1
    origin_xy_m: tuple[float, float] = (0.0, 0.0)
    #: Bumped on every change, so views (TUI, planner caches) can tell when to refresh.
    revision: int = field(default=0, compare=False)

    def __post_init__(self) -> None:
        if not (self.resolution_m > 0.0 and math.isfinite(self.resolution_m)):
            raise ConfigError(f"resolution_m must be > 0, got {self.resolution_m!r}")
        arr = np.asarray(self.log_odds)
        if arr.ndim != 2:
            raise ConfigError(f"log_odds must be a 2-D array, got shape {arr.shape}")
        self.log_odds = np.ascontiguousarray(arr, dtype=np.float32)
        self.resolution_m = float(self.resolution_m)
        self.origin_xy_m = (float(self.origin_xy_m[0]), float(self.origin_xy_m[1]))

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def empty(
        cls,
        width_m: float,
        height_m: float,
        resolution_m: float = 0.1,
        origin_xy_m: tuple[float, float] = (0.0, 0.0),
    ) -> OccupancyGrid:
        """An all-unknown grid of at least ``width_m x height_m`` from ``origin_xy_m``."""
        if resolution_m <= 0.0:
            raise ConfigError(f"resolution_m must be > 0, got {resolution_m!r}")
        cols = max(1, math.ceil(width_m / resolution_m - 1e-9))
        rows = max(1, math.ceil(height_m / resolution_m - 1e-9))
        check_cells(rows, cols, f"a grid of {width_m:g} x {height_m:g} m at {resolution_m:g} m")
        return cls(np.zeros((rows, cols), np.float32), resolution_m, origin_xy_m)

    @classmethod
    def centered(
        cls, center_xy_m: tuple[float, float], half_size_m: float, resolution_m: float = 0.1
    ) -> OccupancyGrid:
        """An all-unknown square grid around ``center_xy_m``, its origin on the cell lattice
        through the world origin (so grids made this way align cell for cell)."""
        n = max(1, math.ceil(half_size_m / resolution_m))
        side = f"{2 * half_size_m:g} m"
        check_cells(2 * n + 1, 2 * n + 1, f"a grid of {side} x {side} at {resolution_m:g} m")
        cx = math.floor(center_xy_m[0] / resolution_m)
        cy = math.floor(center_xy_m[1] / resolution_m)
        origin = ((cx - n) * resolution_m, (cy - n) * resolution_m)
        return cls(np.zeros((2 * n + 1, 2 * n + 1), np.float32), resolution_m, origin)

    def copy(self) -> OccupancyGrid:
        return OccupancyGrid(self.log_odds.copy(), self.resolution_m, self.origin_xy_m)

    # -- geometry -----------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        rows, cols = self.log_odds.shape
        return int(rows), int(cols)

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """``(x_min, y_min, x_max, y_max)`` of the area the grid covers."""
        rows, cols = self.shape
        ox, oy = self.origin_xy_m
        return (ox, oy, ox + cols * self.resolution_m, oy + rows * self.resolution_m)

    def world_to_grid(self, x_m: ArrayLike, y_m: ArrayLike) -> tuple[IntArray, IntArray]:
        """``(row, col)`` of the cells containing the world points (may lie outside the grid;
        see ``contains``)."""
        ox, oy = self.origin_xy_m
        col = np.floor((np.asarray(x_m, np.float64) - ox) / self.resolution_m).astype(np.int64)
        row = np.floor((np.asarray(y_m, np.float64) - oy) / self.resolution_m).astype(np.int64)
        return row, col

    def grid_to_world(self, row: ArrayLike, col: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """World ``(x, y)`` of the centres of cells ``[row, col]``."""
        ox, oy = self.origin_xy_m
        x = ox + (np.asarray(col, np.float64) + 0.5) * self.resolution_m
        y = oy + (np.asarray(row, np.float64) + 0.5) * self.resolution_m
        return x, y

    def contains(self, row: ArrayLike, col: ArrayLike) -> NDArray[np.bool_]:
        rows, cols = self.shape
        r = np.asarray(row)
        c = np.asarray(col)
        out: NDArray[np.bool_] = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
        return out

    # -- values -------------------------------------------------------------------------------
    def probability(self) -> FloatArray:
        """Occupancy probability of every cell (logistic of the log-odds)."""
        return logistic(self.log_odds)

    # -- growth -------------------------------------------------------------------------------
    def ensure_covers(
        self, x_min_m: float, y_min_m: float, x_max_m: float, y_max_m: float
    ) -> tuple[int, int]:
        """Pad the grid (with unknown cells, in blocks of ``GROW_BLOCK_CELLS``) so it covers the
        box. Returns ``(rows_added_below, cols_added_left)``: existing cells keep their world
        coordinates, their indices shift by these amounts."""
        if not all(math.isfinite(v) for v in (x_min_m, y_min_m, x_max_m, y_max_m)):
            raise ConfigError("ensure_covers needs finite coordinates")
        rows, cols = self.shape
        res = self.resolution_m
        ox, oy = self.origin_xy_m

        def need(lo_world: float, hi_world: float, origin: float, n: int) -> tuple[int, int]:
            lo_cell = math.floor((lo_world - origin) / res)
            hi_cell = math.floor((hi_world - origin) / res)
            before = -lo_cell if lo_cell < 0 else 0
            after = hi_cell - (n - 1) if hi_cell > n - 1 else 0
            blk = GROW_BLOCK_CELLS
            return (-(-before // blk) * blk, -(-after // blk) * blk)

        left, right = need(x_min_m, x_max_m, ox, cols)
        below, above = need(y_min_m, y_max_m, oy, rows)
        if left or right or below or above:
            check_cells(
                rows + below + above,
                cols + left + right,
                f"the grid grown to ({x_min_m:g}, {y_min_m:g})..({x_max_m:g}, {y_max_m:g}) m",
            )
            self.log_odds = np.pad(self.log_odds, ((below, above), (left, right)))
            self.origin_xy_m = (ox - left * res, oy - below * res)
            self.revision += 1
        return below, left
