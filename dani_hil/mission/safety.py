"""The mission's safety checks on a commanded motion, as pure functions: the map's look-ahead,
unknown space ahead, the sonar front stop and the echo guard (both in the robot's own frame:
they trust neither map nor pose), and the wheel speeds clipped to the limit.

Each returns what the wheels may do; the loop (``dani_hil.mission.loop``) sends it."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from dani_hil.mission.settings import MissionSettings
from dani_hil.planning import (
    PlannerParams,
    continued,
    echo_arc_points,
    echoes_block_motion,
    echoes_in_robot_frame,
    motion_is_safe,
    wall_segments,
)
from dani_hil.robot import odometry
from dani_hil.robot.config import Geometry, RobotConfig
from dani_hil.robot.odometry import Pose2D

FloatArray = npt.NDArray[np.float64]


#: A wall seen within this of its normal echoes (the mock's surface lobe has sigma 22°): a
#: beam that near a wall line's normal passed it without an echo says the wall stops there.
WALL_ECHO_INCIDENCE_RAD = math.radians(30.0)


def safe_speed(
    prob: FloatArray,
    resolution_m: float,
    origin_xy_m: tuple[float, float],
    pose: Pose2D,
    v: float,
    omega: float,
    checked: PlannerParams,
    settings: MissionSettings,
    echoes: Sequence[tuple[float, ...]],
    t_now_s: float,
    sensor_xy_m: tuple[float, float],
    beam_half_width_rad: float,
    reaction_s: float = 0.0,
    beams: Sequence[tuple[float, ...]] = (),
) -> tuple[float, str | None]:
    """Forward speed after the safety checks (map look-ahead with the keep-out of
    ``checked``, unknown space ahead, sonar front stop and echo guard on ``echoes``, rows of
    (t_s, x_m, y_m, servo_rad, sensor x_m, y_m, yaw_rad, range_m, on_body) in the world
    frame: ``dani_hil.mission.mapper.MissionMapper.recent_echoes``), and
    why it was zeroed (None: it was not). ``reaction_s``: how late the command lands (device
    s); the echo guard looks that much further ahead. ``beams``: ``MissionMapper.recent_beams``,
    where the walls the guard keeps out of stop."""
    if v <= 0.0:
        return v, None
    s = settings
    ahead = v * s.run.control_period_s + s.safety.lookahead_stop_m
    xy = (pose.x_m, pose.y_m)
    if not motion_is_safe(prob, resolution_m, origin_xy_m, xy, pose.yaw_rad, ahead, checked):
        return 0.0, "forward motion blocked by the map: turning only"
    if s.safety.known_space_only and unknown_ahead(prob, resolution_m, origin_xy_m, pose, ahead,
                                            checked):  # fmt: skip
        # The planner treats unknown cells as free (it must, to leave the first sweep's
        # fan); the wheels only drive where the sonar has seen free space: a wall that was
        # never echoed (specular, or not yet swept) is never driven into.
        return 0.0, "space ahead not yet seen free: turning/waiting for the sweep"
    if front_blocked(echoes, t_now_s, pose, v, omega, ahead + v * reaction_s, sensor_xy_m, s,
                     beam_half_width_rad, beams):  # fmt: skip
        return 0.0, "a recent sonar echo blocks the motion (robot frame): turning only"
    return v, None


def unknown_ahead(
    prob: FloatArray,
    resolution_m: float,
    origin_xy_m: tuple[float, float],
    pose: Pose2D,
    ahead_m: float,
    planner: PlannerParams,
) -> bool:
    """True when a cell the body would drive into is still unknown: cells within radius +
    margin of the look-ahead point and ahead of the body's centre line (forward offset >=
    half the radius; what is beside or behind the robot it has already passed or stands on).
    """
    res = resolution_m
    keep_out = planner.keep_out_m
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    ex, ey = pose.x_m + ahead_m * c, pose.y_m + ahead_m * s
    ox, oy = origin_xy_m
    rows, cols = prob.shape
    n = math.ceil(keep_out / res) + 1
    r0, c0 = math.floor((ey - oy) / res), math.floor((ex - ox) / res)
    r_lo, r_hi = max(r0 - n, 0), min(r0 + n + 1, rows)
    c_lo, c_hi = max(c0 - n, 0), min(c0 + n + 1, cols)
    if r_lo >= r_hi or c_lo >= c_hi:
        return True  # off the map: unknown
    rr, cc = np.mgrid[r_lo:r_hi, c_lo:c_hi]
    x = ox + (cc + 0.5) * res
    y = oy + (rr + 0.5) * res
    near = np.hypot(x - ex, y - ey) <= keep_out
    forward = (x - pose.x_m) * c + (y - pose.y_m) * s >= 0.5 * planner.robot_radius_m
    unknown = np.abs(prob[r_lo:r_hi, c_lo:c_hi] - 0.5) <= planner.unknown_band
    return bool((near & forward & unknown).any())


def front_blocked(
    echoes: Sequence[tuple[float, ...]],
    t_now_s: float,
    pose: Pose2D,
    v: float,
    omega: float,
    ahead_m: float,
    sensor_xy_m: tuple[float, float],
    settings: MissionSettings,
    beam_half_width_rad: float,
    beams: Sequence[tuple[float, ...]] = (),
) -> bool:
    """The front stop (echoes taken within ``front_half_angle_rad`` of ahead, for
    ``front_memory_s``) and the echo guard (every echo, for ``echo_guard_memory_s``, each
    spread over its range's arc across the cone: ``planning.echo_arc_points``; and the
    straight walls in them, continued past their ends: ``wall_guard_segments``), both in the
    robot's frame: each echo (a row of ``echoes``, world frame) moved by the odometry since
    its reading."""
    if not echoes:
        return False
    s = settings
    guard = s.safety.echo_guard_margin_m
    rows = np.array(echoes)
    local = echoes_in_robot_frame(rows[:, 1:3], pose.x_m, pose.y_m, pose.yaw_rad)
    front = (rows[:, 0] >= t_now_s - s.safety.front_memory_s) & (
        np.abs(rows[:, 3]) <= s.safety.front_half_angle_rad
    )
    if echoes_block_motion(local[front], v, 0.0, 0.0, 0.0, sensor_xy_m, s.safety.stop_distance_m,
                           s.safety.front_half_angle_rad):  # fmt: skip
        return True
    if guard is None:
        return False
    keep_out = s.planner.robot_radius_m + guard
    recent = rows[rows[:, 0] >= t_now_s - s.safety.echo_guard_memory_s]
    arcs = echo_arc_points(recent[:, 4:6], recent[:, 6], recent[:, 7], beam_half_width_rad)
    arcs_local = echoes_in_robot_frame(arcs, pose.x_m, pose.y_m, pose.yaw_rad)
    walls = wall_guard_segments(rows, np.array(beams).reshape(-1, 5), t_now_s, pose, s,
                                beam_half_width_rad)  # fmt: skip
    walls_local = np.hstack([
        echoes_in_robot_frame(walls[:, 0:2], pose.x_m, pose.y_m, pose.yaw_rad),
        echoes_in_robot_frame(walls[:, 2:4], pose.x_m, pose.y_m, pose.yaw_rad),
    ])  # fmt: skip
    return echoes_block_motion(arcs_local, v, omega, ahead_m, keep_out, walls=walls_local)


def wall_guard_segments(
    echoes: FloatArray,
    beams: FloatArray,
    t_now_s: float,
    pose: Pose2D,
    settings: MissionSettings,
    beam_half_width_rad: float,
) -> FloatArray:
    """Segments (K, 4, world frame): the straight walls in the echoes of the last
    ``wall_memory_s`` near the robot (not those off other robots' bodies), each continued
    along its line up to ``wall_continuation_m`` past its ends, as far as no beam of
    ``beams`` (rows of ``MissionMapper.recent_beams``) says it stops (``planning.wall_lines``)."""
    s = settings.safety
    if s.wall_continuation_m is None or echoes.shape[0] == 0:
        return np.zeros((0, 4))
    since = t_now_s - s.wall_memory_s
    # another robot's body is no wall, and it moves
    rows = echoes[(echoes[:, 0] >= since) & (echoes[:, 8] == 0.0)]
    # a wall matters when its continuation can reach the robot: echoes within the
    # continuation and a little more
    reach = s.wall_continuation_m + 2.0 * settings.planner.robot_radius_m
    near = np.hypot(rows[:, 1] - pose.x_m, rows[:, 2] - pose.y_m) <= reach
    walls = wall_segments(rows[near, 1:3])
    if walls.shape[0] == 0:
        return walls
    recent = beams[beams[:, 0] >= since, 1:5] if beams.shape[0] else np.zeros((0, 4))
    return continued(walls, s.wall_continuation_m, recent, beam_half_width_rad,
                     WALL_ECHO_INCIDENCE_RAD)  # fmt: skip


def wheel_speeds(
    v: float, omega: float, geometry: Geometry, limit_rad_s: float
) -> tuple[float, float]:
    """Wheel speeds of (v, omega) with ``geometry``, scaled together to ``limit_rad_s``."""
    left, right = odometry.wheel_speeds(geometry, v, omega)
    fastest = max(abs(left), abs(right))
    if fastest > limit_rad_s:
        left, right = left * limit_rad_s / fastest, right * limit_rad_s / fastest
    return left, right


def sonar_mount_xy_m(config: RobotConfig) -> tuple[float, float]:
    """The sonar's mount point in the robot's frame."""
    mount = config.sonar_mount
    return (mount.sonar_offset_x_m, mount.sonar_offset_y_m)
