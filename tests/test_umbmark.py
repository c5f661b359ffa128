"""UMBmark math on hand-made errors, and end to end on a small kinematic robot with wrong
radii and wheelbase driven by the square-path executor."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pytest

from dani_hil.errors import LocalError
from dani_hil.robot.config import Geometry, RobotConfig
from dani_hil.robot.odometry import ORIGIN, Pose2D, poses_from_ticks, step_pose
from dani_hil.robot.umbmark import (
    MoveExecutor,
    corrected_config,
    corrected_geometry,
    e_max_syst,
    return_error,
    square_path_moves,
    square_return_error,
    straight_ticks,
    turn_errors_rad,
    turn_ticks,
    umbmark,
)

NOMINAL = RobotConfig()  # the paper's geometry: r = 0.116 m, l = 0.1778 m, 1440 ticks
DT_S = 0.02  # one encoder sample, 50 Hz


@dataclass
class KinematicRobot:
    """Ideal wheel-speed tracking, true radii and wheelbase, quantised encoders, seeded slip."""

    truth: Geometry
    rng: np.random.Generator
    slip: float = 0.002
    lag_s: float = 0.0  # first-order motor response time constant
    delay_samples: int = 0  # a command takes effect this many samples after it was sent
    pose: Pose2D = ORIGIN
    pending: list[tuple[float, float]] = field(default_factory=list)
    wheel_rad: list[float] = field(default_factory=lambda: [0.0, 0.0])
    speed_rad_s: list[float] = field(default_factory=lambda: [0.0, 0.0])

    def ticks(self) -> tuple[int, int]:
        per_rad = self.truth.ticks_per_rev / (2 * math.pi)
        return math.floor(self.wheel_rad[0] * per_rad), math.floor(self.wheel_rad[1] * per_rad)

    def step(self, left_rad_s: float, right_rad_s: float) -> None:
        self.pending.append((left_rad_s, right_rad_s))
        if len(self.pending) <= self.delay_samples:
            left_rad_s = right_rad_s = 0.0
        else:
            left_rad_s, right_rad_s = self.pending.pop(0)
        keep = math.exp(-DT_S / self.lag_s) if self.lag_s > 0 else 0.0
        for i, command in enumerate((left_rad_s, right_rad_s)):
            self.speed_rad_s[i] = keep * self.speed_rad_s[i] + (1.0 - keep) * command
        dl, dr = self.speed_rad_s[0] * DT_S, self.speed_rad_s[1] * DT_S
        self.wheel_rad[0] += dl
        self.wheel_rad[1] += dr
        slip_l, slip_r = 1.0 + self.slip * self.rng.standard_normal(2)
        self.pose = step_pose(
            self.pose,
            dl * self.truth.wheel_radius_left_m * slip_l,
            dr * self.truth.wheel_radius_right_m * slip_r,
            self.truth.half_wheelbase_m,
        )


@dataclass
class Run:
    return_error_m: tuple[float, float]
    turn_errors_rad: np.ndarray


def drive_square(robot: KinematicRobot, config: RobotConfig, side_m: float, direction: str) -> Run:
    moves = square_path_moves(config.geometry, side_m, direction)  # type: ignore[arg-type]
    executor = MoveExecutor(moves, config.geometry, config.limits.max_wheel_speed_rad_s)
    ticks = [robot.ticks()]
    truths = [robot.pose]
    boundaries = [0]  # sample index at which each move ended
    for _ in range(20_000):
        step = executor.on_encoders(*ticks[-1])
        if step.finished_move is not None:
            boundaries.append(len(ticks) - 1)
        if step.done:
            break
        robot.step(step.left_rad_s, step.right_rad_s)
        ticks.append(robot.ticks())
        truths.append(robot.pose)
    assert executor.done
    arr = np.array(ticks)
    odo = poses_from_ticks(arr[:, 0], arr[:, 1], config.geometry, truths[0])
    end = boundaries[-1]
    error = return_error(truths[0], truths[end], Pose2D(*odo[0]), Pose2D(*odo[end]))
    # turn k is move 2k + 1: from boundaries[2k + 1] to boundaries[2k + 2]
    before = np.array(boundaries[1::2])
    after = np.array(boundaries[2::2])
    true_yaw = np.array([p.yaw_rad for p in truths])
    turns = turn_errors_rad(true_yaw[before], true_yaw[after], odo[before, 2], odo[after, 2])
    return Run(error, turns)


def umbmark_runs(
    robot: KinematicRobot, config: RobotConfig, side_m: float, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cw = [drive_square(robot, config, side_m, "cw") for _ in range(n)]
    ccw = [drive_square(robot, config, side_m, "ccw") for _ in range(n)]
    turns = np.concatenate([r.turn_errors_rad for r in cw + ccw])
    return (
        np.array([r.return_error_m for r in cw]),
        np.array([r.return_error_m for r in ccw]),
        turns,
    )


@pytest.mark.parametrize("delay_samples", [10, 25])
def test_squares_converge_when_every_command_arrives_late(delay_samples: int) -> None:
    # 0.2 / 0.5 s of delay on top of the motor's lag: what a host falling behind an rtf-20 mock
    # looks like. Without the overshoot slow-down the first straight overshot, drove back at
    # cruise speed and overshot again until the sample budget ran out.
    robot = KinematicRobot(
        NOMINAL.geometry, np.random.default_rng(3), lag_s=0.08, delay_samples=delay_samples
    )
    run = drive_square(robot, NOMINAL, 1.0, "ccw")
    assert np.all(np.abs(run.turn_errors_rad) < math.radians(1.0))


@pytest.mark.parametrize("lag_s", [0.0, 0.08])
def test_calibration_on_a_simulated_robot_removes_the_systematic_error(lag_s: float) -> None:
    nominal = NOMINAL.geometry
    # wheels 1 % apart, wheelbase 4.65 % wider than nominal: 90 deg turns come out near 86 deg
    truth = Geometry(
        wheel_radius_left_m=nominal.wheel_radius_left_m * 0.995,
        wheel_radius_right_m=nominal.wheel_radius_right_m * 1.005,
        half_wheelbase_m=nominal.half_wheelbase_m * 90.0 / 86.0,
        ticks_per_rev=nominal.ticks_per_rev,
    )
    robot = KinematicRobot(truth, np.random.default_rng(11), lag_s=lag_s)
    side_m, n = 2.0, 5
    cw, ccw, turns = umbmark_runs(robot, NOMINAL, side_m, n)
    before = umbmark(cw, ccw, side_m, nominal.half_wheelbase_m)
    turn_before_deg = math.degrees(float(np.mean(np.abs(turns))))
    assert 3.0 < turn_before_deg < 5.0  # the paper's "86 instead of 90 degrees"
    assert math.degrees(before.alpha_rad) == pytest.approx(4.0, abs=0.5)

    calibrated = corrected_config(NOMINAL, before)
    cw2, ccw2, turns2 = umbmark_runs(robot, calibrated, side_m, n)
    after_e_max = e_max_syst(cw2, ccw2)
    turn_after_deg = math.degrees(float(np.mean(np.abs(turns2))))
    print(
        f"E_max,syst {before.e_max_syst_m:.4f} -> {after_e_max:.4f} m, "
        f"turn error {turn_before_deg:.2f} -> {turn_after_deg:.2f} deg"
    )
    assert after_e_max * 10.0 <= before.e_max_syst_m
    assert turn_after_deg <= 1.0
    # the recovered geometry is close to the truth
    got = calibrated.geometry
    ratio_true = truth.wheel_radius_right_m / truth.wheel_radius_left_m
    assert got.wheel_radius_right_m / got.wheel_radius_left_m == pytest.approx(ratio_true, abs=2e-3)
    assert got.half_wheelbase_m == pytest.approx(truth.half_wheelbase_m, rel=0.01)
    assert got.wheel_radius_mean_m == pytest.approx(nominal.wheel_radius_mean_m, rel=1e-12)


def test_first_order_model_gives_back_alpha_and_beta() -> None:
    side, alpha, beta = 4.0, math.radians(2.0), math.radians(-1.0)
    cw = [[-2 * side * (beta + alpha), -2 * side * (beta + alpha)]]
    ccw = [[2 * side * (beta - alpha), -2 * side * (beta - alpha)]]
    result = umbmark(cw, ccw, side, 0.2)
    assert result.alpha_rad == pytest.approx(alpha, rel=1e-12)
    assert result.beta_rad == pytest.approx(beta, rel=1e-12)
    assert result.e_b_first_order == pytest.approx(90.0 / 88.0, rel=1e-12)
    # R = (L/2)/sin(beta/2); E_d = (R + b/2)/(R - b/2) with the effective b
    radius = (side / 2) / math.sin(beta / 2)
    half_b = 0.2 * 90.0 / 88.0
    expected_e_d = (radius + half_b) / (radius - half_b)
    assert result.e_d_first_order == pytest.approx(expected_e_d, rel=1e-12)
    # the exact fit starts there and stays close for a 2 deg error
    assert result.e_b == pytest.approx(90.0 / 88.0, rel=2e-3)
    assert result.e_d == pytest.approx(expected_e_d, rel=2e-3)
    expected_e_max = max(math.hypot(*cw[0]), math.hypot(*ccw[0]))
    assert result.e_max_syst_m == pytest.approx(expected_e_max, rel=1e-12)


@pytest.mark.parametrize(("e_d", "e_b"), [(1.003, 90.0 / 86.0), (0.99, 0.97), (1.0, 1.0)])
def test_exact_fit_recovers_the_geometry_the_first_order_equations_miss(
    e_d: float, e_b: float
) -> None:
    side, half_b = 2.0, 0.1778
    cw = [square_return_error(side, half_b, e_d, e_b, "cw")]
    ccw = [square_return_error(side, half_b, e_d, e_b, "ccw")]
    result = umbmark(cw, ccw, side, half_b)
    assert result.e_d == pytest.approx(e_d, abs=1e-9)
    assert result.e_b == pytest.approx(e_b, abs=1e-9)
    if e_b == 90.0 / 86.0:  # the mock's 4 deg: the closed form is off by about 0.1 deg of turn
        assert abs(result.e_b_first_order - e_b) > 1e-3


def test_exact_correction_closes_the_ideal_square() -> None:
    # on a slip-free robot driven by counts (stops within 3 ticks), one exact correction leaves
    # < 1 % of E_max,syst; the paper's first-order one about 3 %
    nominal = NOMINAL.geometry
    truth = Geometry(0.116 * 2 / 2.003, 0.116 * 2 * 1.003 / 2.003, 0.1778 * 90 / 86, 1440)
    robot = KinematicRobot(truth, np.random.default_rng(0), slip=0.0)
    cw = [drive_square(robot, NOMINAL, 2.0, "cw").return_error_m]
    ccw = [drive_square(robot, NOMINAL, 2.0, "ccw").return_error_m]
    before = umbmark(cw, ccw, 2.0, nominal.half_wheelbase_m)
    calibrated = corrected_config(NOMINAL, before)
    cw2 = [drive_square(robot, calibrated, 2.0, "cw").return_error_m]
    ccw2 = [drive_square(robot, calibrated, 2.0, "ccw").return_error_m]
    assert e_max_syst(cw2, ccw2) < 0.01 * before.e_max_syst_m
    first_order = dataclasses.replace(
        before, e_d=before.e_d_first_order, e_b=before.e_b_first_order
    )
    linear = corrected_config(NOMINAL, first_order)
    cw3 = [drive_square(robot, linear, 2.0, "cw").return_error_m]
    ccw3 = [drive_square(robot, linear, 2.0, "ccw").return_error_m]
    assert e_max_syst(cw3, ccw3) > 0.02 * before.e_max_syst_m


def test_centres_of_gravity_and_e_max() -> None:
    cw = [[0.1, 0.0], [0.3, 0.0]]
    ccw = [[0.0, -0.05], [0.0, 0.05]]
    assert e_max_syst(cw, ccw) == pytest.approx(0.2)
    result = umbmark(cw, ccw, 2.0, 0.2)
    assert result.cg_cw_m == pytest.approx((0.2, 0.0))
    assert result.cg_ccw_m == pytest.approx((0.0, 0.0))
    assert result.runs == 2


def test_corrected_geometry_keeps_the_mean_radius() -> None:
    geometry = Geometry(0.05, 0.052, 0.2, 1000)
    result = umbmark([[-0.1, -0.12]], [[0.05, -0.03]], 2.0, 0.2)
    new = corrected_geometry(geometry, result)
    assert new.wheel_radius_mean_m == pytest.approx(geometry.wheel_radius_mean_m, rel=1e-12)
    ratio = (new.wheel_radius_right_m / new.wheel_radius_left_m) / (0.052 / 0.05)
    assert ratio == pytest.approx(result.e_d, rel=1e-12)
    assert new.half_wheelbase_m == pytest.approx(0.2 * result.e_b, rel=1e-12)


def test_bad_inputs_raise() -> None:
    with pytest.raises(LocalError, match="shape"):
        umbmark([[0.0, 0.0, 0.0]], [[0.0, 0.0]], 2.0, 0.2)
    with pytest.raises(LocalError, match="too large"):
        umbmark([[-5.0, -5.0]], [[-5.0, 5.0]], 2.0, 0.2)
    with pytest.raises(LocalError, match="side"):
        square_path_moves(NOMINAL.geometry, 0.0, "cw")


def test_square_moves_by_encoder_counts() -> None:
    geometry = Geometry(0.05, 0.05, 0.2, 1000)
    assert straight_ticks(geometry, math.pi) == (10_000, 10_000)
    assert turn_ticks(geometry, math.pi / 2) == (-1000, 1000)
    ccw = square_path_moves(geometry, math.pi, "ccw")
    cw = square_path_moves(geometry, math.pi, "cw")
    assert [m.kind for m in ccw] == ["straight", "turn"] * 4
    assert ccw[1].right_ticks == 1000 and cw[1].right_ticks == -1000
    # an ideal robot with the nominal geometry closes the square exactly in both directions
    for direction in ("cw", "ccw"):
        robot = KinematicRobot(geometry, np.random.default_rng(0), slip=0.0)
        config = RobotConfig(geometry=geometry)
        run = drive_square(robot, config, 1.0, direction)
        assert math.hypot(*run.return_error_m) < 2e-3
        # each move stops within 3 ticks (0.3 mm of wheel travel here) of its target
        assert math.hypot(robot.pose.x_m, robot.pose.y_m) < 0.02
        assert np.all(np.abs(np.degrees(run.turn_errors_rad)) < 0.3)
