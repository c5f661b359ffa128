"""Merging maps (the paper's future work, §7): log-odds maps in one frame add cell by cell."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.sensor_model import SensorModelParams


def merge_grids(
    grids: Sequence[OccupancyGrid], params: SensorModelParams | None = None
) -> OccupancyGrid:
    """Sum the log-odds of grids with the same cell size on the same lattice (origins may
    differ by whole cells; the result covers all of them), then clamp as the update does
    (``params`` defaults). Independent evidence adds, so this is the fused map."""
    if not grids:
        raise ConfigError("merge_grids needs at least one grid")
    res = grids[0].resolution_m
    ref_x, ref_y = grids[0].origin_xy_m
    offsets = []
    for g in grids:
        if not math.isclose(g.resolution_m, res, rel_tol=1e-9):
            raise ConfigError(f"cannot merge {g.resolution_m} m cells with {res} m cells")
        col = (g.origin_xy_m[0] - ref_x) / res
        row = (g.origin_xy_m[1] - ref_y) / res
        if abs(col - round(col)) > 1e-6 or abs(row - round(row)) > 1e-6:
            raise ConfigError("cannot merge grids whose cells are not on one lattice")
        offsets.append((round(row), round(col)))
    r0 = min(r for r, _ in offsets)
    c0 = min(c for _, c in offsets)
    r1 = max(r + g.shape[0] for (r, _), g in zip(offsets, grids, strict=True))
    c1 = max(c + g.shape[1] for (_, c), g in zip(offsets, grids, strict=True))
    total = np.zeros((r1 - r0, c1 - c0), np.float64)
    for (r, c), g in zip(offsets, grids, strict=True):
        total[r - r0 : r - r0 + g.shape[0], c - c0 : c - c0 + g.shape[1]] += g.log_odds
    lo, hi = (params or SensorModelParams()).clamp_log_odds
    np.clip(total, lo, hi, out=total)
    return OccupancyGrid(total.astype(np.float32), res, (ref_x + c0 * res, ref_y + r0 * res))
