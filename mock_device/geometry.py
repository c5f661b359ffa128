"""2-D geometry on line segments, vectorised with numpy: ray casting, distances, containment.

Segments are an ``(N, 4)`` float array of ``x1, y1, x2, y2`` rows in metres (scene frame).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

_PARALLEL_EPS = 1e-12


def ray_cast(
    origin_xy: tuple[float, float], angles_rad: FloatArray, segments: FloatArray
) -> tuple[FloatArray, NDArray[np.intp]]:
    """Nearest hit of each ray from ``origin_xy`` against ``segments``.

    Returns ``(distance_m, segment_index)`` per ray; ``inf`` and ``-1`` where a ray hits nothing.
    """
    ox, oy = origin_xy
    dx = np.cos(angles_rad)[:, None]
    dy = np.sin(angles_rad)[:, None]
    x1, y1, x2, y2 = (segments[:, i][None, :] for i in range(4))
    ex, ey = x2 - x1, y2 - y1
    denom = dx * ey - dy * ex  # cross(d, e)
    wx, wy = x1 - ox, y1 - oy
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom  # distance along the ray
        u = (wx * dy - wy * dx) / denom  # position along the segment, 0..1
    hit = (np.abs(denom) > _PARALLEL_EPS) & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    t = np.where(hit, t, np.inf)
    if t.shape[1] == 0:
        n = angles_rad.shape[0]
        return np.full(n, np.inf), np.full(n, -1, dtype=np.intp)
    index = np.argmin(t, axis=1)
    distance = t[np.arange(t.shape[0]), index]
    index = np.where(np.isfinite(distance), index, -1)
    return distance, index


def incidence_rad(
    angles_rad: FloatArray, segments: FloatArray, index: NDArray[np.intp]
) -> FloatArray:
    """Angle between each ray and the normal of the segment it hit (0 = perpendicular)."""
    seg = segments[np.maximum(index, 0)]
    ex, ey = seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]
    length = np.hypot(ex, ey)
    # |sin(angle between ray and segment)| = |cos(incidence)|
    cos_inc = np.abs(np.cos(angles_rad) * ey - np.sin(angles_rad) * ex) / np.maximum(length, 1e-12)
    result = np.arccos(np.clip(cos_inc, 0.0, 1.0))
    return np.where(index >= 0, result, np.pi / 2)


def point_segment_distance(points_xy: FloatArray, segments: FloatArray) -> FloatArray:
    """Distance from each point (``(M, 2)``) to each segment: an ``(M, N)`` array."""
    px = points_xy[:, 0][:, None]
    py = points_xy[:, 1][:, None]
    x1, y1, x2, y2 = (segments[:, i][None, :] for i in range(4))
    ex, ey = x2 - x1, y2 - y1
    length2 = ex * ex + ey * ey
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(length2 > 0, ((px - x1) * ex + (py - y1) * ey) / length2, 0.0)
    s = np.clip(s, 0.0, 1.0)
    return np.asarray(np.hypot(px - (x1 + s * ex), py - (y1 + s * ey)))


def min_distance(x: float, y: float, segments: FloatArray) -> float:
    """Distance from one point to the nearest segment (``inf`` with no segments)."""
    if segments.shape[0] == 0:
        return float("inf")
    return float(point_segment_distance(np.array([[x, y]]), segments).min())


def points_in_polygon(points_xy: FloatArray, polygon_xy: FloatArray) -> NDArray[np.bool_]:
    """Even-odd rule containment of ``(M, 2)`` points in one polygon (``(K, 2)`` vertices)."""
    px = points_xy[:, 0][:, None]
    py = points_xy[:, 1][:, None]
    xa, ya = polygon_xy[:, 0][None, :], polygon_xy[:, 1][None, :]
    xb, yb = np.roll(polygon_xy[:, 0], -1)[None, :], np.roll(polygon_xy[:, 1], -1)[None, :]
    crosses = (ya > py) != (yb > py)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_cross = xa + (py - ya) * (xb - xa) / (yb - ya)
    inside = crosses & (px < x_cross)
    return np.asarray(np.count_nonzero(inside, axis=1) % 2 == 1)


def polygon_edges(polygon_xy: FloatArray) -> FloatArray:
    """The closed polygon's edges as segment rows."""
    nxt = np.roll(polygon_xy, -1, axis=0)
    return np.hstack([polygon_xy, nxt]).astype(np.float64)


def box_corners(x: float, y: float, w: float, h: float, yaw_rad: float) -> FloatArray:
    """Corners (counter-clockwise) of a ``w`` x ``h`` box centred at (x, y), rotated by yaw."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    local = np.array([[-w / 2, -h / 2], [w / 2, -h / 2], [w / 2, h / 2], [-w / 2, h / 2]])
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(local @ rot.T + np.array([x, y]))


def reflect(direction_rad: float, segment: FloatArray) -> float:
    """Direction of a ray after a mirror reflection off ``segment``."""
    wall = float(np.arctan2(segment[3] - segment[1], segment[2] - segment[0]))
    return float(2.0 * wall - direction_rad)
