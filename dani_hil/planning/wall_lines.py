"""Walls beside the path, from the echoes alone: straight runs of recent echo points, and
where those walls would go on past their last echo.

A smooth wall echoes only near normal incidence, so a wall the robot drives along at a
shallow angle goes silent ahead of it: the sweep saw it beside the robot, the beams ahead
skim it and come back empty. The echo guard (``planning.safety.echoes_block_motion``) knows
only points that echoed; these functions give it the wall's continuation as well, so a robot
whose heading estimate is off and that closes on the wall at a few degrees stops before it
touches, whatever the map says. A continuation ends where a beam that would have echoed from
it (in its cone, near the wall's normal) passed without: a doorway, a wall's end. Pure
functions on arrays: lines are found with a small Hough vote over the points, split where they
have gaps, and refitted by least squares."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: A beam vouches for a wall point being free only this far short of its reach (range noise).
_REACH_MARGIN_M = 0.05
#: Normal directions the vote tries (the refit then finds the exact one).
_VOTE_ANGLES_RAD = np.radians(np.arange(0.0, 180.0, 4.0))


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


def continued(
    segments: FloatArray,
    past_ends_m: float,
    beams: FloatArray,
    half_width_rad: float,
    echo_incidence_rad: float,
    spacing_m: float = 0.08,
) -> FloatArray:
    """Each wall segment (K, 4) lengthened along its own line at both ends by up to
    ``past_ends_m``, as far as no beam says the wall stops: a continuation ends before its
    first point that a beam in ``beams`` (B, 4: sensor x, y, yaw, reach) passed short of its
    reach (an echo's range, or how far a silent beam vouches for), with the point inside its
    cone and seen at less than ``echo_incidence_rad`` from the wall's normal (had the wall
    gone on there, that beam would have echoed from it: a doorway, the wall's end)."""
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    if seg.shape[0] == 0:
        return seg
    a, b = seg[:, 0:2], seg[:, 2:4]
    direction = (b - a) / np.maximum(np.hypot(*(b - a).T), 1e-9)[:, None]
    normal = np.column_stack([-direction[:, 1], direction[:, 0]])
    count = max(1, math.ceil(past_ends_m / spacing_m))
    steps = np.arange(1, count + 1) * (past_ends_m / count)  # at most spacing_m apart
    # (K, 2 ends, S steps, 2): the points past b (along +direction) and before a
    outward = np.stack([direction, -direction], axis=1)
    ends = np.stack([b, a], axis=1)
    points = ends[:, :, None, :] + steps[None, None, :, None] * outward[:, :, None, :]
    refuted = _refuted(points, normal, np.asarray(beams, dtype=np.float64).reshape(-1, 4),
                       half_width_rad, echo_incidence_rad)  # fmt: skip
    # a continuation goes as far as the step before its first refuted point
    first = np.where(refuted.any(axis=2), refuted.argmax(axis=2), steps.size)
    reach = np.where(first > 0, steps[np.maximum(first - 1, 0)], 0.0)
    new_b = b + reach[:, 0:1] * direction
    new_a = a - reach[:, 1:2] * direction
    return np.hstack([new_a, new_b])


def _refuted(
    points: FloatArray,
    normal: FloatArray,
    beams: FloatArray,
    half_width_rad: float,
    echo_incidence_rad: float,
) -> npt.NDArray[np.bool_]:
    """Which points (K, 2, S, 2) on the lines of walls with normals (K, 2) a beam of
    ``beams`` says are free (see ``continued``)."""
    free = np.zeros(points.shape[:3], dtype=bool)
    if beams.shape[0] == 0:
        return free
    sx, sy, yaw, reach = (beams[:, i] for i in range(4))
    ux, uy = np.cos(yaw), np.sin(yaw)
    short2 = np.maximum(reach - _REACH_MARGIN_M, 0.0) ** 2
    cos2_cone = math.cos(half_width_rad) ** 2
    cos2_normal = math.cos(echo_incidence_rad) ** 2
    # only beams whose axis comes within the cone and the incidence of a wall's normal can
    # see one of its points that near the normal: (K, B), then each wall's few beams
    axis_facing = np.abs(normal @ np.vstack([ux, uy]))
    candidates = axis_facing >= math.cos(echo_incidence_rad + half_width_rad)
    for k in np.flatnonzero(candidates.any(axis=1)):
        j = np.flatnonzero(candidates[k])
        dx = points[k, :, :, 0, None] - sx[j]  # (2, S, J), squared forms: no roots
        dy = points[k, :, :, 1, None] - sy[j]
        dist2 = dx * dx + dy * dy
        along = dx * ux[j] + dy * uy[j]
        in_cone = (along > 0.0) & (along * along >= cos2_cone * dist2)
        facing = dx * normal[k, 0] + dy * normal[k, 1]
        near_normal = facing * facing >= cos2_normal * dist2
        free[k] = (in_cone & near_normal & (dist2 < short2[j])).any(axis=2)
    return free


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
