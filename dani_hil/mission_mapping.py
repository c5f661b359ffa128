"""The mission's map update: its sensor model from the robot configuration, and one batch of
sonar readings placed at their poses (Eq. 8) and fused into the grid."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import SonarReadings, integrate
from dani_hil.mapping.poses import sensor_pose
from dani_hil.mapping.sensor_model import SensorModelParams, servo_window_weights
from dani_hil.mission_settings import MissionSettings
from dani_hil.protocol.messages import SonarStatus
from dani_hil.robot.config import RobotConfig

FloatArray = npt.NDArray[np.float64]


def sensor_model_params(config: RobotConfig, settings: MissionSettings) -> SensorModelParams:
    """The mapper's sensor model from the robot configuration (its [sonar_model] table).

    The config's range noise is ``sigma_d_m + growth * (r - 1 m)``; the mapper's is
    ``sigma_d0 + per_m * r``: the same line written from r = 0."""
    model = config.sonar_model
    lo_deg, hi_deg = model.stable_window_deg
    return SensorModelParams(
        max_range_m=model.max_range_m,
        cone_half_width_rad=min(0.5 * model.beam_width_rad, settings.cone_half_width_rad),
        sigma_theta_rad=model.sigma_theta_rad,
        sigma_d0_m=max(model.sigma_d_min_m, model.sigma_d_m - model.sigma_d_growth_m_per_m),
        sigma_d_per_m=model.sigma_d_growth_m_per_m,
        no_echo_free_range_m=min(settings.out_of_range_free_m, model.max_range_m),
        servo_window_rad=(math.radians(lo_deg), math.radians(hi_deg)),
        outside_window="downweight" if settings.outside_window == "downweight" else "drop",
        outside_window_weight=settings.outside_window_weight,
        p_hit=settings.p_hit,
        p_miss=settings.p_miss,
    )


def fuse_sonar(
    grid: OccupancyGrid,
    poses: FloatArray,
    sigma_pose_m: FloatArray,
    servo_rad: FloatArray,
    range_m: FloatArray,
    status: npt.NDArray[np.int_],
    config: RobotConfig,
    echo_model: SensorModelParams,
    no_echo_model: SensorModelParams | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Fuse sonar readings taken at robot ``poses`` (N, 3) into ``grid``; returns the sensor
    poses (x, y, yaw arrays, Eq. 8 with the config's mount).

    OK and OUT_OF_RANGE readings are one batch under ``echo_model`` (OUT_OF_RANGE as a free
    cone to its ``no_echo_free_range_m``); NO_ECHO readings a second batch under
    ``no_echo_model`` (skipped when None or its free range is 0)."""
    mount = config.sonar_mount
    sx, sy, syaw = sensor_pose(
        poses[:, 0], poses[:, 1], poses[:, 2], servo_rad,
        mount.sonar_offset_x_m, mount.sonar_offset_y_m, mount.sonar_yaw_offset_rad,
    )  # fmt: skip
    weight = servo_window_weights(servo_rad + mount.sonar_yaw_offset_rad, echo_model)
    silent = status == SonarStatus.NO_ECHO
    echo = ~silent
    if echo.any():
        far = status[echo] != SonarStatus.OK
        batch = SonarReadings.from_arrays(
            sx[echo], sy[echo], syaw[echo], range_m[echo], far, sigma_pose_m[echo], weight[echo]
        )
        integrate(grid, batch, echo_model)
    if silent.any() and no_echo_model is not None and no_echo_model.no_echo_free_range_m > 0:
        batch = SonarReadings.from_arrays(
            sx[silent], sy[silent], syaw[silent], range_m[silent], True,
            sigma_pose_m[silent], weight[silent],
        )  # fmt: skip
        integrate(grid, batch, no_echo_model)
    return sx, sy, syaw
