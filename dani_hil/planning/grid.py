"""The planner's view of an occupancy probability grid: geometry and the obstacle mask.

Arrays are indexed ``[row, col]`` with row = y and col = x; ``origin_xy_m`` is the lower-left
corner of cell ``[0, 0]``, so the centre of cell ``(r, c)`` is
``origin + ((c + 0.5) res, (r + 0.5) res)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dani_hil.errors import ConfigError
from dani_hil.planning.params import PlannerParams, UnknownPolicy

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class GridFrame:
    """Where a grid lies in the world: cell size, lower-left corner and shape (rows, cols)."""

    resolution_m: float
    origin_x_m: float
    origin_y_m: float
    rows: int
    cols: int

    @classmethod
    def of(
        cls, grid: npt.NDArray[np.generic], resolution_m: float, origin_xy_m: tuple[float, float]
    ) -> GridFrame:
        if grid.ndim != 2 or grid.size == 0:
            raise ConfigError(
                f"occupancy grid must be a non-empty 2D array, got shape {grid.shape}"
            )
        if not (math.isfinite(resolution_m) and resolution_m > 0):
            raise ConfigError(f"resolution_m must be positive, got {resolution_m!r}")
        ox, oy = (float(v) for v in origin_xy_m)
        if not (math.isfinite(ox) and math.isfinite(oy)):
            raise ConfigError(f"origin_xy_m must be finite, got {origin_xy_m!r}")
        return cls(float(resolution_m), ox, oy, int(grid.shape[0]), int(grid.shape[1]))

    def cells_of(self, xy_m: FloatArray) -> tuple[IntArray, IntArray]:
        """(rows, cols) of the cells containing points ``xy_m`` (shape (..., 2)); may be outside."""
        col = np.floor((xy_m[..., 0] - self.origin_x_m) / self.resolution_m).astype(np.intp)
        row = np.floor((xy_m[..., 1] - self.origin_y_m) / self.resolution_m).astype(np.intp)
        return row, col

    def inside(self, row: IntArray, col: IntArray) -> BoolArray:
        return (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)

    def centres_of(self, row: IntArray, col: IntArray) -> FloatArray:
        """World coordinates (..., 2) of the centres of cells (row, col)."""
        x = self.origin_x_m + (col + 0.5) * self.resolution_m
        y = self.origin_y_m + (row + 0.5) * self.resolution_m
        return np.stack([x, y], axis=-1).astype(np.float64)


def clip_index(index: IntArray, top: int) -> IntArray:
    """``np.clip(index, 0, top)`` without np.clip's dispatch (several times the cost of the
    work on the few points a plan evaluates)."""
    return np.minimum(np.maximum(index, 0), top)


def obstacle_mask(prob: npt.NDArray[np.floating], params: PlannerParams) -> BoolArray:
    """Cells the planner treats as obstacles: above the occupied threshold, plus unknown cells
    under ``UnknownPolicy.OBSTACLE``. NaN probabilities count as unknown."""
    p = np.asarray(prob, dtype=np.float64)
    occupied = p >= params.occupied_threshold
    if params.unknown_policy is UnknownPolicy.OBSTACLE:
        unknown = ~(np.abs(p - 0.5) > params.unknown_band)  # catches NaN too
        occupied |= unknown
    return occupied


def cover_points(
    prob: npt.NDArray[np.floating],
    frame: GridFrame,
    points_xy_m: FloatArray,
    margin_m: float,
) -> tuple[npt.NDArray[np.float64], GridFrame]:
    """The grid padded with unknown cells (0.5) until it holds every point plus ``margin_m``.

    A growing map may not reach the goal yet; what lies outside it is simply unknown, and the
    unknown-cell policy decides what that means. Returns the input unchanged when nothing is
    missing; the origin moves by whole cells, so the cells keep their world positions.
    """
    pts = np.atleast_2d(np.asarray(points_xy_m, dtype=np.float64))
    res = frame.resolution_m
    lo = pts.min(axis=0) - margin_m
    hi = pts.max(axis=0) + margin_m
    left = max(0, math.ceil((frame.origin_x_m - lo[0]) / res))
    below = max(0, math.ceil((frame.origin_y_m - lo[1]) / res))
    right = max(0, math.ceil((hi[0] - (frame.origin_x_m + frame.cols * res)) / res))
    above = max(0, math.ceil((hi[1] - (frame.origin_y_m + frame.rows * res)) / res))
    grid = np.asarray(prob, dtype=np.float64)
    if not (left or below or right or above):
        return grid, frame
    padded = np.pad(grid, ((below, above), (left, right)), constant_values=0.5)
    moved = GridFrame(
        res,
        frame.origin_x_m - left * res,
        frame.origin_y_m - below * res,
        int(padded.shape[0]),
        int(padded.shape[1]),
    )
    return padded, moved
