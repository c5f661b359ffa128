"""Echoes from other robots' bodies: told from the sensor poses and the bodies' positions,
and not fused into the map (live or rebuilt)."""

from __future__ import annotations

import math

import numpy as np

from dani_hil.mapping.bodies import echoes_on_bodies
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.reported import ReportedMap
from dani_hil.mapping.sonar_batch import fuse_batch
from dani_hil.mission.mapper import place_readings, sensor_model_params, without_body_echoes
from dani_hil.mission.settings import MissionSettings
from dani_hil.protocol import SonarStatus
from dani_hil.robot.config import RobotConfig
from tests.test_mapping_occlusion import rebuild

HALF_BEAM = math.radians(7.5)


def _on_body(yaw_deg: list[float], range_m: list[float], echo: list[bool],
             bodies: list[tuple[float, float]]) -> list[bool]:  # fmt: skip
    n = len(yaw_deg)
    got = echoes_on_bodies(np.zeros(n), np.zeros(n), np.radians(yaw_deg), np.array(range_m),
                           np.array(echo), bodies, 0.2, HALF_BEAM, 0.1)  # fmt: skip
    return [bool(v) for v in got]


def test_an_echo_from_a_body_in_the_beam_is_told() -> None:
    body = [(1.0, 0.0)]  # its near side 0.8 m out on the axis
    # at its near side, inside it, beyond it (a wall behind), short of it (something nearer)
    assert _on_body([0, 0, 0, 0], [0.8, 1.0, 1.6, 0.5], [True] * 4, body) == [
        True, True, False, False,
    ]  # fmt: skip
    # no echo: a free cone through a robot clears free cells
    assert _on_body([0], [0.8], [False], body) == [False]
    # the disc (11.5 deg half size, 17 deg with the margin) meets the 7.5 deg beam's edge at
    # 24 deg off the axis, not at 30
    assert _on_body([20, 24, 30], [0.85] * 3, [True] * 3, body) == [True, True, False]
    assert _on_body([0, 0], [0.8, 1.0], [True, True], []) == [False, False]
    # the nearest of two bodies, and one behind the sensor
    two = [(1.0, 0.0), (-1.0, 0.0)]
    assert _on_body([0, 180, 90], [0.85, 0.85, 0.85], [True] * 3, two) == [True, True, False]


def test_body_echoes_add_no_wall_live_or_rebuilt() -> None:
    config = RobotConfig()
    settings = MissionSettings(goal_xy_m=(2.0, 0.0))
    model = sensor_model_params(config, settings)
    n = 12
    poses = np.tile([0.0, 0.0, 0.0], (n, 1))
    servo = np.radians(np.linspace(-30.0, 30.0, n))
    rng = np.full(n, 1.2)  # every beam hears something 1.2 m out
    status = np.full(n, int(SonarStatus.OK))
    sigma = np.full(n, 0.01)
    body = [(1.4, 0.5)]  # a robot left of the axis: its near side 1.29 m from the sonar
    fused = without_body_echoes(rng, status, poses, servo, config, body, 0.2, 0.15)
    left = servo > math.radians(10.0)
    assert np.isnan(fused[left]).all() and np.isfinite(fused[servo < 0]).all()
    assert without_body_echoes(rng, status, poses, servo, config, [], 0.2, 0.15) is rng

    grid = OccupancyGrid.centered((0.0, 0.0), 2.0, settings.grid.resolution_m)
    log = ReportedMap()
    batch = place_readings(poses, sigma, servo, fused, status, config, model)
    fuse_batch(grid, batch, model, None)
    log.add(batch)
    sx, sy, syaw = batch.sensor_x_m, batch.sensor_y_m, batch.sensor_yaw_rad
    rebuilt, dropped = rebuild(log, grid, config, model, None, settings)
    for g in (grid, rebuilt):
        ex = sx + 1.2 * np.cos(syaw)
        ey = sy + 1.2 * np.sin(syaw)
        rows, cols = g.world_to_grid(ex, ey)
        echoes = g.log_odds[rows, cols]
        assert (echoes[~left & (servo < 0)] > 0).all()  # the others are walls
        assert (echoes[left] <= 0).all()  # the robot's echoes are not
    assert dropped == 0
