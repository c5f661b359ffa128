"""UMBmark on a live robot: n square runs each way, return errors, turn errors.

Return errors come from the simulator's true pose when the device sends TRUTH_POSE (the robot is
also put back on its start pose between runs, as a person would do by hand), otherwise from a
callback that asks the user where the robot stopped. Turn errors (true heading change of each
90 deg turn minus the odometry's) need the true pose; without it the UMBmark angle alpha, the
per-turn error it estimates, stands in.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dani_hil.calibration.driving import (
    DeviceStopped,
    MoveEnd,
    StopRequest,
    arm,
    drive_moves,
    return_to_pose,
    truth_pose,
)
from dani_hil.driver import Robot
from dani_hil.errors import DaniHilError, LinkTimeout
from dani_hil.protocol.messages import StatusFlag
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import Pose2D
from dani_hil.robot.umbmark import (
    DEFAULT_DRIVE,
    Direction,
    DriveParams,
    UmbmarkResult,
    return_error,
    square_path_moves,
    turn_errors_rad,
    umbmark,
)

log = logging.getLogger(__name__)
FAILSAFE_RETRIES = 3

# (direction, run number from 1, the odometry's stop position in the start frame) -> the true
# stop position in the start frame (x forward, y left), measured by the user.
AskStopPosition = Callable[[Direction, int, tuple[float, float]], tuple[float, float]]
# (direction, run number from 1): place the robot on the start mark before the run.
PrepareRun = Callable[[Direction, int], None]
# (what is going on, squares done, squares in total)
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class SquareRun:
    direction: Direction
    return_error_m: tuple[float, float]
    turn_errors_rad: tuple[float, ...] | None  # None without a true pose


@dataclass(frozen=True)
class UmbmarkRuns:
    """One UMBmark experiment: the runs, the analysis and the per-turn error in degrees."""

    runs: tuple[SquareRun, ...]
    result: UmbmarkResult
    turn_error_deg: float
    turn_error_measured: bool  # True: from the true pose; False: |alpha| stands in

    def summary(self) -> dict[str, Any]:
        return {
            "e_max_syst_m": self.result.e_max_syst_m,
            "turn_error_deg": self.turn_error_deg,
            "turn_error_measured": self.turn_error_measured,
            "alpha_deg": math.degrees(self.result.alpha_rad),
            "beta_deg": math.degrees(self.result.beta_rad),
            "e_d": self.result.e_d,
            "e_b": self.result.e_b,
            "e_d_first_order": self.result.e_d_first_order,
            "e_b_first_order": self.result.e_b_first_order,
            "return_errors_m": {
                direction: [list(r.return_error_m) for r in self.runs if r.direction == direction]
                for direction in ("cw", "ccw")
            },
        }


def _local(start: Pose2D, end: Pose2D) -> tuple[float, float]:
    c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
    dx, dy = end.x_m - start.x_m, end.y_m - start.y_m
    return c * dx + s * dy, -s * dx + c * dy


def _run_errors(
    ends: list[MoveEnd],
) -> tuple[tuple[float, float], tuple[float, ...]] | None:
    first, last = ends[0], ends[-1]
    if first.truth is None or last.truth is None or any(e.truth is None for e in ends):
        return None
    error = return_error(first.truth, last.truth, first.odometry, last.odometry)
    # turn k is move 2k + 1: from ends[2k + 1] to ends[2k + 2]
    true_yaw = np.array([e.truth.yaw_rad for e in ends if e.truth is not None])
    odo_yaw = np.array([e.odometry.yaw_rad for e in ends])
    turns = turn_errors_rad(true_yaw[1::2], true_yaw[2::2], odo_yaw[1::2], odo_yaw[2::2])
    return error, tuple(float(t) for t in turns)


def _drive_square(
    robot: Robot,
    config: RobotConfig,
    side_m: float,
    direction: Direction,
    number: int,
    index: int,
    start_truth: Pose2D | None,
    prepare_run: PrepareRun | None,
    params: DriveParams,
    stop: StopRequest | None,
) -> list[MoveEnd]:
    """One square; a run the failsafe cut short or the link stalled (the host or the device was
    late, e.g. on a loaded machine under a high real-time factor) is driven again after
    re-arming, up to FAILSAFE_RETRIES times."""
    for attempt in range(FAILSAFE_RETRIES + 1):
        try:
            if start_truth is not None:
                if index or attempt:
                    return_to_pose(robot, start_truth, config, stop=stop)
            elif prepare_run is not None:
                prepare_run(direction, number)
            moves = square_path_moves(config.geometry, side_m, direction)
            return drive_moves(robot, moves, config, params=params, stop=stop)
        except (DeviceStopped, LinkTimeout) as exc:
            stopped_for_good = isinstance(exc, DeviceStopped) and exc.flags & ~StatusFlag.FAILSAFE
            if stopped_for_good or attempt == FAILSAFE_RETRIES:
                raise
            log.warning("%s run %d: %s; re-arming, driving it again", direction, number, exc)
            with contextlib.suppress(DaniHilError):
                robot.set_wheel_speeds(0.0, 0.0)
            arm(robot)
    raise AssertionError("unreachable")


def run_umbmark(
    robot: Robot,
    config: RobotConfig,
    *,
    side_m: float,
    runs: int,
    ask_stop_position: AskStopPosition | None = None,
    prepare_run: PrepareRun | None = None,
    progress: Progress | None = None,
    squares_done: int = 0,
    squares_total: int | None = None,
    params: DriveParams = DEFAULT_DRIVE,
    stop: StopRequest | None = None,
) -> UmbmarkRuns:
    """Drive ``runs`` cw and ``runs`` ccw squares of ``side_m`` with ``config`` (alternating, so
    a person moves the robot less) and analyse them. The caller holds ``robot.controlling()``
    and has armed the robot; once ``stop`` is requested this raises Interrupted."""
    if runs < 1:
        raise ValueError("need at least one run each way")
    total = squares_total if squares_total is not None else 2 * runs
    start_truth = truth_pose(robot)
    done: list[SquareRun] = []
    order: list[tuple[Direction, int]] = []
    for k in range(runs):
        order += [("cw", k + 1), ("ccw", k + 1)]
    for index, (direction, number) in enumerate(order):
        if progress is not None:
            progress(f"{direction} square {number}/{runs}", squares_done + index, total)
        ends = _drive_square(
            robot, config, side_m, direction, number, index, start_truth, prepare_run, params, stop
        )
        measured = _run_errors(ends)
        if measured is not None:
            error, turns = measured
            done.append(SquareRun(direction, error, turns))
            continue
        if ask_stop_position is None:
            raise ValueError("no true pose from the device and no way to ask for the stop position")
        odo_stop = _local(ends[0].odometry, ends[-1].odometry)
        true_stop = ask_stop_position(direction, number, odo_stop)
        error = (true_stop[0] - odo_stop[0], true_stop[1] - odo_stop[1])
        done.append(SquareRun(direction, error, None))
    if progress is not None:
        progress("analysing", squares_done + len(order), total)
    cw = [r.return_error_m for r in done if r.direction == "cw"]
    ccw = [r.return_error_m for r in done if r.direction == "ccw"]
    result = umbmark(cw, ccw, side_m, config.geometry.half_wheelbase_m)
    all_turns = [t for r in done if r.turn_errors_rad is not None for t in r.turn_errors_rad]
    if all_turns:
        turn_error_deg = math.degrees(float(np.mean(np.abs(all_turns))))
    else:
        turn_error_deg = abs(math.degrees(result.alpha_rad))
    return UmbmarkRuns(tuple(done), result, turn_error_deg, bool(all_turns))
