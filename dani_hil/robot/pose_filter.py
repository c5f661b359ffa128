"""Pose filter (filterpy EKF over encoder odometry) and a pose history queried by time.

Why an EKF rather than a UKF: the motion model is smooth and only mildly nonlinear over one
encoder period (20 ms), its Jacobians are closed-form, and an EKF step costs about 10 us against
about 200 us for filterpy's UKF (DEPENDENCY-NOTES). Above all, the EKF propagates the mean through
the motion model itself, so with nothing else fused its mean *is* plain odometry (bit for bit,
tested); a UKF's mean is a weighted average of propagated sigma points and drifts away from it.

State: x, y, yaw of P (yaw continuous, see ``odometry``). Process noise, Borenstein-style, from the
wheel travel of each step: ``var(ds) = random_var_m2_per_m * |ds| + (systematic_m_per_m * ds)**2``
per wheel, mapped to the pose by the Jacobian of the step: no travel, no added uncertainty.

Time: ``t_s`` is any monotonic clock in seconds that the caller also uses for the readings. The
best one is the device's own: the driver's events carry ``device_time_us`` unwrapped past the u32
wrap, so pass ``event.device_time_us * 1e-6`` for ENCODERS and SONAR alike (host times mapped
through the time sync can step backwards by a little when the sync corrects itself; a sample older
than the newest raises LocalError). Every encoder step appends (t, mean, covariance) to a
``PoseHistory``; the mapper asks it for the pose at each reading's time (interpolated).

``filterpy`` (about 1.3 s to import) is imported when the first filter is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.angles import wrap_angle_closed_high
from dani_hil.errors import LocalError, PoseUnavailable
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import ORIGIN, Pose2D, step_pose, tick_delta

Mean = NDArray[np.float64]  # shape (3,) or (N, 3): x_m, y_m, yaw_rad
Covariance = NDArray[np.float64]  # shape (3, 3) or (N, 3, 3)


@dataclass(frozen=True)
class PoseEstimate:
    """Mean pose and its 3x3 covariance (order x, y, yaw) at time ``t_s``."""

    t_s: float
    pose: Pose2D
    cov: Covariance


class PoseHistory:
    """Time-ordered (t, mean, covariance) samples, at most ``capacity`` kept (oldest dropped).

    ``at(t)`` interpolates linearly between the two samples around each t (yaw along the shorter
    way round, covariance as the same convex combination, which stays positive semi-definite).
    """

    def __init__(self, capacity: int = 4096) -> None:
        if capacity < 2:
            raise LocalError(f"pose history capacity must be >= 2, got {capacity}")
        self.capacity = capacity
        # twice the capacity, so dropping the oldest is one block copy every `capacity` appends
        self._t = np.empty(2 * capacity, dtype=np.float64)
        self._mean = np.empty((2 * capacity, 3), dtype=np.float64)
        self._cov = np.empty((2 * capacity, 3, 3), dtype=np.float64)
        self._start = 0
        self._end = 0

    def __len__(self) -> int:
        return self._end - self._start

    @property
    def times_s(self) -> NDArray[np.float64]:
        return self._t[self._start : self._end]

    @property
    def means(self) -> Mean:
        return self._mean[self._start : self._end]

    @property
    def covs(self) -> Covariance:
        return self._cov[self._start : self._end]

    def span_s(self) -> tuple[float, float]:
        """Oldest and newest time held."""
        if not len(self):
            raise PoseUnavailable("pose history is empty")
        return float(self._t[self._start]), float(self._t[self._end - 1])

    def append(self, t_s: float, mean: ArrayLike, cov: ArrayLike) -> None:
        """Add a sample newer than every held one; a sample at the newest time replaces it."""
        if len(self) and t_s <= self._t[self._end - 1]:
            if t_s == self._t[self._end - 1]:
                self._end -= 1
            else:
                newest = self._t[self._end - 1]
                raise LocalError(f"pose history: time {t_s!r} s is older than newest {newest!r} s")
        if self._end == self._t.size:
            keep = self.capacity - 1
            lo = self._end - keep
            self._t[:keep] = self._t[lo : self._end]
            self._mean[:keep] = self._mean[lo : self._end]
            self._cov[:keep] = self._cov[lo : self._end]
            self._start, self._end = 0, keep
        elif len(self) == self.capacity:
            self._start += 1
        self._t[self._end] = t_s
        self._mean[self._end] = mean
        self._cov[self._end] = cov
        self._end += 1

    def at(self, t_s: ArrayLike, *, max_extrapolation_s: float = 0.0) -> tuple[Mean, Covariance]:
        """Mean(s) and covariance(s) at time(s) ``t_s`` (scalar -> (3,), (3, 3); array of N ->
        (N, 3), (N, 3, 3)). Times up to ``max_extrapolation_s`` after the newest sample are
        extrapolated at the last velocity (covariance held); anything else outside the held span
        raises ``PoseUnavailable``."""
        t = np.asarray(t_s, dtype=np.float64)
        scalar = t.ndim == 0
        t = np.atleast_1d(t)
        n = len(self)
        if n == 0:
            raise PoseUnavailable("pose history is empty")
        times = self.times_s
        oldest, newest = float(times[0]), float(times[-1])
        bad = (t < oldest) | (t > newest + max_extrapolation_s) | ~np.isfinite(t)
        if bad.any():
            first = float(t[bad][0])
            raise PoseUnavailable(
                f"no pose at t = {first!r} s: history covers {oldest!r} .. {newest!r} s"
            )
        means, covs = self.means, self.covs
        if n == 1:
            mean = np.broadcast_to(means[0], (t.size, 3)).copy()
            cov = np.broadcast_to(covs[0], (t.size, 3, 3)).copy()
        else:
            i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, n - 2)
            w = (t - times[i]) / (times[i + 1] - times[i])
            step = means[i + 1] - means[i]
            step[:, 2] = wrap_angle_closed_high(step[:, 2])
            mean = means[i] + w[:, None] * step
            wc = np.minimum(w, 1.0)[:, None, None]
            cov = (1.0 - wc) * covs[i] + wc * covs[i + 1]
        if scalar:
            return mean[0], cov[0]
        return mean, cov

    def estimate_at(self, t_s: float, *, max_extrapolation_s: float = 0.0) -> PoseEstimate:
        """``at`` for one time, as a PoseEstimate."""
        mean, cov = self.at(t_s, max_extrapolation_s=max_extrapolation_s)
        return PoseEstimate(float(t_s), Pose2D(*(float(v) for v in mean)), cov)


#: Ticks any sample may move beyond the plausible speed (counts are sampled, not interpolated).
QUANTISATION_TICKS = 4
#: Implausible samples in a row after which the counts are taken as the new reference.
REBASE_AFTER_REJECTED = 3


def _load_ekf() -> Any:
    from filterpy.kalman import ExtendedKalmanFilter  # slow import, deferred on purpose

    return ExtendedKalmanFilter


class PoseFilter:
    """EKF on encoder odometry: feed every ENCODERS sample, optionally fuse absolute poses.

    The first ``update_encoders`` call only sets the reference counts: the pose there is
    ``start`` (with ``start_cov``, zero by default).
    """

    def __init__(
        self,
        config: RobotConfig,
        *,
        start: Pose2D = ORIGIN,
        start_cov: ArrayLike | None = None,
        history_capacity: int = 4096,
        plausible_speed_factor: float = 4.0,
    ) -> None:
        self.config = config
        self.plausible_speed_factor = plausible_speed_factor
        self.rejected_samples = 0  # encoder samples implying an impossible wheel speed
        self._rejected_in_a_row = 0
        self.history = PoseHistory(history_capacity)
        # The mean is our exact-arc step and the prediction propagates P with filterpy's own
        # formula, here (filterpy, and the scipy.stats it imports, cost seconds of start-up and
        # tens of microseconds per sample); filterpy's EKF only for fuse_pose, loaded then.
        self._x = np.zeros((3, 1))
        self._P = np.zeros((3, 3))
        self._ekf: Any = None
        self._pose = start
        self._set_state(start, np.zeros((3, 3)) if start_cov is None else start_cov)
        self._ticks: tuple[int, int] | None = None
        self._t_s: float | None = None

    # -- state --------------------------------------------------------------------------
    @property
    def pose(self) -> Pose2D:
        return self._pose

    @property
    def cov(self) -> Covariance:
        return np.array(self._P, dtype=np.float64)

    @property
    def t_s(self) -> float | None:
        """Time of the newest encoder sample, None before the first."""
        return self._t_s

    def estimate(self) -> PoseEstimate:
        if self._t_s is None:
            raise PoseUnavailable("no encoder sample yet")
        return PoseEstimate(self._t_s, self._pose, self.cov)

    def reset(self, pose: Pose2D, cov: ArrayLike | None = None) -> None:
        """Set the pose (e.g. the start pose of a run); the tick reference is kept."""
        self._set_state(pose, np.zeros((3, 3)) if cov is None else cov)
        if self._t_s is not None:
            self.history.append(self._t_s, np.array(pose), self._P)

    def _set_state(self, pose: Pose2D, cov: ArrayLike) -> None:
        p = np.array(cov, dtype=np.float64)
        if p.shape != (3, 3):
            raise LocalError(f"pose covariance must be 3x3, got shape {p.shape}")
        self._pose = Pose2D(float(pose[0]), float(pose[1]), float(pose[2]))
        self._x = np.array(self._pose, dtype=np.float64).reshape(3, 1)
        self._P = p

    # -- encoder steps ------------------------------------------------------------------
    def update_encoders(self, t_s: float, left_ticks: int, right_ticks: int) -> Pose2D:
        """Advance by one cumulative (wrapping i32) encoder sample taken at ``t_s``. A sample
        implying a wheel speed beyond ``plausible_speed_factor`` x the configured limit is
        rejected (``rejected_samples``); three in a row become the new reference."""
        if self._ticks is None or self._t_s is None:
            self._ticks = (left_ticks, right_ticks)
            self._t_s = t_s
            self.history.append(t_s, np.array(self._pose), self._P)
            return self._pose
        if t_s < self._t_s:
            raise LocalError(
                f"encoder sample at {t_s!r} s is older than the last ({self._t_s!r} s)"
            )
        d_left = tick_delta(left_ticks, self._ticks[0])
        d_right = tick_delta(right_ticks, self._ticks[1])
        if not self._plausible(t_s - self._t_s, max(abs(d_left), abs(d_right))):
            self.rejected_samples += 1
            self._rejected_in_a_row += 1
            if self._rejected_in_a_row < REBASE_AFTER_REJECTED:
                return self._pose  # a corrupted frame: the next good sample counts from here
            # the counts really jumped (a device restarted its counters): count from them on
            self._ticks = (left_ticks, right_ticks)
            self._t_s = t_s
            self._rejected_in_a_row = 0
            return self._pose
        self._rejected_in_a_row = 0
        self._ticks = (left_ticks, right_ticks)
        self._t_s = t_s
        geometry = self.config.geometry
        self._predict(
            d_left * geometry.metres_per_tick_left, d_right * geometry.metres_per_tick_right
        )
        self.history.append(t_s, np.array(self._pose), self._P)
        return self._pose

    def _plausible(self, dt_s: float, most_ticks: int) -> bool:
        """A step of ``most_ticks`` (the larger wheel's) in ``dt_s`` is within
        ``plausible_speed_factor`` times the configured wheel speed limit (plus a few ticks of
        quantisation): a corrupted or injected frame that jumps 10^6 ticks is not travel."""
        limit_rad_s = self.plausible_speed_factor * self.config.limits.max_wheel_speed_rad_s
        ticks_per_rad = self.config.geometry.ticks_per_rev / (2.0 * math.pi)
        return most_ticks <= limit_rad_s * max(dt_s, 0.0) * ticks_per_rad + QUANTISATION_TICKS

    def _predict(self, ds_left: float, ds_right: float) -> None:
        before = self._pose
        after = step_pose(before, ds_left, ds_right, self.config.geometry.half_wheelbase_m)
        dx, dy = after.x_m - before.x_m, after.y_m - before.y_m
        # state Jacobian: the step's displacement turns with the heading
        F = np.array([[1.0, 0.0, -dy], [0.0, 1.0, dx], [0.0, 0.0, 1.0]])
        # wheel-travel Jacobian (midpoint form; the exact arc differs by O(dyaw^2) per step)
        two_b = 4.0 * self.config.geometry.half_wheelbase_m
        ds = 0.5 * (ds_left + ds_right)
        heading = before.yaw_rad + 0.5 * (after.yaw_rad - before.yaw_rad)
        c, s = math.cos(heading), math.sin(heading)
        k = ds / two_b
        G = np.array(
            [
                [0.5 * c + k * s, 0.5 * c - k * s],
                [0.5 * s - k * c, 0.5 * s + k * c],
                [-2.0 / two_b, 2.0 / two_b],
            ]
        )
        noise = self.config.odometry_noise
        var_l = noise.random_var_m2_per_m * abs(ds_left) + (noise.systematic_m_per_m * ds_left) ** 2
        var_r = (
            noise.random_var_m2_per_m * abs(ds_right) + (noise.systematic_m_per_m * ds_right) ** 2
        )
        Q = (G * np.array([var_l, var_r])) @ G.T
        self._x = np.array(after, dtype=np.float64).reshape(3, 1)
        self._P = np.dot(F, self._P).dot(F.T) + Q  # filterpy's EKF.predict, term for term
        self._pose = after

    # -- other measurements -------------------------------------------------------------
    def fuse_pose(self, measured: Pose2D, cov: ArrayLike) -> Pose2D:
        """Fuse an absolute pose measurement (x, y, yaw with 3x3 covariance) at the newest
        sample's time; the yaw residual is taken the shorter way round."""
        if self._t_s is None:
            raise PoseUnavailable("fuse_pose before the first encoder sample")
        R = np.array(cov, dtype=np.float64)
        if R.shape != (3, 3):
            raise LocalError(f"measurement covariance must be 3x3, got shape {R.shape}")
        z = np.array(measured, dtype=np.float64).reshape(3, 1)

        def residual(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
            r = a - b
            r[2, 0] = float(wrap_angle_closed_high(r[2, 0]))
            return r

        if self._ekf is None:
            self._ekf = _load_ekf()(dim_x=3, dim_z=3)
        self._ekf.x, self._ekf.P = self._x, self._P
        self._ekf.update(z, lambda _x: np.eye(3), lambda x: x, R=R, residual=residual)
        self._x, self._P = self._ekf.x, self._ekf.P
        x = self._x.ravel()
        self._pose = Pose2D(float(x[0]), float(x[1]), float(x[2]))
        self.history.append(self._t_s, np.array(self._pose), self._P)
        return self._pose
