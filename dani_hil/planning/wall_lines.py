"""Walls beside the path, from the echoes alone: straight runs of recent echo points, and
where those walls would go on past their last echo.

A smooth wall echoes only near normal incidence, so a wall the robot drives along at a
shallow angle goes silent ahead of it: the sweep saw it beside the robot, the beams ahead
skim it and come back empty. The echo guard (``planning.safety.echoes_block_motion``) knows
only points that echoed; these functions give it the wall's continuation as well, so a robot
whose heading estimate is off and that closes on the wall at a few degrees stops before it
touches, whatever the map says. Pure functions on arrays: lines are found with a small Hough
vote over the points, split where they have gaps, and refitted by least squares."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Normal directions the vote tries (the refit then finds the exact one).
_VOTE_ANGLES_RAD = np.radians(np.arange(0.0, 180.0, 3.0))


def wall_segments(
    points_xy_m: FloatArray,
    tolerance_m: float = 0.05,
    min_points: int = 5,
    min_span_m: float = 0.15,
    max_gap_m: float = 0.6,
    max_walls: int = 6,
) -> FloatArray:
    """Straight walls in echo points (N, 2): segments (K, 4) of x0, y0, x1, y1, each through
    at least ``min_points`` points that lie within ``tolerance_m`` of its line, span at least
    ``min_span_m`` along it and have no gap wider than ``max_gap_m``; the strongest first,
    at most ``max_walls``. Each point belongs to one wall at most."""
    pool = np.asarray(points_xy_m, dtype=np.float64).reshape(-1, 2)
    found: list[tuple[float, float, float, float]] = []
    while pool.shape[0] >= min_points and len(found) < max_walls:
        inliers = _strongest_line(pool, tolerance_m)
        if int(inliers.sum()) < min_points:
            break
        line = pool[inliers]
        centre, direction = _fit(line)
        normal = np.array([-direction[1], direction[0]])
        near = np.abs((pool - centre) @ normal) <= tolerance_m
        along = (pool[near] - centre) @ direction
        for run in _runs(np.sort(along), max_gap_m):
            if run.size >= min_points and run[-1] - run[0] >= min_span_m:
                a, b = centre + run[0] * direction, centre + run[-1] * direction
                found.append((float(a[0]), float(a[1]), float(b[0]), float(b[1])))
        pool = pool[~(near | inliers)]
    return np.array(found, dtype=np.float64).reshape(-1, 4)


def extended(segments: FloatArray, past_ends_m: float) -> FloatArray:
    """Each segment (K, 4) lengthened by ``past_ends_m`` at both ends, on its own line: the
    wall, and where it goes on if it does."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    a, b = seg[:, 0:2], seg[:, 2:4]
    direction = (b - a) / np.maximum(np.hypot(*(b - a).T), 1e-9)[:, None]
    return np.hstack([a - past_ends_m * direction, b + past_ends_m * direction])


def met_at_grazing(segments: FloatArray, heading_rad: float, grazing_rad: float) -> FloatArray:
    """The segments a motion along ``heading_rad`` meets at less than ``grazing_rad``: the
    walls whose continuation a sonar ahead would not see (a steeper wall echoes)."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    along = np.arctan2(seg[:, 3] - seg[:, 1], seg[:, 2] - seg[:, 0])
    return seg[np.abs(np.sin(along - heading_rad)) < math.sin(grazing_rad)]


def _strongest_line(points: FloatArray, tolerance_m: float) -> npt.NDArray[np.bool_]:
    """The points within ``tolerance_m`` of the line most of them lie on (a Hough vote:
    for each normal direction, the band of width 2 * tolerance holding the most points)."""
    centred = points - points.mean(axis=0)
    rho = centred @ np.vstack([np.cos(_VOTE_ANGLES_RAD), np.sin(_VOTE_ANGLES_RAD)])  # (N, A)
    n, angles = rho.shape
    ordered = np.sort(rho, axis=0)
    # one sorted array of every angle's rho (each angle's block shifted clear of the others),
    # so a single searchsorted counts the points in every band
    shift = (np.abs(ordered).max() * 2.0 + 4.0 * tolerance_m + 1.0) * np.arange(angles)
    flat = (ordered + shift).T.ravel()
    counts = np.searchsorted(flat, flat + 2.0 * tolerance_m, side="right") - np.arange(flat.size)
    best = int(np.argmax(counts))
    angle, start = divmod(best, n)
    low = ordered[start, angle]
    band = rho[:, angle]
    return (band >= low - 1e-12) & (band <= low + 2.0 * tolerance_m + 1e-12)  # type: ignore[no-any-return]


def _fit(points: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Least-squares line through points: its centroid and unit direction."""
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    return centre, vt[0]


def _runs(sorted_along: FloatArray, max_gap_m: float) -> list[FloatArray]:
    """Sorted positions split where consecutive ones are more than ``max_gap_m`` apart."""
    breaks = np.flatnonzero(np.diff(sorted_along) > max_gap_m) + 1
    return list(np.split(sorted_along, breaks))
