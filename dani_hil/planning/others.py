"""Other robots as obstacles for one plan: their bodies stamped into the planner's view only.

A fleet's robots share their poses (``dani_hil.fleet``); the planner keeps its clearance from
them as from mapped obstacles, but they are never written into the map itself. Only robots
within ``reach_m`` of this one are stamped, so a distant robot's motion does not change the
free space the navigation function is cached by.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def stamp_bodies(
    probability: FloatArray,
    resolution_m: float,
    origin_xy_m: tuple[float, float],
    bodies_xy_m: Sequence[tuple[float, float]],
    body_radius_m: float,
    near_xy_m: tuple[float, float],
    reach_m: float = 2.0,
) -> FloatArray:
    """``probability`` with every cell whose centre lies within ``body_radius_m`` of a body
    (within ``reach_m`` of ``near_xy_m``) set to 1; the same array when none is stamped."""
    near = [
        (x, y)
        for x, y in bodies_xy_m
        if np.hypot(x - near_xy_m[0], y - near_xy_m[1]) <= reach_m + body_radius_m
    ]
    if not near:
        return probability
    out = probability.copy()
    rows, cols = out.shape
    span = int(np.ceil(body_radius_m / resolution_m)) + 1
    for x, y in near:
        col = int(np.floor((x - origin_xy_m[0]) / resolution_m))
        row = int(np.floor((y - origin_xy_m[1]) / resolution_m))
        r0, r1 = max(0, row - span), min(rows, row + span + 1)
        c0, c1 = max(0, col - span), min(cols, col + span + 1)
        if r0 >= r1 or c0 >= c1:
            continue  # off the map: the planner pads unknown space beyond it
        cy = origin_xy_m[1] + (np.arange(r0, r1) + 0.5) * resolution_m
        cx = origin_xy_m[0] + (np.arange(c0, c1) + 0.5) * resolution_m
        inside = (cx[None, :] - x) ** 2 + (cy[:, None] - y) ** 2 <= body_radius_m**2
        out[r0:r1, c0:c1][inside] = 1.0
    return out
