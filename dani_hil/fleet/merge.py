"""Merging robots' maps into one map of the building (pure numpy, no I/O).

Each robot maps in the building frame: its host runs with ``--start-pose`` in building
coordinates, so its grid's cells already have building coordinates, on a lattice of their own
(a grid is centred on its robot's start). The merged grid lies on the building lattice (cell
edges at whole multiples of the resolution from (0, 0)) covering every robot's map; each
merged cell takes, from every robot, the log-odds of the robot's cell under its centre, and
adds them (independent evidence adds in log-odds), clamped to the sensor model's bounds; the
result is cropped to the observed cells (plus two cells).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import numpy.typing as npt

from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.sensor_model import SensorModelParams

F32 = npt.NDArray[np.float32]


def building_extent(
    grids: Mapping[str, OccupancyGrid], resolution_m: float
) -> tuple[float, float, int, int]:
    """Origin (x, y) on the building lattice and (rows, cols) covering every grid."""
    extents = [g.extent_m for g in grids.values()]
    lo_x = min(e[0] for e in extents)
    lo_y = min(e[1] for e in extents)
    hi_x = max(e[2] for e in extents)
    hi_y = max(e[3] for e in extents)
    c0 = math.floor(lo_x / resolution_m + 1e-9)
    r0 = math.floor(lo_y / resolution_m + 1e-9)
    c1 = math.ceil(hi_x / resolution_m - 1e-9)
    r1 = math.ceil(hi_y / resolution_m - 1e-9)
    return c0 * resolution_m, r0 * resolution_m, r1 - r0, c1 - c0


def sample_onto(grid: OccupancyGrid, origin_xy_m: tuple[float, float], shape: tuple[int, int],
                resolution_m: float) -> F32:  # fmt: skip
    """``grid``'s log-odds at the cell centres of another lattice (0 outside ``grid``)."""
    rows, cols = shape
    xs = origin_xy_m[0] + (np.arange(cols) + 0.5) * resolution_m
    ys = origin_xy_m[1] + (np.arange(rows) + 0.5) * resolution_m
    gc = np.floor((xs - grid.origin_xy_m[0]) / grid.resolution_m).astype(np.int64)
    gr = np.floor((ys - grid.origin_xy_m[1]) / grid.resolution_m).astype(np.int64)
    grows, gcols = grid.shape
    ok_c = (gc >= 0) & (gc < gcols)
    ok_r = (gr >= 0) & (gr < grows)
    out = np.zeros(shape, np.float32)
    sub = grid.log_odds[np.ix_(gr[ok_r], gc[ok_c])]
    out[np.ix_(np.flatnonzero(ok_r), np.flatnonzero(ok_c))] = sub
    return out


def merge_grids(
    grids: Mapping[str, OccupancyGrid],
    clamp_log_odds: tuple[float, float] | None = None,
) -> OccupancyGrid:
    """One grid on the building lattice from every robot's grid (same resolution)."""
    if not grids:
        raise ConfigError("nothing to merge: no robot has sent a map")
    resolutions = {g.resolution_m for g in grids.values()}
    if len(resolutions) != 1:
        raise ConfigError(f"the robots' maps have different resolutions: {sorted(resolutions)}")
    resolution = resolutions.pop()
    lo, hi = clamp_log_odds or SensorModelParams().clamp_log_odds
    ox, oy, rows, cols = building_extent(grids, resolution)
    # float64 sums of a few float32 values are exact in practice: the order does not matter.
    total = np.zeros((rows, cols), np.float64)
    for name in sorted(grids):
        total += sample_onto(grids[name], (ox, oy), (rows, cols), resolution)
    merged = np.clip(total, lo, hi).astype(np.float32)
    return crop_to_known(OccupancyGrid(merged, resolution, (ox, oy)))


def crop_to_known(grid: OccupancyGrid, margin_cells: int = 2) -> OccupancyGrid:
    """The smallest part of ``grid`` holding every observed cell, plus a margin (the robots'
    grids grow in blocks, so most of their union is unknown)."""
    rows = np.flatnonzero((grid.log_odds != 0).any(axis=1))
    cols = np.flatnonzero((grid.log_odds != 0).any(axis=0))
    if rows.size == 0:
        return grid
    r0, r1 = max(0, rows[0] - margin_cells), min(grid.shape[0], rows[-1] + 1 + margin_cells)
    c0, c1 = max(0, cols[0] - margin_cells), min(grid.shape[1], cols[-1] + 1 + margin_cells)
    res = grid.resolution_m
    ox, oy = (round(v / res) for v in grid.origin_xy_m)  # on the building lattice already
    origin = ((ox + int(c0)) * res, (oy + int(r0)) * res)
    return OccupancyGrid(grid.log_odds[r0:r1, c0:c1].copy(), res, origin)
