"""The echo guard holds where the pose does not: a pose filter fed a wheelbase 5 % too long
believes the robot heads away from a wall it is closing on; the guard, reading the recent
echoes in the robot's own frame, stops it short of the wall."""

from __future__ import annotations

import math

import numpy as np

from dani_hil.planning.safety import echo_arc_points, echoes_block_motion, echoes_in_robot_frame
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import Pose2D, step_pose
from dani_hil.robot.pose_filter import PoseFilter

WALL_Y_M = 0.6  # a wall along y = 0.6 m, the robot starting at the origin
RADIUS_M = 0.2
KEEP_OUT_M = RADIUS_M + 0.04
PERIOD_S = 0.1
SPEED_M_S = 0.2
MEMORY_S = 6.0


def echo_range_m(pose: Pose2D, beam_rad: float) -> float | None:
    """Range from the true pose along a beam to the wall (None: no hit within 3 m)."""
    up = math.sin(pose.yaw_rad + beam_rad)
    if up <= 1e-6:
        return None
    r = (WALL_Y_M - pose.y_m) / up
    return r if r <= 3.0 else None


def drive_toward_the_wall(guarded: bool) -> tuple[float, float]:
    """Turn in place by 372 deg (true; the filter makes it 354 deg: 6 deg away from the wall
    while the robot heads 12 deg toward it), then drive straight with the sonar sweeping; returns
    (the true clearance at the end, the believed distance of the centre from the wall)."""
    true_config = RobotConfig()
    g = true_config.geometry
    wrong = true_config.with_geometry(half_wheelbase_m=g.half_wheelbase_m * 1.05)
    filt = PoseFilter(wrong)
    truth = Pose2D(0.0, 0.0, 0.0)
    ticks = np.zeros(2)
    t = 0.0
    filt.update_encoders(t, 0, 0)

    def move(ds_left: float, ds_right: float) -> None:
        nonlocal truth, t
        truth = step_pose(truth, ds_left, ds_right, g.half_wheelbase_m)
        ticks[:] += (ds_left / g.metres_per_tick_left, ds_right / g.metres_per_tick_right)
        t += PERIOD_S
        filt.update_encoders(t, round(ticks[0]), round(ticks[1]))

    turn = math.radians(372.0) * g.half_wheelbase_m  # each wheel's travel
    for _ in range(40):
        move(-turn / 40, turn / 40)
    echoes: list[tuple[float, float, float]] = []
    servo = np.radians(np.arange(-90, 91, 15))
    for step in range(300):
        beam = float(servo[step % servo.size])
        r = echo_range_m(truth, beam)
        believed = filt.pose
        if r is not None:  # placed with the believed pose, as the mission does
            a = believed.yaw_rad + beam
            echoes.append((t, believed.x_m + r * math.cos(a), believed.y_m + r * math.sin(a)))
        echoes = [e for e in echoes if e[0] >= t - MEMORY_S]
        if guarded and echoes:
            pts = np.array([e[1:] for e in echoes])
            local = echoes_in_robot_frame(pts, *believed)
            ahead = SPEED_M_S * PERIOD_S + 0.05
            if echoes_block_motion(local, SPEED_M_S, 0.0, ahead, KEEP_OUT_M):
                break
        if WALL_Y_M - truth.y_m < RADIUS_M:
            break  # touching the wall
        d = SPEED_M_S * PERIOD_S
        move(d, d)
    return WALL_Y_M - truth.y_m, WALL_Y_M - filt.pose.y_m


def test_the_guard_stops_short_of_a_wall_the_wrong_pose_puts_far_away() -> None:
    clearance, believed = drive_toward_the_wall(guarded=True)
    assert RADIUS_M < clearance < KEEP_OUT_M + 0.03  # stopped, 0.01-0.07 m from touching
    assert believed > 0.7  # the pose filter had it more than 0.5 m clear, heading away
    # without the guard the same drive touches the wall
    unguarded, _ = drive_toward_the_wall(guarded=False)
    assert unguarded < RADIUS_M


def test_a_wall_end_seen_at_the_edge_of_the_cone_blocks_the_path_past_it() -> None:
    """A thin wall's free end 0.24 m beside the straight path ahead (inside the 0.26 m
    keep-out) echoes a beam whose axis points 7 deg to its left: the cone's first echo comes
    from that end, so the axis point at the echo's range lies 0.30 m beside the path and alone
    would let the robot drive on. The guard reads the whole arc of the echo's range."""
    wall_end = np.array([0.5, 0.24])
    half_width = math.radians(7.5)
    beam_yaw = math.atan2(wall_end[1], wall_end[0]) + math.radians(7.0)
    rng = float(np.hypot(*wall_end))  # nearest reflector in the cone: the wall's end
    axis_point = rng * np.array([[math.cos(beam_yaw), math.sin(beam_yaw)]])
    keep_out = RADIUS_M + 0.06
    assert not echoes_block_motion(axis_point, SPEED_M_S, 0.0, 0.8, keep_out)
    arc = echo_arc_points(np.zeros((1, 2)), np.array([beam_yaw]), np.array([rng]), half_width)
    assert arc.shape == (5, 2)
    assert np.allclose(np.hypot(arc[:, 0], arc[:, 1]), rng)
    assert echoes_block_motion(arc, SPEED_M_S, 0.0, 0.8, keep_out)
    # turning away from it, the same echo lets the robot go
    assert not echoes_block_motion(arc, SPEED_M_S, -1.5, 0.3, keep_out)
