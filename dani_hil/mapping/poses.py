"""From robot poses and servo angles to sensor poses in the world frame (Eq. 8).

The sensor frame is the robot frame moved by the mount offset and turned by the servo angle::

    T_world_sensor = T(x, y, yaw) @ T(mount_x, mount_y, mount_yaw + servo)
    T(a, b, c) = [[cos c, -sin c, a],
                  [sin c,  cos c, b],
                  [0,      0,     1]]

Each reading is placed with the robot pose *at the reading's time*, interpolated from the pose
history (``dani_hil.robot.pose_filter.PoseHistory``; the paper: the map needs sonar and location
synchronised).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.angles import wrap_angle_closed_low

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
