"""Differential-drive physics: the paper's odometry error, motors, collisions, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mock_device.physics import NOMINAL_GEOMETRY, DiffDrive, RobotParams
from mock_device.scene import load_scene


def drive(params: RobotParams, scene: str = "calib-square", seed: int = 0) -> DiffDrive:
    return DiffDrive(params, load_scene(scene), np.random.default_rng(seed))


def pivot_by_ticks(robot: DiffDrive, degrees: float) -> float:
    """Pivot left until the encoders say ``degrees`` (nominal geometry); returns that angle."""
    g = NOMINAL_GEOMETRY
    per_tick = 2 * math.pi * g.wheel_radius_left_m / g.ticks_per_rev / g.half_wheelbase_m
    robot.set_wheel_targets(-1.0, 1.0)
    while True:
        robot.advance_to(robot.time_s + robot.dt_s)
        left, right = robot.ticks()
        if (right - left) / 2 * per_tick >= math.radians(degrees):
            robot.brake()
            break
    robot.advance_to(robot.time_s + 0.5)
    left, right = robot.ticks()
    return math.degrees((right - left) / 2 * per_tick)


def test_a_90_degree_turn_by_encoder_counts_ends_near_86() -> None:
    robot = drive(RobotParams(slip_sigma_m_per_sqrt_m=0.0))
    measured = pivot_by_ticks(robot, 90.0)
    true = math.degrees(robot.state.yaw_rad)
    assert true / measured == pytest.approx(86.0 / 90.0, rel=2e-3)
    assert 85.0 < true * 90.0 / measured < 87.0


def test_without_odometry_errors_the_turn_is_exact() -> None:
    robot = drive(RobotParams(odometry_errors=False, slip_sigma_m_per_sqrt_m=0.0))
    measured = pivot_by_ticks(robot, 90.0)
    assert math.degrees(robot.state.yaw_rad) == pytest.approx(measured, rel=2e-3)


def test_unequal_wheels_curve_a_straight_command() -> None:
    params = RobotParams(slip_sigma_m_per_sqrt_m=0.0, wheel_diameter_ratio=1.01)
    robot = drive(params)
    robot.set_wheel_targets(4.0, 4.0)
    robot.advance_to(5.0)
    g = robot.geometry
    assert g.wheel_radius_right_m > g.wheel_radius_left_m
    assert (g.wheel_radius_left_m + g.wheel_radius_right_m) / 2 == pytest.approx(0.116)
    phi = robot.state.wheel_angle_left_rad
    expected = (g.wheel_radius_right_m - g.wheel_radius_left_m) * phi / (2 * g.half_wheelbase_m)
    assert robot.state.yaw_rad == pytest.approx(expected, rel=1e-6)
    assert robot.state.yaw_rad > 0  # the bigger right wheel turns it left


def test_motor_first_order_response_limits_and_brake() -> None:
    params = RobotParams(slip_sigma_m_per_sqrt_m=0.0)
    robot = drive(params)
    robot.set_wheel_targets(2.0, 2.0)
    robot.advance_to(0.02)
    # Acceleration-limited at first: at most 20 rad/s^2.
    assert robot.state.omega_left_rad_s <= 20.0 * 0.02 + 1e-9
    robot.advance_to(1.0)
    assert robot.state.omega_left_rad_s == pytest.approx(2.0, abs=1e-3)
    robot.set_wheel_targets(50.0, 50.0)  # clamped to the motor limit
    assert robot.targets_rad_s == (12.0, 12.0)
    robot.set_wheel_targets(2.0, 2.0)
    robot.advance_to(2.0)
    robot.brake()
    robot.advance_to(2.0 + 2.0 / 80.0 + 2 * robot.dt_s)
    assert robot.state.omega_left_rad_s == 0.0 and not robot.is_moving()
    ticks = robot.ticks()
    robot.advance_to(3.0)
    assert robot.ticks() == ticks


def test_the_body_never_passes_a_wall_and_contact_stops_it() -> None:
    params = RobotParams(robot_radius_m=0.2)
    robot = drive(params, "calib-wall-0.8")
    robot.set_wheel_targets(8.0, 8.0)
    contact_at = None
    for _ in range(1000):
        robot.advance_to(robot.time_s + 0.01)
        assert robot.state.x_m <= 2.5 - 0.2 + 1e-9
        if contact_at is None and robot.last_contact_s > 0:
            contact_at = robot.last_contact_s
    assert contact_at is not None
    assert robot.in_contact(robot.time_s)
    assert robot.state.x_m > 2.5 - 0.2 - 0.05  # it stopped right at the wall
    assert robot.targets_rad_s == (0.0, 0.0)  # a fresh command is needed to move again
    robot.set_wheel_targets(-3.0, -3.0)  # backing off works
    robot.advance_to(robot.time_s + 1.0)
    assert robot.state.x_m < 2.5 - 0.5
    assert not robot.in_contact(robot.time_s)


def test_slip_is_seeded() -> None:
    def final(seed: int) -> tuple[float, float, float]:
        robot = drive(RobotParams(slip_sigma_m_per_sqrt_m=0.01), seed=seed)
        robot.set_wheel_targets(3.0, 3.2)
        robot.advance_to(5.0)
        return robot.state.x_m, robot.state.y_m, robot.state.yaw_rad

    assert final(1) == final(1)
    assert final(1) != final(2)


def test_physics_rate_must_be_at_least_200_hz() -> None:
    with pytest.raises(ValueError):
        drive(RobotParams(physics_hz=100.0))
