"""Which sonar readings claim free space through a wall that a map knows.

A reading's free cone says "nothing here up to the echo". When a map (built from the whole run)
holds a confident wall inside that cone, well before the cone's free part ends, the reading
cannot have been a direct echo along the whole cone: a mirror bounce that came back longer than
the wall (paper Fig. 3a), a convex corner further on that echoed while the face in front met
the beam at a specular angle, or a cone whose edge grazed a wall that never echoes. Such a
reading is what erases walls and leaves free cells behind them, so the mission's reported map is
rebuilt without it (``dani_hil.mission_mapping.ReportedMap``).

The test is geometric: rays at a few bearings across the beam, sampled every quarter cell, each
looked up in the reference grid.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.mapping.grid import OccupancyGrid

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


def first_wall_m(
    reference: OccupancyGrid,
    x_m: ArrayLike,
    y_m: ArrayLike,
    yaw_rad: ArrayLike,
    max_range_m: float,
    min_log_odds: float,
) -> FloatArray:
    """Per ray from ``(x, y)`` along ``yaw``: the distance to the first cell of ``reference``
    with log-odds >= ``min_log_odds``, sampled every quarter cell up to ``max_range_m`` (inf
    when there is none). Cells outside the reference are unknown; the sensor's own half cell is
    not looked at (a robot beside a wall stands in its bump)."""
    x = np.asarray(x_m, np.float64).reshape(-1)
    y = np.asarray(y_m, np.float64).reshape(-1)
    yaw = np.broadcast_to(np.asarray(yaw_rad, np.float64), x.shape)
    res = reference.resolution_m
    steps = np.arange(0.5 * res, max_range_m, 0.25 * res)
    out = np.full(x.shape, np.inf)
    if steps.size == 0 or x.size == 0:
        return out
    px = x[:, None] + steps[None, :] * np.cos(yaw)[:, None]
    py = y[:, None] + steps[None, :] * np.sin(yaw)[:, None]
    rows, cols = reference.world_to_grid(px, py)
    inside = reference.contains(rows, cols)
    wall = np.zeros(px.shape, np.bool_)
    wall[inside] = reference.log_odds[rows[inside], cols[inside]] >= min_log_odds
    hit = wall.any(axis=1)
    out[hit] = steps[np.argmax(wall[hit], axis=1)]
    return out


def looks_through_walls(
    reference: OccupancyGrid,
    x_m: ArrayLike,
    y_m: ArrayLike,
    yaw_rad: ArrayLike,
    free_to_m: ArrayLike,
    ray_offsets_rad: ArrayLike,
    min_log_odds: float,
) -> BoolArray:
    """Per reading (sensor at ``x, y`` looking along ``yaw``): does a ray at ``yaw + offset``
    for any offset meet a wall of ``reference`` (``first_wall_m``) closer than ``free_to_m``
    (the end of the reading's free part)?"""
    x = np.asarray(x_m, np.float64).reshape(-1)
    yaw = np.asarray(yaw_rad, np.float64).reshape(-1)
    reach = np.broadcast_to(np.asarray(free_to_m, np.float64), x.shape)
    longest = float(np.max(reach, initial=0.0))
    out = np.zeros(x.shape, np.bool_)
    for offset in np.asarray(ray_offsets_rad, np.float64).reshape(-1):
        out |= first_wall_m(reference, x, y_m, yaw + offset, longest, min_log_odds) < reach
    return out
