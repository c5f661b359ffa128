"""PoseFilter (an EKF) and PoseHistory: mean is odometry, covariance grows with travel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dani_hil.errors import LocalError, PoseUnavailable
from dani_hil.robot.config import Geometry, OdometryNoise, RobotConfig
from dani_hil.robot.odometry import ORIGIN, Pose2D, poses_from_ticks, step_pose
from dani_hil.robot.pose_filter import PoseFilter, PoseHistory

GEOMETRY = Geometry(0.049, 0.051, 0.18, 1000)
CONFIG = RobotConfig(
    geometry=GEOMETRY,
    odometry_noise=OdometryNoise(random_var_m2_per_m=1e-4, systematic_m_per_m=0.01),
)


def random_ticks(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    start = 2**31 - 3000  # wraps during the run
    left = start + np.concatenate([[0], np.cumsum(rng.integers(-20, 60, n))])
    right = start + np.concatenate([[0], np.cumsum(rng.integers(-20, 60, n))])
    wrap = lambda a: ((a + 2**31) % 2**32) - 2**31  # noqa: E731
    return wrap(left), wrap(right)


def test_mean_equals_plain_odometry_exactly() -> None:
    left, right = random_ticks(3, 400)
    signed = lambda d: ((d + 2**31) % 2**32) - 2**31  # noqa: E731
    ds_left = signed(np.diff(left)) * GEOMETRY.metres_per_tick_left
    ds_right = signed(np.diff(right)) * GEOMETRY.metres_per_tick_right
    pose_filter = PoseFilter(CONFIG)
    expected = ORIGIN
    for k in range(left.size):
        got = pose_filter.update_encoders(0.02 * k, int(left[k]), int(right[k]))
        if k:
            expected = step_pose(
                expected, float(ds_left[k - 1]), float(ds_right[k - 1]), GEOMETRY.half_wheelbase_m
            )
        assert got == expected  # bit for bit, every step
    np.testing.assert_array_equal(pose_filter.history.means[-1], np.array(expected))
    batch = poses_from_ticks(left, right, GEOMETRY)
    np.testing.assert_allclose(pose_filter.history.means, batch, atol=1e-12)


def test_covariance_grows_with_travel_and_not_when_still() -> None:
    pose_filter = PoseFilter(CONFIG)
    per_step = 20  # ticks per 20 ms on each wheel: straight ahead
    metres_per_step = per_step * GEOMETRY.metres_per_tick_left
    steps_per_metre = round(1.0 / metres_per_step)
    traces, lateral = [], {}
    for k in range(2 * steps_per_metre + 1):
        pose_filter.update_encoders(0.02 * k, per_step * k, round(per_step * k * 0.049 / 0.051))
        traces.append(np.trace(pose_filter.cov))
        if k in (steps_per_metre, 2 * steps_per_metre):
            lateral[k] = pose_filter.cov[1, 1]
    assert np.all(np.diff(traces) > 0)
    # heading uncertainty integrates into lateral uncertainty: more than linear in distance
    assert lateral[2 * steps_per_metre] > 4.0 * lateral[steps_per_metre]
    assert pose_filter.cov[0, 0] > 0 and pose_filter.cov[2, 2] > 0
    still = pose_filter.cov
    t_last = pose_filter.t_s
    assert t_last is not None
    last_left, last_right = (
        per_step * 2 * steps_per_metre,
        round(per_step * 2 * steps_per_metre * 0.049 / 0.051),
    )
    for k in range(1, 20):
        pose_filter.update_encoders(t_last + 0.02 * k, last_left, last_right)
    np.testing.assert_array_equal(pose_filter.cov, still)
    eig = np.linalg.eigvalsh(pose_filter.cov)
    assert eig.min() >= -1e-15


def test_more_noise_means_more_covariance() -> None:
    low = PoseFilter(CONFIG)
    high = PoseFilter(RobotConfig(geometry=GEOMETRY, odometry_noise=OdometryNoise(4e-4, 0.02)))
    for k in range(100):
        for f in (low, high):
            f.update_encoders(0.02 * k, 30 * k, 40 * k)
    assert np.all(np.diag(high.cov) > np.diag(low.cov))


def test_history_interpolates_mean_and_covariance() -> None:
    pose_filter = PoseFilter(CONFIG)
    for k in range(11):
        pose_filter.update_encoders(0.1 * k, 100 * k, 100 * k)
    mean_a, cov_a = pose_filter.history.at(0.3)
    mean_b, cov_b = pose_filter.history.at(0.4)
    mid, cov_mid = pose_filter.history.at(0.35)
    np.testing.assert_allclose(mid, 0.5 * (mean_a + mean_b), atol=1e-15)
    np.testing.assert_allclose(cov_mid, 0.5 * (cov_a + cov_b), rtol=1e-12)
    batch, covs = pose_filter.history.at(np.array([0.0, 0.35, 1.0]))
    assert batch.shape == (3, 3) and covs.shape == (3, 3, 3)
    np.testing.assert_allclose(batch[1], mid)
    np.testing.assert_allclose(batch[2], pose_filter.pose)
    with pytest.raises(PoseUnavailable, match="history covers"):
        pose_filter.history.at(1.01)
    with pytest.raises(PoseUnavailable):
        pose_filter.history.at(-0.1)
    # just past the newest sample: extrapolated at the last velocity when allowed
    ahead, _ = pose_filter.history.at(1.05, max_extrapolation_s=0.1)
    step = pose_filter.history.means[-1] - pose_filter.history.means[-2]
    np.testing.assert_allclose(ahead, pose_filter.history.means[-1] + 0.5 * step, atol=1e-12)
    estimate = pose_filter.history.estimate_at(0.35)
    assert estimate.pose.x_m == pytest.approx(mid[0])


def test_history_interpolates_yaw_the_short_way_round() -> None:
    history = PoseHistory(8)
    history.append(0.0, [0.0, 0.0, math.pi - 0.1], np.eye(3))
    history.append(1.0, [0.0, 0.0, -math.pi + 0.1], np.eye(3))
    mean, _ = history.at(0.5)
    assert abs(abs(mean[2]) - math.pi) < 1e-12


def test_history_keeps_the_newest_capacity_samples() -> None:
    history = PoseHistory(5)
    for k in range(23):
        history.append(float(k), [k, 0.0, 0.0], np.eye(3) * k)
    assert len(history) == 5
    assert history.span_s() == (18.0, 22.0)
    np.testing.assert_array_equal(history.means[:, 0], [18, 19, 20, 21, 22])
    history.append(22.0, [99.0, 0.0, 0.0], np.eye(3))  # same time: replaces the newest
    assert history.means[-1, 0] == 99.0 and len(history) == 5
    with pytest.raises(LocalError, match="older than newest"):
        history.append(3.0, [0.0, 0.0, 0.0], np.eye(3))


def test_fusing_an_absolute_pose_pulls_the_mean_and_shrinks_covariance() -> None:
    pose_filter = PoseFilter(CONFIG)
    for k in range(200):
        pose_filter.update_encoders(0.02 * k, 20 * k, 22 * k)
    before_cov = pose_filter.cov
    odo = pose_filter.pose
    truth = Pose2D(odo.x_m + 0.05, odo.y_m - 0.05, odo.yaw_rad + 0.02)
    fused = pose_filter.fuse_pose(truth, np.diag([1e-6, 1e-6, 1e-6]))
    assert abs(fused.x_m - truth.x_m) < 0.01 and abs(fused.y_m - truth.y_m) < 0.01
    assert np.trace(pose_filter.cov) < 0.1 * np.trace(before_cov)
    # yaw measured as wrapped angle far from the continuous one: residual is wrapped
    wrapped = Pose2D(fused.x_m, fused.y_m, fused.yaw_rad + 2 * math.pi)
    again = pose_filter.fuse_pose(wrapped, np.diag([1e-6, 1e-6, 1e-6]))
    assert again.yaw_rad == pytest.approx(fused.yaw_rad, abs=1e-6)


def test_start_pose_and_time_checks() -> None:
    start = Pose2D(1.0, 2.0, 0.5)
    pose_filter = PoseFilter(CONFIG, start=start, start_cov=np.eye(3) * 1e-4)
    with pytest.raises(PoseUnavailable):
        pose_filter.estimate()
    assert pose_filter.update_encoders(5.0, 123, -456) == start
    with pytest.raises(LocalError, match="older than the last"):
        pose_filter.update_encoders(4.0, 123, -456)
    estimate = pose_filter.estimate()
    assert estimate.t_s == 5.0 and estimate.pose == start
    np.testing.assert_array_equal(estimate.cov, np.eye(3) * 1e-4)


def test_a_sample_implying_an_impossible_wheel_speed_is_rejected_and_counted() -> None:
    left, right = random_ticks(5, 200)
    skipped, corrupted = PoseFilter(CONFIG), PoseFilter(CONFIG)
    for k in range(left.size):
        t = 0.02 * k
        if k == 100:  # one injected frame: the left count jumps by 10^6 ticks
            assert corrupted.update_encoders(t, int(left[k]) + 10**6, int(right[k])) == skipped.pose
            continue
        expected = skipped.update_encoders(t, int(left[k]), int(right[k]))
        got = corrupted.update_encoders(t, int(left[k]), int(right[k]))
    assert corrupted.rejected_samples == 1 and skipped.rejected_samples == 0
    # not integrated: the same as a filter that never saw that frame
    assert got == expected
    assert np.array_equal(corrupted.cov, skipped.cov)
    assert abs(got.x_m) < 10.0


def test_counts_that_really_jumped_become_the_reference_after_three_samples() -> None:
    pose_filter = PoseFilter(CONFIG)
    pose_filter.update_encoders(0.0, 0, 0)
    for k in range(1, 4):  # the device restarted its counters at a far value
        pose_filter.update_encoders(0.02 * k, 5_000_000 + k, 5_000_000 + k)
    assert pose_filter.rejected_samples == 3
    pose = pose_filter.update_encoders(0.1, 5_000_000 + 10, 5_000_000 + 10)
    travel = 7 * (GEOMETRY.metres_per_tick_left + GEOMETRY.metres_per_tick_right) / 2
    assert pose.x_m == pytest.approx(travel, rel=1e-6)
    assert pose_filter.rejected_samples == 3
