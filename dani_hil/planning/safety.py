"""Safety checks: never a step into an obstacle inflated by the robot's radius plus a margin.

Used by the choice rule on every candidate and available to the mission for any motion it is
about to command. A step is sampled every half cell along its segment; it is safe when the centre
distance to the nearest obstacle cell stays above ``keep_out_m`` all along. A robot that already
stands inside the keep-out zone (map update, drift) may only take steps that never bring it
closer than it is, so it can back out instead of freezing (even from an apparent contact, such
as a spurious occupied cell under the robot).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from dani_hil.angles import wrap_angle_closed_low
from dani_hil.planning.fields import NearestObstacles
from dani_hil.planning.grid import BoolArray, FloatArray, GridFrame, obstacle_mask
from dani_hil.planning.params import PlannerParams


def segment_clearance_m(
    obstacles: NearestObstacles, from_xy_m: FloatArray, to_xy_m: FloatArray
) -> FloatArray:
    """Smallest centre-to-obstacle distance along each segment from one point to points (N, 2)."""
    start = np.asarray(from_xy_m, dtype=np.float64)
    ends = np.atleast_2d(np.asarray(to_xy_m, dtype=np.float64))
    longest = float(np.max(np.hypot(*(ends - start).T))) if ends.size else 0.0
    samples = max(2, math.ceil(longest / (0.5 * obstacles.frame.resolution_m)) + 1)
    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    points = start + t * (ends[:, None, :] - start)
    dist, _ = obstacles.query(points)
    return dist.min(axis=1)  # type: ignore[no-any-return]


def safe_steps(
    obstacles: NearestObstacles,
    from_xy_m: FloatArray,
    to_xy_m: FloatArray,
    params: PlannerParams,
) -> BoolArray:
    """Which of the steps from one point to points (N, 2) are safe (see the module doc)."""
    along = segment_clearance_m(obstacles, from_xy_m, to_xy_m)
    here, _ = obstacles.query(np.asarray(from_xy_m, dtype=np.float64))
    keep_out = params.keep_out_m
    recovering = float(here) <= keep_out
    ok = along > keep_out
    if recovering:
        ok = ok | (along >= float(here))
    return ok


def sonar_blocks_motion(
    range_m: float,
    beam_rad: float,
    motion_rad: float,
    stop_distance_m: float,
    half_cone_rad: float = math.radians(30.0),
) -> bool:
    """True when a valid sonar echo says stop: closer than ``stop_distance_m`` and within
    ``half_cone_rad`` of the direction of motion (both angles in the robot's body frame, 0 =
    straight ahead). Pass only readings with an echo; no-echo readings never block."""
    if not math.isfinite(range_m) or range_m < 0:
        return False
    off_axis = wrap_angle_closed_low(beam_rad - motion_rad)
    return range_m < stop_distance_m and abs(off_axis) <= half_cone_rad


def motion_is_safe(
    prob_grid: npt.NDArray[np.floating],
    resolution_m: float,
    origin_xy_m: tuple[float, float],
    xy_m: tuple[float, float],
    heading_rad: float,
    distance_m: float,
    params: PlannerParams,
) -> bool:
    """True when driving ``distance_m`` from ``xy_m`` along ``heading_rad`` is safe on this map.

    The mission calls it on the motion it is about to command (a look-ahead of about one control
    period's travel plus the stopping distance)."""
    frame = GridFrame.of(prob_grid, resolution_m, origin_xy_m)
    mask = obstacle_mask(prob_grid, params)
    start = np.asarray(xy_m, dtype=np.float64)
    end = start + distance_m * np.array([math.cos(heading_rad), math.sin(heading_rad)])
    obstacles = NearestObstacles.around(mask, frame, start, abs(distance_m) + params.keep_out_m)
    return bool(safe_steps(obstacles, start, end[None, :], params)[0])
