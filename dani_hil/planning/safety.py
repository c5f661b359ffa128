"""Safety checks: never a step into an obstacle inflated by the robot's radius plus a margin.

Used by the choice rule on every candidate and available to the mission for any motion it is
about to command. A step is sampled every half cell along its segment; it is safe when the centre
distance to the nearest obstacle cell stays above ``keep_out_m`` all along. A robot that already
stands inside the keep-out zone (map update, drift) may only take steps that never bring it
closer than it is, so it can back out instead of freezing (even from an apparent contact, such
as a spurious occupied cell under the robot). ``echoes_block_motion`` is the check that trusts
neither map nor pose: recent sonar echoes in the robot's own frame against the commanded motion,
with the same rule for a robot already too close.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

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


def echoes_in_robot_frame(
    echoes_xy_m: FloatArray, pose_x_m: float, pose_y_m: float, pose_yaw_rad: float
) -> FloatArray:
    """Echo points (N, 2) placed with the pose estimate at each reading's time, in the frame
    of the robot at the estimate now (x ahead, y left): only the odometry between the two
    counts, not where the estimate puts the robot in the world."""
    pts = np.asarray(echoes_xy_m, dtype=np.float64).reshape(-1, 2)
    c, s = math.cos(pose_yaw_rad), math.sin(pose_yaw_rad)
    dx, dy = pts[:, 0] - pose_x_m, pts[:, 1] - pose_y_m
    return np.column_stack([c * dx + s * dy, -s * dx + c * dy])


def echo_arc_points(
    sensor_xy_m: FloatArray,
    sensor_yaw_rad: FloatArray,
    range_m: FloatArray,
    half_width_rad: float,
    per_side: int = 2,
) -> FloatArray:
    """Where each echo's reflector can be: ``2 * per_side + 1`` points (M, 2) per echo on the
    arc of its range across the cone (a cone's first echo comes from its nearest reflector,
    anywhere in the cone, not from its axis). Points of the arc that lie behind the true
    surface are no closer to a path on the robot's side of it than the surface itself, so
    the arc is a sound stand-in for the unknown reflector."""
    xy = np.asarray(sensor_xy_m, dtype=np.float64).reshape(-1, 2)
    yaw = np.asarray(sensor_yaw_rad, dtype=np.float64).reshape(-1, 1)
    rng = np.asarray(range_m, dtype=np.float64).reshape(-1, 1)
    spread = np.linspace(-half_width_rad, half_width_rad, 2 * per_side + 1)[None, :]
    angle = yaw + spread
    x = xy[:, 0:1] + rng * np.cos(angle)
    y = xy[:, 1:2] + rng * np.sin(angle)
    return np.column_stack([x.ravel(), y.ravel()])


def echoes_block_motion(
    echoes_xy_m: FloatArray,
    v_m_s: float,
    omega_rad_s: float,
    ahead_m: float,
    keep_out_m: float,
    sensor_xy_m: tuple[float, float] = (0.0, 0.0),
    stop_distance_m: float = 0.0,
    front_half_angle_rad: float = 0.0,
    *,
    walls: FloatArray | None = None,
) -> bool:
    """The last line of defence, in the robot's own frame (x ahead, y left, metres): True
    when recent sonar echoes say the commanded motion must not go forward, whatever the map
    and the absolute pose say.

    ``echoes_xy_m`` (N, 2): where recent echoes came from, relative to the robot now (each
    reading's sensor pose moved by the odometry since: over a few seconds that is good even
    with a wrong geometry, while the map and the absolute pose may be off by much more).
    Blocked when moving forward (``v_m_s > 0``) and either

    - an echo lies closer than ``stop_distance_m`` to the sensor (at ``sensor_xy_m``) within
      ``front_half_angle_rad`` of straight ahead (the front stop), or
    - the robot's centre, driven ``ahead_m`` along the arc of ``(v, omega)``, comes closer
      than ``keep_out_m`` (its radius plus a margin) to an echo, and closer than it stands
      now: a robot already that close may still move away or along, so it can back out.

    ``walls`` (K, 4: x0, y0, x1, y1, same frame): segments that count as echoes all along
    (``planning.wall_lines``), measured exactly rather than at sampled points, so a robot
    driving parallel to one is not blocked by the spacing of samples.

    A disc turning in place sweeps no new space: ``v_m_s <= 0`` is never blocked here."""
    pts = np.asarray(echoes_xy_m, dtype=np.float64).reshape(-1, 2)
    seg = np.zeros((0, 4)) if walls is None else np.asarray(walls, dtype=np.float64).reshape(-1, 4)
    if v_m_s <= 0.0 or pts.shape[0] + seg.shape[0] == 0:
        return False
    sx, sy = sensor_xy_m
    dx, dy = pts[:, 0] - sx, pts[:, 1] - sy
    front = np.abs(np.arctan2(dy, dx)) <= front_half_angle_rad
    if bool((front & (np.hypot(dx, dy) < stop_distance_m)).any()):
        return True
    # the centre's path: an arc of curvature omega / v, sampled every 2 cm
    steps = max(2, math.ceil(ahead_m / 0.02) + 1)
    s = np.linspace(0.0, ahead_m, steps)
    heading = (omega_rad_s / v_m_s) * s
    curved = np.abs(heading) > 1e-9
    safe_k = np.where(curved, heading, 1.0)
    x = np.where(curved, np.sin(heading) * s / safe_k, s)
    y = np.where(curved, (1.0 - np.cos(heading)) * s / safe_k, 0.0)
    dist = np.hypot(pts[:, 0][:, None] - x[None, :], pts[:, 1][:, None] - y[None, :])
    dist = np.vstack([dist, segment_distances(seg, np.column_stack([x, y]))])
    here = float(dist[:, 0].min())
    along = float(dist.min())
    return along < keep_out_m and along < here - 1e-9


def segment_distances(segments: FloatArray, points: FloatArray) -> FloatArray:
    """Distance (K, S) from each of the points (S, 2) to each segment (K, 4: x0, y0, x1, y1)."""
    a = segments[:, None, 0:2]
    ab = segments[:, None, 2:4] - a
    ap = points[None, :, :] - a
    length2 = np.maximum((ab * ab).sum(axis=2), 1e-18)
    t = np.clip((ap * ab).sum(axis=2) / length2, 0.0, 1.0)
    off = ap - t[..., None] * ab
    return np.hypot(off[..., 0], off[..., 1])  # type: ignore[no-any-return]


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
    start = np.asarray(xy_m, dtype=np.float64)
    end = start + distance_m * np.array([math.cos(heading_rad), math.sin(heading_rad)])
    reach_m = abs(distance_m) + params.keep_out_m
    # the obstacle mask only where NearestObstacles.around looks (not the whole map per step)
    mask = np.zeros(prob_grid.shape, dtype=bool)
    window = NearestObstacles.window(frame, start, reach_m)
    mask[window] = obstacle_mask(prob_grid[window], params)
    obstacles = NearestObstacles.around(mask, frame, start, reach_m)
    return bool(safe_steps(obstacles, start, end[None, :], params)[0])
