"""Echoes from other robots: solid to the sonar, but not part of the building.

A fleet's robots see each other (their bodies are solid); an echo from another robot's body,
mapped like any other, would draw a wall where that robot happened to stand. The readings
whose echo can have come from a body are told here, from the sensor poses and the bodies'
positions at the time of the reading; the mission does not fuse them (no wall evidence at the
body and no free evidence beyond it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def echoes_on_bodies(
    x_m: FloatArray,
    y_m: FloatArray,
    yaw_rad: FloatArray,
    range_m: FloatArray,
    echo: BoolArray,
    bodies_xy_m: Sequence[tuple[float, float]],
    body_radius_m: float,
    half_beam_rad: float,
    margin_m: float,
) -> BoolArray:
    """Which readings (sensor at ``x_m, y_m`` looking along ``yaw_rad``, an ``echo`` at
    ``range_m``) can have their echo from a body: a disc of ``body_radius_m`` (grown by
    ``margin_m``: the bodies' positions are estimates, and a little old) that meets the beam's
    full width (``half_beam_rad``: the echo is the nearest surface anywhere in it) and whose
    near and far sides bracket the range (within ``margin_m``). Readings without an echo are
    never masked: a free cone through a robot clears cells that are free without it."""
    out = np.zeros(np.shape(x_m), np.bool_)
    if not bodies_xy_m or not np.any(echo):
        return out
    bodies = np.asarray(bodies_xy_m, np.float64).reshape(-1, 2)
    dx = bodies[None, :, 0] - np.asarray(x_m)[:, None]  # (readings, bodies)
    dy = bodies[None, :, 1] - np.asarray(y_m)[:, None]
    dist = np.hypot(dx, dy)
    reach = body_radius_m + margin_m
    bearing = np.arctan2(dy, dx) - np.asarray(yaw_rad)[:, None]
    off_axis = np.abs(np.arctan2(np.sin(bearing), np.cos(bearing)))
    # the disc's angular half-size seen from the sensor (all directions when inside it)
    half_size = np.arcsin(np.clip(reach / np.maximum(dist, 1e-9), 0.0, 1.0))
    in_beam = off_axis <= half_beam_rad + half_size
    r = np.asarray(range_m)[:, None]
    on_body = in_beam & (r >= dist - reach) & (r <= dist + reach)
    out[:] = np.asarray(echo, np.bool_) & on_body.any(axis=1)
    return out
