"""One batch of sonar readings placed in the world, and its fusion into a grid.

The mission, its replay, the reported map's rebuild and the monitor's live map all fuse through
``fuse_batch``: a batch holds, per reading, the robot pose it was read from, the sensor pose
placed from it (Eq. 8), what it read and how much it weighs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import SonarReadings, integrate
from dani_hil.mapping.sensor_model import STATUS_NO_ECHO, STATUS_OK, SensorModelParams

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int_]


@dataclass(frozen=True)
class SonarBatch:
    """N sonar readings: where they were read from and what they read (arrays of length N)."""

    poses: FloatArray  # (N, 3) the robot's pose at each reading: x_m, y_m, yaw_rad
    sigma_pose_m: FloatArray  # the pose's position sigma at each reading
    servo_rad: FloatArray  # the servo angle, robot frame
    range_m: FloatArray  # NaN: not fused (an echo off another robot, a reading left out)
    status: IntArray  # SONAR status as mapped: STATUS_OK, STATUS_NO_ECHO, STATUS_OUT_OF_RANGE
    sensor_x_m: FloatArray  # the sensor pose (Eq. 8: the mount and the servo angle)
    sensor_y_m: FloatArray
    sensor_yaw_rad: FloatArray
    weight: FloatArray  # the servo window's weight (``sensor_model.servo_window_weights``)
    bump_offset_rad: FloatArray | float = 0.0  # where each echo's bump lies off its axis


def fuse_batch(
    grid: OccupancyGrid,
    batch: SonarBatch,
    echo_model: SensorModelParams,
    no_echo_model: SensorModelParams | None = None,
) -> None:
    """Fuse ``batch`` into ``grid``. OK and OUT_OF_RANGE readings are one batch under
    ``echo_model`` (OUT_OF_RANGE as a free cone to its ``no_echo_free_range_m``); NO_ECHO
    readings a second batch under ``no_echo_model`` (skipped when None or its free range is
    0). ``bump_offset_rad``: ``dani_hil.mapping.echoes.edge_offsets``."""
    b = batch
    sx, sy, syaw = b.sensor_x_m, b.sensor_y_m, b.sensor_yaw_rad
    silent = b.status == STATUS_NO_ECHO
    echo = ~silent
    if echo.any():
        far = b.status[echo] != STATUS_OK
        offset = np.broadcast_to(np.asarray(b.bump_offset_rad, np.float64), b.status.shape)[echo]
        readings = SonarReadings.from_arrays(
            sx[echo], sy[echo], syaw[echo], b.range_m[echo], far, b.sigma_pose_m[echo],
            b.weight[echo], offset,
        )  # fmt: skip
        integrate(grid, readings, echo_model)
    if silent.any() and no_echo_model is not None and no_echo_model.no_echo_free_range_m > 0:
        readings = SonarReadings.from_arrays(
            sx[silent], sy[silent], syaw[silent], b.range_m[silent], True,
            b.sigma_pose_m[silent], b.weight[silent],
        )  # fmt: skip
        integrate(grid, readings, no_echo_model)
