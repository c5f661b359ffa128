"""Differential-drive odometry from cumulative encoder ticks (pure functions, numpy).

Conventions: the pose is of the reference point P (centre of the wheel axis) in the world frame,
x forward at yaw 0, y to the left, yaw counter-clockwise. Yaw is kept continuous (not wrapped), so
it can be differenced and interpolated; ``dani_hil.angles.wrap_angle_closed_high`` maps it
into (-pi, pi].

Per encoder step (replacing the paper's unusable Eq. 1, see SEED-NOTES §3):
``ds_L = 2 pi r_L dticks_L / ticks_per_rev`` (same for R), ``ds = (ds_R + ds_L) / 2``,
``dyaw = (ds_R - ds_L) / (2 l)``. Exact arc integration: with constant wheel speeds over the step
P moves along a circular arc whose chord has length ``ds * sinc(dyaw / 2)`` and direction
``yaw + dyaw / 2``; ``sinc(u) = sin(u) / u`` is evaluated by its series near 0, so a straight step
(dyaw = 0) needs no special case. A pivot about one wheel (the paper's Eq. 3, ``ds_L = 0``) gives
the exact circle of radius l about that wheel.

Encoder counts are i32 on the wire and wrap: differences are taken modulo 2**32 and read as signed
(correct as long as a wheel moves less than 2**31 ticks between two samples).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.robot.config import Geometry

TICK_MODULUS = 1 << 32
_HALF_MODULUS = 1 << 31
# Below this |u|, sin(u)/u = 1 - u^2/6 + u^4/120 to within 1e-20.
_SINC_SERIES_BELOW = 1e-3


class Pose2D(NamedTuple):
    """Pose of the reference point P: position in metres, continuous yaw in radians."""

    x_m: float
    y_m: float
    yaw_rad: float


ORIGIN = Pose2D(0.0, 0.0, 0.0)


def tick_delta(new_ticks: int, old_ticks: int) -> int:
    """Signed change between two wrapping i32 (or u32) encoder counts."""
    return ((new_ticks - old_ticks + _HALF_MODULUS) % TICK_MODULUS) - _HALF_MODULUS


def tick_deltas(ticks: ArrayLike) -> NDArray[np.int64]:
    """Signed changes between consecutive samples of a wrapping count series (length N-1)."""
    t = np.asarray(ticks, dtype=np.int64)
    out: NDArray[np.int64] = ((np.diff(t) + _HALF_MODULUS) % TICK_MODULUS) - _HALF_MODULUS
    return out


def unwrap_ticks(ticks: ArrayLike) -> NDArray[np.int64]:
    """A wrapping count series as continuous int64 counts, starting at the first sample."""
    t = np.asarray(ticks, dtype=np.int64)
    if t.ndim != 1:
        raise ValueError(f"ticks must be 1-D, got shape {t.shape}")
    if t.size == 0:
        return t.copy()
    out = np.empty_like(t)
    out[0] = t[0]
    np.cumsum(tick_deltas(t), out=out[1:])
    out[1:] += t[0]
    return out


def wheel_travel_m(
    delta_left_ticks: ArrayLike, delta_right_ticks: ArrayLike, geometry: Geometry
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Distance rolled by each wheel for the given tick changes (vectorised)."""
    ds_left = np.asarray(delta_left_ticks, dtype=np.float64) * geometry.metres_per_tick_left
    ds_right = np.asarray(delta_right_ticks, dtype=np.float64) * geometry.metres_per_tick_right
    return ds_left, ds_right


def _sinc_half(dyaw: float) -> float:
    u = 0.5 * dyaw
    if abs(u) < _SINC_SERIES_BELOW:
        u2 = u * u
        return 1.0 - u2 / 6.0 + u2 * u2 / 120.0
    return math.sin(u) / u


def _sinc_half_array(dyaw: NDArray[np.float64]) -> NDArray[np.float64]:
    u = 0.5 * dyaw
    u2 = u * u
    small = np.abs(u) < _SINC_SERIES_BELOW
    safe_u = np.where(small, 1.0, u)
    return np.where(small, 1.0 - u2 / 6.0 + u2 * u2 / 120.0, np.sin(safe_u) / safe_u)


class WheelGeometry(Protocol):
    """The drive's geometry the kinematics need (``Geometry`` and ``RobotConfig`` have it)."""

    @property
    def wheel_radius_left_m(self) -> float: ...
    @property
    def wheel_radius_right_m(self) -> float: ...
    @property
    def half_wheelbase_m(self) -> float: ...


def wheel_speeds(geometry: WheelGeometry, v_m_s: float, omega_rad_s: float) -> tuple[float, float]:
    """(left, right) wheel angular velocities in rad/s for body speed v and turn rate omega
    (the inverse kinematics): v = (r_R w_R + r_L w_L) / 2, omega = (r_R w_R - r_L w_L) / (2 l)."""
    left = (v_m_s - omega_rad_s * geometry.half_wheelbase_m) / geometry.wheel_radius_left_m
    right = (v_m_s + omega_rad_s * geometry.half_wheelbase_m) / geometry.wheel_radius_right_m
    return left, right


def step_pose(pose: Pose2D, ds_left_m: float, ds_right_m: float, half_wheelbase_m: float) -> Pose2D:
    """One exact-arc step from ``pose`` for the given wheel travels (scalar, fast)."""
    ds = 0.5 * (ds_right_m + ds_left_m)
    dyaw = (ds_right_m - ds_left_m) / (2.0 * half_wheelbase_m)
    chord = ds * _sinc_half(dyaw)
    heading = pose.yaw_rad + 0.5 * dyaw
    return Pose2D(
        pose.x_m + chord * math.cos(heading),
        pose.y_m + chord * math.sin(heading),
        pose.yaw_rad + dyaw,
    )


def integrate_travel(
    ds_left_m: ArrayLike,
    ds_right_m: ArrayLike,
    half_wheelbase_m: float,
    start: Pose2D = ORIGIN,
) -> NDArray[np.float64]:
    """Poses after each of N steps of wheel travel, as an (N + 1, 3) array [x, y, yaw] whose
    first row is ``start`` (vectorised exact-arc integration)."""
    dl = np.asarray(ds_left_m, dtype=np.float64)
    dr = np.asarray(ds_right_m, dtype=np.float64)
    if dl.shape != dr.shape or dl.ndim != 1:
        raise ValueError(f"wheel travels must be 1-D of equal length, got {dl.shape}, {dr.shape}")
    ds = 0.5 * (dr + dl)
    dyaw = (dr - dl) / (2.0 * half_wheelbase_m)
    out = np.empty((dl.size + 1, 3), dtype=np.float64)
    out[0] = start
    yaw = out[:, 2]
    np.cumsum(dyaw, out=yaw[1:])
    yaw[1:] += start.yaw_rad
    chord = ds * _sinc_half_array(dyaw)
    heading = yaw[:-1] + 0.5 * dyaw
    np.cumsum(chord * np.cos(heading), out=out[1:, 0])
    np.cumsum(chord * np.sin(heading), out=out[1:, 1])
    out[1:, 0] += start.x_m
    out[1:, 1] += start.y_m
    return out


def poses_from_ticks(
    left_ticks: ArrayLike,
    right_ticks: ArrayLike,
    geometry: Geometry,
    start: Pose2D = ORIGIN,
) -> NDArray[np.float64]:
    """Pose at each of N cumulative (wrapping i32) encoder samples, as an (N, 3) array; the first
    sample is at ``start``."""
    left = np.asarray(left_ticks, dtype=np.int64)
    right = np.asarray(right_ticks, dtype=np.int64)
    if left.shape != right.shape or left.ndim != 1 or left.size == 0:
        raise ValueError(f"tick series must be 1-D, non-empty, equal length: {left.shape}")
    ds_left, ds_right = wheel_travel_m(tick_deltas(left), tick_deltas(right), geometry)
    return integrate_travel(ds_left, ds_right, geometry.half_wheelbase_m, start)
