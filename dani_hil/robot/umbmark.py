"""UMBmark odometry calibration (Borenstein & Feng 1996), pure math and a sans-I/O square driver.

The experiment: drive a square of side L by encoder counts, n times clockwise (cw) and n times
counter-clockwise (ccw), and note each run's return-position error
``eps = (x, y)_true - (x, y)_odometry`` at the end. Frame: the run's start pose, x along the first
leg, y to its left; ccw runs turn left, cw runs turn right (``square_path_moves``).

Two systematic errors dominate a differential drive: type A, an effective wheelbase different
from the nominal one (every 90 deg turn comes out as 90 - alpha), and type B, unequal wheel
diameters (every straight leg curves by beta). To first order (our derivation for this frame
agrees with the paper's Eq. 8-9)::

    eps_cw  = -2 L (beta + alpha) * (1, 1)
    eps_ccw = +2 L (beta - alpha) * (1, -1)

so, with the centres of gravity of the n errors of each direction,
``alpha = (x_cw + x_ccw) / (-4 L) = (y_cw - y_ccw) / (-4 L)`` and
``beta = (x_cw - x_ccw) / (-4 L) = (y_cw + y_ccw) / (-4 L)`` (we average both estimates).
Then ``E_b = (pi/2) / (pi/2 - alpha)`` (effective wheelbase = E_b * nominal), the leg's radius
of curvature ``R = (L/2) / sin(beta/2)`` and the diameter ratio ``E_d = D_R / D_L = (R + l) /
(R - l)`` (l the effective half wheelbase). The corrected radii keep the ratio E_d (relative to
the radii the runs were driven with) and the mean radius. The paper's measure of odometric
accuracy: ``E_max,syst = max(|cg_cw|, |cg_ccw|)``.

Those equations are first order in alpha and beta. At a 4 deg turn error (the paper's 86 deg) the
correction they give leaves about 3 % of E_max,syst behind (alpha comes out ~0.1 deg too large):
enough to cap the improvement near 30x before any random error. So ``umbmark`` takes their
E_d, E_b only as the starting point and solves the same model exactly: the square driven with
the runs' geometry on a robot whose true geometry is (E_d, E_b) relative to it, integrated
exactly (``square_return_error``), fitted to the two centres of gravity by Gauss-Newton.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dani_hil.angles import wrap_angle_closed_high
from dani_hil.errors import LocalError
from dani_hil.robot.config import Geometry, RobotConfig
from dani_hil.robot.odometry import Pose2D, step_pose

Direction = Literal["cw", "ccw"]


# -- the math ----------------------------------------------------------------------------
@dataclass(frozen=True)
class UmbmarkResult:
    """Everything UMBmark derives from one set of cw and ccw runs (SI units, angles in rad)."""

    side_m: float
    runs: int
    cg_cw_m: tuple[float, float]
    cg_ccw_m: tuple[float, float]
    e_max_syst_m: float
    alpha_rad: float  # type A: each 90 deg turn comes out as 90 deg - alpha
    beta_rad: float  # type B: each straight leg curves by beta (positive: to the left)
    e_d: float  # D_R / D_L, relative to the radii the runs used (exact model fit)
    e_b: float  # effective / nominal wheelbase (exact model fit)
    e_d_first_order: float  # the paper's closed-form E_d (the fit's starting point)
    e_b_first_order: float  # the paper's closed-form E_b


def _as_errors(errors: ArrayLike, name: str) -> NDArray[np.float64]:
    e = np.asarray(errors, dtype=np.float64)
    if e.ndim != 2 or e.shape[1] != 2 or e.shape[0] == 0:
        raise LocalError(f"{name}: need n >= 1 return errors as (x, y) pairs, got shape {e.shape}")
    if not np.all(np.isfinite(e)):
        raise LocalError(f"{name}: return errors must be finite")
    return e


def e_max_syst(errors_cw: ArrayLike, errors_ccw: ArrayLike) -> float:
    """The larger distance of the two centres of gravity from the origin (m)."""
    cw = _as_errors(errors_cw, "cw").mean(axis=0)
    ccw = _as_errors(errors_ccw, "ccw").mean(axis=0)
    return float(max(math.hypot(*cw), math.hypot(*ccw)))


def umbmark(
    errors_cw: ArrayLike, errors_ccw: ArrayLike, side_m: float, half_wheelbase_m: float
) -> UmbmarkResult:
    """UMBmark from the return errors (m) of the cw and ccw runs on a square of ``side_m``;
    ``half_wheelbase_m`` is the half wheelbase the runs were driven with."""
    if side_m <= 0 or half_wheelbase_m <= 0:
        raise LocalError(f"side ({side_m!r} m) and half wheelbase must be > 0")
    cw_all = _as_errors(errors_cw, "cw")
    ccw_all = _as_errors(errors_ccw, "ccw")
    (x_cw, y_cw), (x_ccw, y_ccw) = cw_all.mean(axis=0), ccw_all.mean(axis=0)
    four_l = -4.0 * side_m
    alpha = 0.5 * ((x_cw + x_ccw) / four_l + (y_cw - y_ccw) / four_l)
    beta = 0.5 * ((x_cw - x_ccw) / four_l + (y_cw + y_ccw) / four_l)
    if not abs(alpha) < math.pi / 4 or not abs(beta) < math.pi / 2:
        raise LocalError(
            f"UMBmark: error angles alpha {math.degrees(alpha):.1f} deg, beta "
            f"{math.degrees(beta):.1f} deg are too large for a systematic error (check the runs)"
        )
    e_b_linear = (math.pi / 2) / (math.pi / 2 - alpha)
    half_b = e_b_linear * half_wheelbase_m
    lever = half_b * math.sin(beta / 2)
    e_d_linear = (side_m / 2 + lever) / (side_m / 2 - lever)
    e_d, e_b = _fit_exact(
        (float(x_cw), float(y_cw), float(x_ccw), float(y_ccw)),
        side_m,
        half_wheelbase_m,
        (e_d_linear, e_b_linear),
    )
    return UmbmarkResult(
        side_m=side_m,
        runs=min(len(cw_all), len(ccw_all)),
        cg_cw_m=(float(x_cw), float(y_cw)),
        cg_ccw_m=(float(x_ccw), float(y_ccw)),
        e_max_syst_m=float(max(math.hypot(x_cw, y_cw), math.hypot(x_ccw, y_ccw))),
        alpha_rad=float(alpha),
        beta_rad=float(beta),
        e_d=e_d,
        e_b=e_b,
        e_d_first_order=float(e_d_linear),
        e_b_first_order=float(e_b_linear),
    )


def square_return_error(
    side_m: float, half_wheelbase_m: float, e_d: float, e_b: float, direction: Direction
) -> tuple[float, float]:
    """The return error (true minus odometry, start frame) of one square driven exactly by the
    odometry of a geometry with ``half_wheelbase_m``, on a robot whose wheel-diameter ratio is
    ``e_d`` times and wheelbase ``e_b`` times that geometry's (mean radius the same). The
    odometry closes the square, so the error is where the true robot ends."""
    scale_l, scale_r = 2.0 / (1.0 + e_d), 2.0 * e_d / (1.0 + e_d)  # true / odometry travel
    half_b = e_b * half_wheelbase_m
    arc_m = half_wheelbase_m * (math.pi / 2 if direction == "ccw" else -math.pi / 2)
    pose = Pose2D(0.0, 0.0, 0.0)
    for _ in range(4):
        pose = step_pose(pose, side_m * scale_l, side_m * scale_r, half_b)
        pose = step_pose(pose, -arc_m * scale_l, arc_m * scale_r, half_b)
    return pose.x_m, pose.y_m


def _model(
    params: NDArray[np.float64], side_m: float, half_wheelbase_m: float
) -> NDArray[np.float64]:
    e_d, e_b = float(params[0]), float(params[1])
    return np.array(
        square_return_error(side_m, half_wheelbase_m, e_d, e_b, "cw")
        + square_return_error(side_m, half_wheelbase_m, e_d, e_b, "ccw")
    )


def _fit_exact(
    measured: tuple[float, float, float, float],
    side_m: float,
    half_wheelbase_m: float,
    start: tuple[float, float],
    iterations: int = 20,
) -> tuple[float, float]:
    """(E_d, E_b) whose exact square errors best match (least squares) the measured centres of
    gravity (cw x, y, ccw x, y); Gauss-Newton with a numerical Jacobian from ``start``."""
    target = np.asarray(measured)
    params = np.asarray(start, dtype=np.float64)
    step_size = 1e-7
    for _ in range(iterations):
        residual = _model(params, side_m, half_wheelbase_m) - target
        jacobian = np.empty((4, 2))
        for k in range(2):
            probe = params.copy()
            probe[k] += step_size
            jacobian[:, k] = (
                _model(probe, side_m, half_wheelbase_m) - target - residual
            ) / step_size
        delta = np.linalg.lstsq(jacobian, -residual, rcond=None)[0]
        params = params + delta
        if not np.all(np.isfinite(params)) or params[0] <= 0 or params[1] <= 0:
            raise LocalError("UMBmark: the exact error model does not fit the runs (check them)")
        if float(np.max(np.abs(delta))) < 1e-13:
            break
    return float(params[0]), float(params[1])


def corrected_geometry(geometry: Geometry, result: UmbmarkResult) -> Geometry:
    """The geometry that removes the measured errors: radii in the ratio E_d (times the ratio
    the runs used), same mean radius; half wheelbase times E_b."""
    left = geometry.wheel_radius_left_m * 2.0 / (result.e_d + 1.0)
    right = geometry.wheel_radius_right_m * 2.0 * result.e_d / (result.e_d + 1.0)
    keep_mean = (geometry.wheel_radius_left_m + geometry.wheel_radius_right_m) / (left + right)
    return dataclasses.replace(
        geometry,
        wheel_radius_left_m=left * keep_mean,
        wheel_radius_right_m=right * keep_mean,
        half_wheelbase_m=geometry.half_wheelbase_m * result.e_b,
    )


def corrected_config(config: RobotConfig, result: UmbmarkResult) -> RobotConfig:
    """``config`` with ``corrected_geometry`` (everything else unchanged)."""
    return dataclasses.replace(config, geometry=corrected_geometry(config.geometry, result))


def return_error(
    true_start: Pose2D, true_end: Pose2D, odo_start: Pose2D, odo_end: Pose2D
) -> tuple[float, float]:
    """A run's return error (true minus odometry end position), each expressed in its own start
    frame (so the truth may be in a scene frame and odometry in its own)."""

    def local(start: Pose2D, end: Pose2D) -> NDArray[np.float64]:
        c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
        dx, dy = end.x_m - start.x_m, end.y_m - start.y_m
        return np.array([c * dx + s * dy, -s * dx + c * dy])

    e = local(true_start, true_end) - local(odo_start, odo_end)
    return float(e[0]), float(e[1])


def turn_errors_rad(
    true_yaw_before: ArrayLike,
    true_yaw_after: ArrayLike,
    odo_yaw_before: ArrayLike,
    odo_yaw_after: ArrayLike,
) -> NDArray[np.float64]:
    """Per turn: true heading change minus the odometry's (what a turn driven by encoder counts
    to 90 deg really turns, minus 90 deg)."""
    true_turn: NDArray[np.float64] = wrap_angle_closed_high(
        np.asarray(true_yaw_after) - np.asarray(true_yaw_before)
    )
    odo_turn: NDArray[np.float64] = wrap_angle_closed_high(
        np.asarray(odo_yaw_after) - np.asarray(odo_yaw_before)
    )
    return wrap_angle_closed_high(true_turn - odo_turn)


# -- the square path, by encoder counts ----------------------------------------------------
@dataclass(frozen=True)
class WheelMove:
    """One leg of a path: signed tick changes for each wheel."""

    kind: Literal["straight", "turn"]
    left_ticks: int
    right_ticks: int


def straight_ticks(geometry: Geometry, distance_m: float) -> tuple[int, int]:
    """Tick changes that roll each wheel ``distance_m`` (per-wheel radius)."""
    return (
        round(distance_m / geometry.metres_per_tick_left),
        round(distance_m / geometry.metres_per_tick_right),
    )


def turn_ticks(geometry: Geometry, angle_rad: float) -> tuple[int, int]:
    """Tick changes for a turn on the spot by ``angle_rad`` (positive: counter-clockwise)."""
    arc_m = geometry.half_wheelbase_m * angle_rad
    return (
        -round(arc_m / geometry.metres_per_tick_left),
        round(arc_m / geometry.metres_per_tick_right),
    )


def square_path_moves(geometry: Geometry, side_m: float, direction: Direction) -> list[WheelMove]:
    """Four (straight ``side_m``, turn 90 deg) pairs; ccw turns left, cw turns right."""
    if side_m <= 0:
        raise LocalError(f"square side must be > 0, got {side_m!r} m")
    if direction not in ("cw", "ccw"):
        raise LocalError(f"direction must be 'cw' or 'ccw', got {direction!r}")
    sign = 1.0 if direction == "ccw" else -1.0
    straight = WheelMove("straight", *straight_ticks(geometry, side_m))
    turn = WheelMove("turn", *turn_ticks(geometry, sign * math.pi / 2))
    return [straight, turn] * 4


@dataclass(frozen=True)
class DriveParams:
    """How moves are driven: wheel speeds (rad/s), the ramp down before the target, the stop
    tolerance and how many still encoder samples count as stopped."""

    cruise_wheel_speed_rad_s: float = 4.0
    min_wheel_speed_rad_s: float = 0.3
    slow_down_ticks: int = 60
    tolerance_ticks: int = 3
    sync_gain: float = 4.0
    settle_samples: int = 5
    #: Each overshoot of a move's target scales its top and bottom speeds by this (down to
    #: ``crawl_wheel_speed_rad_s``): a host or link whose commands arrive late (a loaded host
    #: at a high real-time factor, a slow Modbus poll) would otherwise overshoot, drive back
    #: at full speed and overshoot again forever.
    overshoot_speed_factor: float = 0.5
    crawl_wheel_speed_rad_s: float = 0.05


DEFAULT_DRIVE = DriveParams()


@dataclass(frozen=True)
class DriveStep:
    """What to do after one encoder sample: the wheel speeds to command, the index of a move that
    has just been completed (robot stopped, before the next starts), and whether all are done."""

    left_rad_s: float
    right_rad_s: float
    finished_move: int | None
    done: bool


class MoveExecutor:
    """Drives a list of WheelMove by encoder counts, one encoder sample at a time (sans I/O).

    Each move is relative to the counts where the robot stopped after the previous one. Both
    wheels follow one speed profile scaled by their share of the move, and the wheel that is ahead
    in progress is slowed (``sync_gain``), so straights stay straight and turns stay on the spot.
    A move ends when both wheels are within ``tolerance_ticks`` of their target and the counts
    have not changed for ``settle_samples`` samples. Every overshoot (the leading wheel's
    remaining count changes sign) slows the rest of the move, so it converges whatever the delay.
    """

    def __init__(
        self,
        moves: Sequence[WheelMove],
        geometry: Geometry,
        max_wheel_speed_rad_s: float,
        params: DriveParams = DEFAULT_DRIVE,
    ) -> None:
        if not moves:
            raise LocalError("no moves to drive")
        self.moves = list(moves)
        self.geometry = geometry
        self.params = params
        self._cruise = min(params.cruise_wheel_speed_rad_s, max_wheel_speed_rad_s)
        self._min = min(params.min_wheel_speed_rad_s, self._cruise)
        self._index = 0
        self._origin: tuple[int, int] | None = None
        self._last: tuple[int, int] | None = None
        self._still = 0
        self._speed_scale = 1.0  # of this move's speeds, after its overshoots
        self._side = 0  # which side of the target the leading wheel is on: 1 short, -1 past

    @property
    def move_index(self) -> int:
        return self._index

    @property
    def done(self) -> bool:
        return self._index >= len(self.moves)

    def on_encoders(self, left_ticks: int, right_ticks: int) -> DriveStep:
        """Next command, given cumulative (already unwrapped) encoder counts."""
        if self.done:
            return DriveStep(0.0, 0.0, None, True)
        now = (left_ticks, right_ticks)
        self._still = self._still + 1 if now == self._last else 0
        self._last = now
        if self._origin is None:
            self._origin = now
        move = self.moves[self._index]
        rem_l = move.left_ticks - (left_ticks - self._origin[0])
        rem_r = move.right_ticks - (right_ticks - self._origin[1])
        tol = self.params.tolerance_ticks
        self._note_overshoot(move, rem_l, rem_r)
        if abs(rem_l) <= tol and abs(rem_r) <= tol:
            if self._still >= self.params.settle_samples:
                finished = self._index
                self._index += 1
                self._origin = now
                self._still = 0
                self._speed_scale, self._side = 1.0, 0
                return DriveStep(0.0, 0.0, finished, self.done)
            return DriveStep(0.0, 0.0, None, False)
        left, right = self._speeds(move, rem_l, rem_r)
        return DriveStep(left, right, None, False)

    def _note_overshoot(self, move: WheelMove, rem_l: int, rem_r: int) -> None:
        p = self.params
        lead_left = abs(move.left_ticks) >= abs(move.right_ticks)
        remaining, target = (rem_l, move.left_ticks) if lead_left else (rem_r, move.right_ticks)
        if abs(remaining) <= p.tolerance_ticks or target == 0:
            return
        side = 1 if (remaining > 0) == (target > 0) else -1
        if self._side and side != self._side:
            floor = min(1.0, p.crawl_wheel_speed_rad_s / self._cruise)
            self._speed_scale = max(floor, self._speed_scale * p.overshoot_speed_factor)
        self._side = side

    def _speeds(self, move: WheelMove, rem_l: int, rem_r: int) -> tuple[float, float]:
        p = self.params
        span = max(abs(move.left_ticks), abs(move.right_ticks), 1)
        rem = max(abs(rem_l), abs(rem_r))
        top = self._cruise * self._speed_scale
        bottom = min(self._min, top)
        base = max(bottom, top * min(1.0, rem / p.slow_down_ticks))
        frac_l = 1.0 - rem_l / move.left_ticks if move.left_ticks else 1.0
        frac_r = 1.0 - rem_r / move.right_ticks if move.right_ticks else 1.0
        lead = frac_l - frac_r  # > 0: the left wheel is ahead
        out = []
        for remaining, target, trim in (
            (rem_l, move.left_ticks, -lead),
            (rem_r, move.right_ticks, lead),
        ):
            if abs(remaining) <= p.tolerance_ticks:
                out.append(0.0)
                continue
            share = max(abs(target) / span, 0.05)
            factor = min(1.5, max(0.2, 1.0 + p.sync_gain * trim))
            speed = max(bottom, base * share * factor)
            out.append(math.copysign(min(speed, top), remaining))
        return out[0], out[1]
