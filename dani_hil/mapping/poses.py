"""From robot poses and servo angles to sensor poses in the world frame (Eq. 8).

The sensor frame is the robot frame moved by the mount offset and turned by the servo angle::

    T_world_sensor = T(x, y, yaw) @ T(mount_x, mount_y, mount_yaw + servo)
    T(a, b, c) = [[cos c, -sin c, a],
                  [sin c,  cos c, b],
                  [0,      0,     1]]

Each reading is placed with the robot pose *at the reading's time*, interpolated from the pose
history (the paper: the map needs sonar and location synchronised).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.angles import wrap_angle_closed_low
from dani_hil.errors import ConfigError
from dani_hil.mapping.integrate import SonarReadings
from dani_hil.mapping.sensor_model import SensorModelParams, echo_flags, servo_window_weights

FloatArray = NDArray[np.float64]


def homogeneous(x_m: ArrayLike, y_m: ArrayLike, yaw_rad: ArrayLike) -> FloatArray:
    """The 3x3 homogeneous transforms ``T(x, y, yaw)`` (shape ``(..., 3, 3)``)."""
    x, y, c = np.broadcast_arrays(
        np.asarray(x_m, np.float64), np.asarray(y_m, np.float64), np.asarray(yaw_rad, np.float64)
    )
    out = np.zeros((*x.shape, 3, 3))
    cos, sin = np.cos(c), np.sin(c)
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = cos, -sin, x
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = sin, cos, y
    out[..., 2, 2] = 1.0
    return out


def sensor_pose(
    robot_x_m: ArrayLike,
    robot_y_m: ArrayLike,
    robot_yaw_rad: ArrayLike,
    servo_rad: ArrayLike = 0.0,
    mount_x_m: float = 0.0,
    mount_y_m: float = 0.0,
    mount_yaw_rad: float = 0.0,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """World ``(x, y, yaw)`` of the sensor: ``T(robot) @ T(mount, mount_yaw + servo)``, written
    out (the product of the two transforms of the module docstring), vectorised."""
    x, y, yaw, servo = np.broadcast_arrays(
        np.asarray(robot_x_m, np.float64),
        np.asarray(robot_y_m, np.float64),
        np.asarray(robot_yaw_rad, np.float64),
        np.asarray(servo_rad, np.float64),
    )
    cos, sin = np.cos(yaw), np.sin(yaw)
    sx = x + cos * mount_x_m - sin * mount_y_m
    sy = y + sin * mount_x_m + cos * mount_y_m
    return sx, sy, wrap_angle_closed_low(yaw + mount_yaw_rad + servo)


def interpolate_poses(times_s: ArrayLike, poses: ArrayLike, query_s: ArrayLike) -> FloatArray:
    """Poses ``(x, y, yaw)`` at ``query_s`` by linear interpolation of the history
    ``(times_s[i], poses[i])`` (times increasing); yaw is unwrapped first, so a turn through ±π
    interpolates the short way. Queries outside the history get the first / last pose (no
    extrapolation). Returns shape ``(len(query_s), 3)`` with yaw in [-π, π)."""
    t = np.asarray(times_s, np.float64).reshape(-1)
    pz = np.asarray(poses, np.float64).reshape(-1, 3)
    q = np.asarray(query_s, np.float64).reshape(-1)
    if t.size == 0 or pz.shape[0] != t.size:
        raise ConfigError(f"interpolate_poses: {t.size} times for {pz.shape[0]} poses")
    if np.any(np.diff(t) <= 0):
        raise ConfigError("interpolate_poses: times_s must be strictly increasing")
    yaw = np.unwrap(pz[:, 2])
    out = np.empty((q.size, 3))
    out[:, 0] = np.interp(q, t, pz[:, 0])
    out[:, 1] = np.interp(q, t, pz[:, 1])
    out[:, 2] = wrap_angle_closed_low(np.interp(q, t, yaw))
    return out


def readings_from_samples(
    t_s: ArrayLike,
    servo_rad: ArrayLike,
    range_m: ArrayLike,
    status: ArrayLike,
    pose_times_s: ArrayLike,
    poses: ArrayLike,
    params: SensorModelParams,
    mount_x_m: float = 0.0,
    mount_y_m: float = 0.0,
    mount_yaw_rad: float = 0.0,
    sigma_pose_m: ArrayLike = 0.0,
) -> SonarReadings:
    """World-frame readings from timestamped sonar samples and a pose history: interpolate the
    robot pose at each sample time, apply mount and servo (Eq. 8), read the SONAR status codes
    (``echo_flags``: 0 ok, 1 no echo, 2 out of range), weight by the servo window (readings
    outside it dropped or down-weighted, per ``params``; unusable readings get weight 0).
    ``sigma_pose_m`` is the pose filter's position σ (scalar or per sample)."""
    pose = interpolate_poses(pose_times_s, poses, t_s)
    sx, sy, syaw = sensor_pose(
        pose[:, 0], pose[:, 1], pose[:, 2], servo_rad, mount_x_m, mount_y_m, mount_yaw_rad
    )
    servo = np.broadcast_to(np.asarray(servo_rad, np.float64), sx.shape)
    rng = np.broadcast_to(np.asarray(range_m, np.float64), sx.shape)
    no_echo, usable = echo_flags(np.broadcast_to(np.asarray(status), sx.shape), rng, params)
    weight = np.where(usable, servo_window_weights(servo, params), 0.0)
    return SonarReadings.from_arrays(sx, sy, syaw, rng, no_echo, sigma_pose_m, weight)
