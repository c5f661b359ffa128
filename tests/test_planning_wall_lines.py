"""Straight walls from echo points (``planning.wall_lines``) and the echo guard's use of them:
a wall seen beside the robot keeps it off the wall's continuation, which the sonar ahead does
not see (a beam skimming a smooth wall never comes back), up to where a beam says it stops."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from dani_hil.mission.safety import front_blocked
from dani_hil.mission.settings import MissionSettings, SafetySettings
from dani_hil.planning import continued, echoes_block_motion, segment_distances, wall_segments
from dani_hil.robot.odometry import Pose2D

RNG = np.random.default_rng(7)


def noisy_line(
    a: tuple[float, float], b: tuple[float, float], n: int, sigma_m: float
) -> npt.NDArray[np.float64]:
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = np.asarray(a) + t * (np.asarray(b) - np.asarray(a))
    noisy: npt.NDArray[np.float64] = pts + RNG.normal(0.0, sigma_m, pts.shape)
    return noisy


def test_a_noisy_wall_is_found_with_its_direction_and_extent() -> None:
    pts = noisy_line((0.0, 1.0), (0.0, 1.6), 12, 0.012)
    seg = wall_segments(pts)
    assert seg.shape == (1, 4)
    x0, y0, x1, y1 = seg[0]
    assert abs(math.remainder(math.atan2(y1 - y0, x1 - x0), math.pi)) == pytest.approx(
        math.pi / 2, abs=math.radians(6.0)
    )
    assert sorted([y0, y1]) == pytest.approx([1.0, 1.6], abs=0.05)
    assert max(abs(x0), abs(x1)) < 0.03


def test_two_walls_of_a_corner_and_scattered_echoes() -> None:
    wall_a = noisy_line((0.0, 0.0), (1.0, 0.0), 15, 0.01)
    wall_b = noisy_line((0.0, 0.1), (0.0, 0.9), 12, 0.01)
    scatter = RNG.uniform(1.5, 3.0, (10, 2))  # lone echoes far off: no wall
    seg = wall_segments(np.vstack([wall_a, scatter, wall_b]))
    assert seg.shape == (2, 4)
    spans = sorted(float(np.hypot(s[2] - s[0], s[3] - s[1])) for s in seg)
    assert spans == pytest.approx([0.8, 1.0], abs=0.06)


def test_a_wall_splits_at_a_doorway_wider_than_the_gap_allowed() -> None:
    left = noisy_line((0.0, 0.0), (0.6, 0.0), 8, 0.005)
    right = noisy_line((1.5, 0.0), (2.1, 0.0), 8, 0.005)  # a 0.9 m doorway between
    seg = wall_segments(np.vstack([left, right]), max_gap_m=0.6)
    assert seg.shape == (2, 4)
    assert wall_segments(np.vstack([left, right]), max_gap_m=1.0).shape == (1, 4)


def test_too_few_or_too_short_runs_are_no_wall() -> None:
    assert wall_segments(noisy_line((0.0, 0.0), (0.5, 0.0), 4, 0.005)).shape == (0, 4)
    assert wall_segments(noisy_line((0.0, 0.0), (0.08, 0.0), 8, 0.002)).shape == (0, 4)
    assert wall_segments(np.zeros((0, 2))).shape == (0, 4)
    assert wall_segments(RNG.uniform(0.0, 3.0, (12, 2))).shape == (0, 4)


def test_a_wall_goes_on_along_its_own_line_until_a_beam_says_it_stops() -> None:
    wall = np.array([[0.0, 1.0, 0.0, 1.5]])  # along x = 0, seen from the room at x > 0
    half, incidence = math.radians(7.5), math.radians(30.0)
    no_beams = np.zeros((0, 4))
    assert continued(wall, 1.0, no_beams, half, incidence)[0].tolist() == pytest.approx(
        [0.0, 0.0, 0.0, 2.5]
    )
    # a beam square to the wall's line at y = 2.0 reached 1.0 m past it (a doorway): the
    # continuation beyond y = 1.5 stops short of y = 2.0; the other end goes on
    doorway = np.array([[0.6, 2.0, math.pi, 1.6]])
    ends = continued(wall, 1.0, doorway, half, incidence)[0]
    assert ends[1] == pytest.approx(0.0) and 1.8 <= ends[3] < 2.0
    # an echo nearer than the line, or a beam skimming it, says nothing about the wall
    short = np.array([[0.6, 2.0, math.pi, 0.5]])
    skimming = np.array([[0.3, 1.6, math.radians(95.0), 3.0]])
    for beams in (short, skimming):
        assert continued(wall, 1.0, beams, half, incidence)[0][3] == pytest.approx(2.5)
    assert continued(np.zeros((0, 4)), 1.0, doorway, half, incidence).shape == (0, 4)


def test_the_guard_measures_walls_exactly_along_them() -> None:
    wall = np.array([[0.25, -1.0, 0.25, 1.0]])  # 0.25 m to the left, inside a 0.26 m keep-out
    distances = segment_distances(wall, np.array([[0.0, 0.0], [0.0, 2.0]]))
    assert distances[0].tolist() == pytest.approx([0.25, math.hypot(0.25, 1.0)])
    # driving along it keeps the distance: not blocked; turning into it is
    along = np.zeros((0, 2))
    assert not echoes_block_motion(along, 0.2, 0.0, 0.3, 0.26, walls=wall[:, [1, 0, 3, 2]])
    assert echoes_block_motion(along, 0.2, 1.0, 0.3, 0.26, walls=wall[:, [1, 0, 3, 2]])


# -- the echo guard -------------------------------------------------------------------------


def wall_echoes(t_s: float, on_body: float = 0.0) -> list[tuple[float, ...]]:
    """A sweep's echoes from a wall along x = 0, the robot standing at (0.35, 0) heading
    along it (+y): the beams within 30 deg of the wall's normal echo (a smooth wall), rows
    as the mission keeps them (t, x, y, servo, sensor x, y, yaw, range, on_body)."""
    rows: list[tuple[float, ...]] = []
    for servo_deg in range(60, 91, 3):
        yaw = math.radians(90.0 + servo_deg)
        rng = 0.35 / -math.cos(yaw) + RNG.normal(0.0, 0.01)
        x, y = 0.35 + rng * math.cos(yaw), rng * math.sin(yaw)
        rows.append((t_s, x, y, math.radians(servo_deg), 0.35, 0.0, yaw, rng, on_body))
    return rows


def blocked(
    pose: Pose2D,
    wall_continuation_m: float | None,
    on_body: float = 0.0,
    beams: tuple[tuple[float, ...], ...] = (),
) -> bool:
    settings = MissionSettings(
        goal_xy_m=(0.0, 5.0), safety=SafetySettings(wall_continuation_m=wall_continuation_m)
    )
    echoes = wall_echoes(0.0, on_body)
    return front_blocked(echoes, 4.0, pose, 0.15, 0.0, 0.1, (0.0, 0.0), settings,
                         math.radians(7.5), beams)  # fmt: skip


def test_a_robot_closing_on_a_silent_wall_is_stopped() -> None:
    # 0.6 m on, 0.05 m from touching, heading 20 deg into the wall: the echoes lie 0.6 m
    # behind, beyond the echo guard's keep-out; the wall's continuation is not
    closing = Pose2D(0.25, 0.6, math.radians(110.0))
    assert blocked(closing, 1.0)
    assert not blocked(closing, None)
    # turned toward it while the sweep looks elsewhere: the same
    assert blocked(Pose2D(0.25, 0.6, math.radians(160.0)), 1.0)
    # driving along the wall, or away from it, is never blocked by its continuation
    assert not blocked(Pose2D(0.25, 0.6, math.radians(90.0)), 1.0)
    assert not blocked(Pose2D(0.25, 0.6, math.radians(70.0)), 1.0)
    # past the continuation's end the wall's line no longer counts
    assert not blocked(Pose2D(0.25, 1.6, math.radians(110.0)), 1.0)
    # a beam that crossed the line square to it at y = 0.5 without an echo (a doorway there)
    # ends the continuation before it
    doorway = ((1.0, 0.8, 0.5, math.pi, 1.5),)
    assert not blocked(closing, 1.0, beams=doorway)
    # echoes that may come off another robot's body make no wall (it moves)
    assert not blocked(closing, 1.0, on_body=1.0)
