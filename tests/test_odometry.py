"""Odometry on hand-computed paths, tick wrap, and batch vs step-by-step agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dani_hil.angles import wrap_angle_closed_high
from dani_hil.robot.config import Geometry
from dani_hil.robot.odometry import (
    ORIGIN,
    Pose2D,
    integrate_travel,
    poses_from_ticks,
    step_pose,
    tick_delta,
    tick_deltas,
    unwrap_ticks,
)

# 0.1 pi m per wheel turn, 1000 ticks: one tick is 0.1 pi mm; the paths below are whole ticks
GEOMETRY = Geometry(
    wheel_radius_left_m=0.05, wheel_radius_right_m=0.05, half_wheelbase_m=0.2, ticks_per_rev=1000
)


def ramp(total: int, steps: int) -> np.ndarray:
    return np.round(np.linspace(0, total, steps + 1)).astype(np.int64)


def fold_steps(left: np.ndarray, right: np.ndarray, geometry: Geometry) -> Pose2D:
    pose = ORIGIN
    for dl, dr in zip(np.diff(left), np.diff(right), strict=True):
        pose = step_pose(
            pose,
            float(dl) * geometry.metres_per_tick_left,
            float(dr) * geometry.metres_per_tick_right,
            geometry.half_wheelbase_m,
        )
    return pose


def test_straight_line() -> None:
    ticks = ramp(10_000, 50)  # 10 revolutions = pi metres
    poses = poses_from_ticks(ticks, ticks, GEOMETRY)
    np.testing.assert_allclose(poses[-1], [math.pi, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(poses[:, 1:], 0.0, atol=1e-15)


@pytest.mark.parametrize("steps", [1, 7, 100])
def test_pivot_about_the_left_wheel_is_the_papers_eq3_circle(steps: int) -> None:
    # left wheel still, right wheel rolls 2 l phi for phi = 90 deg: 0.2 pi m = 2000 ticks
    right = ramp(2000, steps)
    left = np.zeros_like(right)
    poses = poses_from_ticks(left, right, GEOMETRY)
    l_m = GEOMETRY.half_wheelbase_m
    np.testing.assert_allclose(poses[-1], [l_m, l_m, math.pi / 2], atol=1e-12)
    # every intermediate pose is on the circle of radius l about the left wheel at (0, l)
    radius = np.hypot(poses[:, 0], poses[:, 1] - l_m)
    np.testing.assert_allclose(radius, l_m, atol=1e-12)


@pytest.mark.parametrize("steps", [1, 4, 200])  # steps that keep both wheels in whole ticks
def test_half_circle_arc_is_exact_in_any_number_of_steps(steps: int) -> None:
    # radius 1 m about (0, 1): right wheel on 1.2 m, left on 0.8 m, half a turn
    right = ramp(12_000, steps)
    left = ramp(8_000, steps)
    poses = poses_from_ticks(left, right, GEOMETRY)
    np.testing.assert_allclose(poses[-1], [0.0, 2.0, math.pi], atol=1e-12)


def test_midpoint_rule_would_be_wrong_on_one_big_step() -> None:
    # guards the exact arc: the midpoint form gives chord = ds, i.e. pi m instead of 2 m
    ds, dyaw = math.pi, math.pi
    midpoint_y = ds * math.sin(dyaw / 2)
    pose = step_pose(ORIGIN, 0.8 * math.pi, 1.2 * math.pi, 0.2)
    assert pose.y_m == pytest.approx(2.0, abs=1e-12)
    assert abs(midpoint_y - 2.0) > 1.0


def test_unequal_radii_curve_towards_the_smaller_wheel() -> None:
    geometry = Geometry(0.05, 0.0505, 0.2, 1000)
    ticks = ramp(5000, 20)
    end = poses_from_ticks(ticks, ticks, geometry)[-1]
    ds_l = 5 * 2 * math.pi * 0.05
    ds_r = 5 * 2 * math.pi * 0.0505
    assert end[2] == pytest.approx((ds_r - ds_l) / 0.4, rel=1e-12)
    assert end[1] > 0  # turned left, towards the smaller left wheel


def test_reverse_and_spot_turn() -> None:
    poses = poses_from_ticks(ramp(-1000, 10), ramp(1000, 10), GEOMETRY)
    # spot turn: wheels travel -/+ 0.1 pi m, yaw = 0.2 pi / 0.4 = pi / 2, P stays put
    np.testing.assert_allclose(poses[-1], [0.0, 0.0, math.pi / 2], atol=1e-12)
    back = poses_from_ticks(ramp(-1000, 10), ramp(-1000, 10), GEOMETRY)
    np.testing.assert_allclose(back[-1], [-0.1 * math.pi, 0.0, 0.0], atol=1e-12)


def test_tick_wrap_at_the_i32_limit() -> None:
    i32_max = 2**31 - 1
    assert tick_delta(-(2**31) + 499, i32_max - 500) == 1000
    assert tick_delta(i32_max - 500, -(2**31) + 499) == -1000
    assert tick_delta(5, 3) == 2
    true_counts = np.arange(0, 20_001, 1000, dtype=np.int64) + (i32_max - 10_000)
    wire = ((true_counts + 2**31) % 2**32) - 2**31  # what an i32 counter sends
    assert wire.min() < 0 < wire.max()  # it did wrap
    np.testing.assert_array_equal(unwrap_ticks(wire), true_counts)
    np.testing.assert_array_equal(tick_deltas(wire), np.full(20, 1000))
    wrapped = poses_from_ticks(wire, wire, GEOMETRY)
    plain = poses_from_ticks(true_counts - true_counts[0], true_counts - true_counts[0], GEOMETRY)
    np.testing.assert_allclose(wrapped, plain, atol=1e-12)
    # a counter sent as u32 gives the same deltas
    np.testing.assert_array_equal(tick_deltas(wire % 2**32), tick_deltas(wire))


def test_batch_agrees_with_step_by_step_on_a_random_path() -> None:
    rng = np.random.default_rng(7)
    left = np.concatenate([[0], np.cumsum(rng.integers(-30, 60, 500))])
    right = np.concatenate([[0], np.cumsum(rng.integers(-30, 60, 500))])
    geometry = Geometry(0.049, 0.051, 0.18, 1000)
    batch = poses_from_ticks(left, right, geometry)
    np.testing.assert_allclose(batch[-1], fold_steps(left, right, geometry), atol=1e-12)


def test_integrate_travel_starts_at_the_start_pose() -> None:
    start = Pose2D(1.0, 2.0, math.pi / 2)
    poses = integrate_travel([1.0], [1.0], 0.2, start)
    np.testing.assert_allclose(
        poses, [[1.0, 2.0, math.pi / 2], [1.0, 3.0, math.pi / 2]], atol=1e-12
    )
    with pytest.raises(ValueError):
        integrate_travel([1.0, 2.0], [1.0], 0.2)


def test_wrap_angle_closed_high() -> None:
    np.testing.assert_allclose(
        wrap_angle_closed_high([0.0, math.pi, -math.pi, 3 * math.pi / 2, 7.0]),
        [0.0, math.pi, math.pi, -math.pi / 2, 7.0 - 2 * math.pi],
    )
