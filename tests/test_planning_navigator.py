"""The choice rule, the navigator's states (reached, U-trap escape, unreachable) and safety."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.planning import (
    Attraction,
    Decision,
    GridFrame,
    NavigationFunction,
    Navigator,
    NavStatus,
    NearestObstacles,
    PlannerParams,
    TwistLimits,
    UnknownPolicy,
    candidate_headings,
    choose_heading,
    command_for,
    echoes_block_motion,
    motion_is_safe,
    obstacle_mask,
    paper_potential,
)

RES = 0.1


def room(rows: int = 40, cols: int = 60) -> np.ndarray:
    """A walled room, free inside (probability 0.1), walls 0.95; origin (0, 0)."""
    grid = np.full((rows, cols), 0.1)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 0.95
    return grid


def u_trap() -> np.ndarray:
    """A U open toward the start (x = 0.8) on the start-goal line y = 2.0."""
    grid = room()
    grid[12, 25:37] = grid[28, 25:37] = 0.95  # arms, x 2.5 .. 3.6
    grid[12:29, 36] = 0.95  # bottom at x = 3.65
    return grid


def drive(nav: Navigator, grid: np.ndarray, start: tuple[float, float],
          goal: tuple[float, float], max_plans: int = 600,
          ) -> tuple[list[Decision], list[tuple[float, float]]]:  # fmt: skip
    """Move exactly to each decision's target, as the bench does; bounded."""
    x, y = start
    yaw = math.atan2(goal[1] - y, goal[0] - x)
    decisions, path = [], [(x, y)]
    for _ in range(max_plans):
        d = nav.step(grid, RES, (0.0, 0.0), (x, y, yaw), goal)
        decisions.append(d)
        if d.terminal:
            break
        assert d.target_xy_m is not None and d.heading_rad is not None
        x, y = d.target_xy_m
        yaw = d.heading_rad
        path.append((x, y))
    return decisions, path


def test_candidate_headings_span_the_field_of_view_or_the_circle() -> None:
    fov = candidate_headings(0.5, 5, math.pi)
    assert np.allclose(fov, [0.5 - math.pi / 2, 0.5 - math.pi / 4, 0.5, 0.5 + math.pi / 4,
                             0.5 + math.pi / 2])  # fmt: skip
    circle = candidate_headings(0.0, 4, 2 * math.pi)
    assert np.allclose(np.sort(circle), [-math.pi, -math.pi / 2, 0, math.pi / 2])


def test_choice_rule_picks_the_heading_that_descends_most_and_never_an_unsafe_one() -> None:
    grid = room()
    params = PlannerParams.paper_rule()
    frame = GridFrame.of(grid, RES, (0.0, 0.0))
    here, goal = np.array([1.0, 1.0]), np.array([3.0, 3.0])
    obstacles = NearestObstacles.around(obstacle_mask(grid, params), frame, here, 1.0)
    headings = candidate_headings(0.0, 37, math.pi)

    def u(points: np.ndarray) -> np.ndarray:
        return paper_potential(points, goal, obstacles, params)

    choice = choose_heading(u, obstacles, here, headings, 0.1, params)
    assert choice.best is not None and choice.lowers_potential
    assert choice.headings_rad[choice.best] == pytest.approx(math.pi / 4, abs=math.radians(5.1))
    assert choice.potentials[choice.best] == np.min(choice.potentials)
    # next to a wall on the right, the steps into it are refused whatever their potential
    grid[:, 14] = 0.95  # wall at x = 1.45; robot at 1.2, radius 0.2 + margin 0.05
    obstacles = NearestObstacles.around(
        obstacle_mask(grid, params), frame, np.array([1.2, 1.0]), 1.0
    )
    choice = choose_heading(u, obstacles, np.array([1.2, 1.0]), headings, 0.1, params)
    ahead = np.abs(headings) < math.radians(30)
    assert not choice.safe[ahead].any() and np.isinf(choice.potentials[ahead]).all()
    assert choice.best is not None and not ahead[choice.best]


def test_free_room_goal_is_reached_on_a_near_straight_path() -> None:
    decisions, path = drive(Navigator(), room(), (0.6, 0.6), (5.0, 3.2))
    assert decisions[-1].status is NavStatus.REACHED
    length = sum(math.dist(a, b) for a, b in itertools.pairwise(path))
    assert length < 1.05 * math.dist((0.6, 0.6), (5.0, 3.2))


def test_paper_rule_is_caught_in_the_u_trap() -> None:
    decisions, path = drive(Navigator(PlannerParams.paper_rule()), u_trap(), (0.8, 2.0), (5.2, 2.0))
    assert decisions[-1].status is NavStatus.STUCK
    assert 2.5 < path[-1][0] < 3.65 and abs(path[-1][1] - 2.0) < 0.2  # inside the U


def test_euclidean_field_with_escape_leaves_the_u_trap_and_reaches_the_goal() -> None:
    params = PlannerParams(attraction=Attraction.EUCLIDEAN)
    decisions, path = drive(Navigator(params), u_trap(), (0.8, 2.0), (5.2, 2.0))
    assert decisions[-1].status is NavStatus.REACHED
    assert decisions[-1].escapes >= 1
    assert any(d.status is NavStatus.ESCAPING for d in decisions)
    assert any(d.mode == "field" for d in decisions[-5:])  # back on the field after escaping
    mask = obstacle_mask(u_trap(), params)
    rows, cols = np.nonzero(mask)
    obstacle_xy = GridFrame.of(mask, RES, (0.0, 0.0)).centres_of(rows, cols)
    pts = np.asarray(path)
    gap = np.min(np.hypot(*(pts[:, None, :] - obstacle_xy[None]).transpose(2, 0, 1)))
    assert gap > params.keep_out_m  # never inside radius + margin


def test_default_planner_goes_round_the_u_trap_without_entering_it() -> None:
    nav = Navigator()
    assert nav.planned_path().shape == (0, 2)
    first = nav.step(u_trap(), RES, (0.0, 0.0), (0.8, 2.0, 0.0), (5.2, 2.0))
    assert first.status is NavStatus.MOVING
    planned = nav.planned_path()  # goes round an arm of the U, ends at the goal
    assert np.abs(planned[:, 1] - 2.0).max() > 0.8 and math.dist(planned[-1], (5.2, 2.0)) < 0.15
    decisions, path = drive(Navigator(), u_trap(), (0.8, 2.0), (5.2, 2.0))
    assert decisions[-1].status is NavStatus.REACHED
    assert not any(2.6 < x < 3.6 and 1.3 < y < 2.7 for x, y in path)


def test_enclosed_goal_is_reported_unreachable() -> None:
    grid = room()
    grid[25, 40:50] = grid[35, 40:50] = 0.95
    grid[25:36, 40] = grid[25:36, 49] = 0.95  # a closed box around (4.45, 3.05)
    nav = Navigator()
    decisions, _ = drive(nav, grid, (0.6, 0.6), (4.45, 3.05))
    assert decisions[-1].status is NavStatus.UNREACHABLE
    assert len(decisions) == 1  # the geodesic attraction knows at once
    decisions, _ = drive(Navigator(PlannerParams(attraction=Attraction.EUCLIDEAN)), grid,
                         (0.6, 0.6), (4.45, 3.05))  # fmt: skip
    assert decisions[-1].status is NavStatus.UNREACHABLE  # found when the field gets stuck


def test_goal_in_an_obstacle_is_unreachable() -> None:
    d = Navigator().step(room(), RES, (0, 0), (1, 1, 0), (0.05, 2.0))
    assert d.status is NavStatus.UNREACHABLE and d.reason == "goal cell is an obstacle"


def test_goal_beyond_the_map_is_unknown_space() -> None:
    grid = np.full((20, 20), 0.1)  # a small map around the start, no walls
    decisions, path = drive(Navigator(), grid, (0.5, 1.0), (3.5, 1.0))
    assert decisions[-1].status is NavStatus.REACHED and path[-1][0] > 3.3
    conservative = Navigator(PlannerParams(unknown_policy=UnknownPolicy.OBSTACLE))
    d = conservative.step(grid, RES, (0, 0), (0.5, 1.0, 0), (3.5, 1.0))
    assert d.status is NavStatus.UNREACHABLE


def test_unknown_space_is_crossed_when_free_and_refused_when_an_obstacle() -> None:
    grid = room()
    grid[1:-1, 25:35] = 0.5  # an unobserved band across the room
    decisions, _ = drive(Navigator(), grid, (0.6, 2.0), (5.0, 2.0))
    assert decisions[-1].status is NavStatus.REACHED
    conservative = Navigator(PlannerParams(unknown_policy=UnknownPolicy.OBSTACLE))
    decisions, _ = drive(conservative, grid, (0.6, 2.0), (5.0, 2.0))
    assert decisions[-1].status is NavStatus.UNREACHABLE


def test_stall_window_reports_stuck_without_escape_when_the_robot_does_not_move() -> None:
    params = PlannerParams.paper_rule(stuck_window_plans=5)
    nav = Navigator(params)
    statuses = [nav.step(room(), RES, (0, 0), (1.0, 1.0, 0.0), (4.0, 3.0)).status for _ in range(6)]
    assert statuses[:4] == [NavStatus.MOVING] * 4 and NavStatus.STUCK in statuses[4:]


def test_decision_carries_diagnostics_for_the_tui() -> None:
    d = Navigator().step(room(), RES, (0, 0), (1.05, 1.05, 0.3), (4.0, 3.0))
    assert d.status is NavStatus.MOVING and d.mode == "field"
    assert len(d.candidate_headings_rad) == len(d.candidate_potentials) == 37
    assert d.clearance_m == pytest.approx(1.0 - 0.2)  # wall cell centres at x or y = 0.05
    assert d.distance_to_goal_m == pytest.approx(math.dist((1.05, 1.05), (4, 3)))


def test_motion_safety_refuses_steps_into_the_inflated_obstacle() -> None:
    grid = room()
    grid[10:30, 30] = 0.95  # wall at x = 3.05
    p = PlannerParams()
    args = (grid, RES, (0.0, 0.0))
    assert motion_is_safe(*args, (2.5, 2.0), 0.0, 0.2, p)  # ends 0.35 from the wall
    assert not motion_is_safe(*args, (2.5, 2.0), 0.0, 0.35, p)  # ends 0.2 < 0.25 keep-out
    assert not motion_is_safe(*args, (2.5, 2.0), 0.0, 1.2, p)  # through the wall: sampled
    assert motion_is_safe(*args, (2.5, 2.0), math.pi, 0.5, p)
    # already too close (map update): only steps that do not get closer
    assert motion_is_safe(*args, (2.85, 2.0), math.pi, 0.1, p)
    assert not motion_is_safe(*args, (2.85, 2.0), 0.0, 0.05, p)


def test_robot_inside_the_keep_out_zone_is_led_out_not_declared_cut_off() -> None:
    grid = room()
    grid[5:35, 20] = 0.95  # wall at x = 2.05, the robot 0.12 m from it (keep-out 0.25 m)
    for params in (PlannerParams(), PlannerParams(attraction=Attraction.EUCLIDEAN)):
        nav = Navigator(params)
        d = nav.step(grid, RES, (0.0, 0.0), (1.93, 2.0, 0.0), (1.0, 2.0))
        assert d.status in (NavStatus.MOVING, NavStatus.ESCAPING), d.reason
        assert d.target_xy_m is not None and d.target_xy_m[0] < 1.93  # away from the wall


def test_a_robot_pressed_against_a_wall_is_led_round_it_not_through_it() -> None:
    grid = room()
    for col in range(1, 23):  # a diagonal wall, two cells thick, from the left wall up to
        grid[6 + col : 8 + col, col] = 0.95  # (2.25, 2.95); the way round is past its end
    goal = (1.0, 3.0)  # above it
    # below the wall, 0.30 m from the nearest wall cell's centre: inside the keep-out (0.32 m);
    # the free cells in reach on the wall's far side are nearer the goal
    start = (1.5 + 0.33 / math.sqrt(2), 2.15 - 0.33 / math.sqrt(2))
    nav = Navigator(PlannerParams(safety_margin_m=0.12))
    decisions, path = drive(nav, grid, start, goal)
    assert decisions[-1].status is NavStatus.REACHED  # before: stuck, "no safe step descends"
    side = [y - x > 0.65 for x, y in path]  # above the wall's line
    steps = zip(path, path[1:], side, side[1:], strict=False)
    crossed = [(a, b) for a, b, sa, sb in steps if sa != sb]
    assert crossed and all(min(a[0], b[0]) > 2.3 for a, b in crossed)  # past its end only


def test_echoes_in_the_robot_frame_block_forward_motion_into_them() -> None:
    keep_out = 0.24  # radius 0.2 + margin 0.04
    wall_ahead = np.array([[0.45, y] for y in np.linspace(-0.3, 0.3, 7)])
    # 0.2 m of travel brings the centre to 0.25 m of the wall ahead: allowed; 0.25 m: not
    assert not echoes_block_motion(wall_ahead, 0.2, 0.0, 0.2, keep_out)
    assert echoes_block_motion(wall_ahead, 0.2, 0.0, 0.25, keep_out)
    # turning in place and backing off are never blocked
    assert not echoes_block_motion(wall_ahead, 0.0, 1.0, 0.25, keep_out)
    assert not echoes_block_motion(wall_ahead, -0.1, 0.0, 0.25, keep_out)
    # a wall 0.3 m to the left, ahead and beside: straight on passes it, an arc into it does not
    wall_left = np.array([[x, 0.3] for x in np.linspace(-0.5, 1.0, 16)])
    assert not echoes_block_motion(wall_left, 0.2, 0.0, 0.3, keep_out)
    assert echoes_block_motion(wall_left, 0.2, 1.0, 0.3, keep_out)
    assert not echoes_block_motion(wall_left, 0.2, -1.0, 0.3, keep_out)  # away from it
    # already closer than the keep-out (0.22 m): along the wall or away, but not closer
    close = wall_left - [0.0, 0.08]
    assert not echoes_block_motion(close, 0.2, 0.0, 0.3, keep_out)
    assert not echoes_block_motion(close, 0.2, -1.0, 0.3, keep_out)
    assert echoes_block_motion(close, 0.2, 0.5, 0.3, keep_out)
    assert not echoes_block_motion(np.zeros((0, 2)), 0.2, 0.0, 0.3, keep_out)


def test_the_front_stop_in_the_robot_frame() -> None:
    # an echo 0.25 m ahead of the sensor, 10 deg off: the front stop (0.3 m, 20 deg) holds
    echo = np.array([[0.25 * math.cos(0.17), 0.25 * math.sin(0.17)]])
    front = (0.3, math.radians(20))  # stop distance, half angle
    assert echoes_block_motion(echo, 0.2, 0.0, 0.0, 0.0, (0.0, 0.0), *front)
    assert not echoes_block_motion(echo * 1.5, 0.2, 0.0, 0.0, 0.0, (0.0, 0.0), *front)
    # seen from a sensor mounted 0.1 m to the left it lies 13 deg to the right: still ahead
    assert echoes_block_motion(echo, 0.2, 0.0, 0.0, 0.0, (0.0, 0.1), *front)
    aside = np.array([[0.0, 0.25]])  # 90 deg to the left
    assert not echoes_block_motion(aside, 0.2, 0.0, 0.0, 0.0, (0.0, 0.0), *front)


def test_non_finite_pose_is_a_caller_error() -> None:
    with pytest.raises(ConfigError):
        Navigator().step(room(), RES, (0.0, 0.0), (math.nan, 1.0, 0.0), (4.0, 3.0))


def test_closed_loop_unicycle_at_10_hz_reaches_the_goal_past_the_u_trap() -> None:
    """The mission's situation: small moves per plan, planning from wherever the robot got."""
    nav = Navigator(PlannerParams(goal_tolerance_m=0.15))
    limits = TwistLimits(max_speed_m_s=0.2, max_turn_rate_rad_s=1.5)
    grid = u_trap()
    x, y, yaw = 0.8, 2.0, 0.0
    for _ in range(600):
        d = nav.step(grid, RES, (0.0, 0.0), (x, y, yaw), (5.2, 2.0))
        if d.terminal:
            break
        v, omega = command_for(d, yaw, limits)
        assert motion_is_safe(grid, RES, (0.0, 0.0), (x, y), yaw, v * 0.1, nav.params)
        x, y, yaw = x + 0.1 * v * math.cos(yaw), y + 0.1 * v * math.sin(yaw), yaw + 0.1 * omega
    assert d.status is NavStatus.REACHED


def test_a_wall_discovered_ahead_is_not_mistaken_for_a_lack_of_progress() -> None:
    """The geodesic distance jumps when the map grows a wall; progress is measured on the map
    of the moment, so the navigator stays in field mode while the robot keeps advancing."""
    params = PlannerParams(stuck_window_plans=3, stuck_travel_m=10.0)
    nav = Navigator(params)
    grid = room(rows=60)
    modes = []
    for k in range(8):
        grid[1 : 25 + 2 * k, 30] = 0.95  # a wall at x = 3.05 whose top rises 0.2 m per plan
        d = nav.step(grid, RES, (0.0, 0.0), (1.0 + 0.1 * k, 2.0, 0.0), (5.0, 2.0))
        modes.append((d.status, d.mode))
    assert modes == [(NavStatus.MOVING, "field")] * 8


def doorway(door_cells: int) -> np.ndarray:
    """A wall across the room at x = 3.05 with a door of ``door_cells`` free cells about y = 2."""
    grid = room()
    grid[:, 30] = 0.95
    lo = 20 - door_cells // 2
    grid[lo : lo + door_cells, 30] = 0.1
    return grid


PASSAGES = PlannerParams(safety_margin_m=0.12, passage_margin_m=0.07)  # the mission's


def test_a_door_narrower_than_the_keep_out_is_driven_through_with_the_passage_margin() -> None:
    # 5 free cells: the obstacle centres either side are 0.3 m from the door's middle, less
    # than the keep-out (0.32 m), more than the passage keep-out (0.27 m)
    grid = doorway(5)
    decisions, _ = drive(Navigator(PlannerParams(safety_margin_m=0.12)), grid, (1.0, 2.0),
                         (5.0, 2.0))  # fmt: skip
    assert decisions[-1].status is NavStatus.UNREACHABLE  # without passages
    decisions, path = drive(Navigator(PASSAGES), grid, (1.0, 2.0), (5.0, 2.0))
    assert decisions[-1].status is NavStatus.REACHED
    assert any(d.passage for d in decisions)
    through = [d for d in decisions if d.passage]
    assert all("narrower than the keep-out" in d.reason for d in through)
    # in open space again the usual keep-out is back
    assert not decisions[-2].passage
    # the passage margin is respected all along: centre >= 0.27 m from every obstacle cell
    frame = GridFrame.of(grid, RES, (0, 0))
    obstacles = NearestObstacles.around(
        obstacle_mask(grid, PASSAGES), frame, np.array([3.0, 2.0]), 5.0
    )
    dist, _ = obstacles.query(np.array(path))
    assert float(dist.min()) > PASSAGES.through_passages().keep_out_m


def test_a_door_wide_enough_for_the_keep_out_needs_no_passage() -> None:
    decisions, _ = drive(Navigator(PASSAGES), doorway(8), (1.0, 2.0), (5.0, 2.0))
    assert decisions[-1].status is NavStatus.REACHED
    assert not any(d.passage for d in decisions)


def test_passage_margin_must_be_non_negative() -> None:
    with pytest.raises(ConfigError, match="passage_margin_m"):
        PlannerParams(passage_margin_m=-0.01)
    assert PlannerParams(passage_margin_m=0.2).through_passages().safety_margin_m == 0.05


def door_and_far_gap(gap_rows: slice) -> np.ndarray:
    """A 6 m tall room split at x = 3.05 by a wall with a 5-cell door about y = 4 (narrower
    than the keep-out) and a gap wide enough for the keep-out at ``gap_rows``."""
    grid = room(rows=60, cols=60)
    grid[:, 30] = 0.95
    grid[38:43, 30] = 0.1
    grid[gap_rows, 30] = 0.1
    return grid


def test_a_passage_is_taken_when_the_way_round_is_much_longer() -> None:
    # the wide gap at the bottom: about 7.7 m round against 4 m through the door
    start, goal = (1.0, 4.0), (5.0, 4.0)
    decisions, path = drive(Navigator(PASSAGES), door_and_far_gap(slice(1, 11)), start, goal)
    assert decisions[-1].status is NavStatus.REACHED
    assert any(d.passage for d in decisions)
    assert min(y for _, y in path) > 3.0  # through the door, not round by the gap
    # without passages, or with the gap 0.4 m farther round than the door, the usual keep-out
    for params, gap in ((PlannerParams(safety_margin_m=0.12), slice(1, 11)),
                        (PASSAGES, slice(28, 37))):  # fmt: skip
        decisions, path = drive(Navigator(params), door_and_far_gap(gap), start, goal)
        assert decisions[-1].status is NavStatus.REACHED
        assert not any(d.passage for d in decisions)
        assert min(y for _, y in path) < 3.6


def test_passage_saving_must_be_non_negative() -> None:
    with pytest.raises(ConfigError, match="passage_saving_m"):
        PlannerParams(passage_saving_m=-0.5)


# -- looking closer before giving up ---------------------------------------------------------

APPROACH = PlannerParams(safety_margin_m=0.12, passage_margin_m=0.07, approach_m=0.5)


def test_an_enclosed_goal_is_given_up_only_from_the_reachable_point_nearest_it() -> None:
    grid = room()
    grid[25, 40:50] = grid[35, 40:50] = 0.95
    grid[25:36, 40] = grid[25:36, 49] = 0.95  # a closed box around (4.45, 3.05)
    decisions, path = drive(Navigator(APPROACH), grid, (0.6, 0.6), (4.45, 3.05))
    statuses = [d.status for d in decisions]
    assert statuses[-1] is NavStatus.UNREACHABLE
    assert set(statuses[:-1]) == {NavStatus.APPROACHING} and len(statuses) > 20
    assert "looked from the nearest reachable point" in decisions[-1].reason
    assert all(d.passage and d.mode == "approach" for d in decisions[:-1])
    # it ends facing the box's left wall (cell centres x = 4.05), by the free cell nearest the
    # goal at the passage keep-out (0.27 m): the centre (3.75, 3.05)
    end = path[-1]
    assert math.dist(end, (3.75, 3.05)) <= APPROACH.goal_tolerance_m + RES
    # from there, asked again, it does not set off anywhere: no nearer point to look from
    d = Navigator(APPROACH).step(grid, RES, (0, 0), (*end, 0.0), (4.45, 3.05))
    assert d.status is NavStatus.UNREACHABLE


def test_a_gap_drawn_closed_is_driven_to_and_through_once_a_closer_look_opens_it() -> None:
    # a wall across the room at x = 3.05 whose 0.9 m door holds one cell drawn occupied in
    # front of its edge (what a far view of an oblique face leaves)
    grid = room()
    grid[:, 30] = 0.95
    grid[16:25, 30] = 0.1
    grid[20, 29] = 0.95
    nav = Navigator(APPROACH)
    x, y, yaw = 0.6, 0.6, 0.0
    goal = (5.0, 2.0)
    statuses = []
    for _ in range(600):
        if math.dist((x, y), (3.0, 2.0)) < 1.0:
            grid[20, 29] = 0.1  # the closer look clears it
        d = nav.step(grid, RES, (0.0, 0.0), (x, y, yaw), goal)
        statuses.append(d.status)
        if d.terminal:
            break
        assert d.target_xy_m is not None and d.heading_rad is not None
        (x, y), yaw = d.target_xy_m, d.heading_rad
    assert statuses[0] is NavStatus.APPROACHING
    assert statuses[-1] is NavStatus.REACHED
    assert NavStatus.UNREACHABLE not in statuses
    # without the approach the far view's verdict ends it at once
    grid[20, 29] = 0.95
    no_look = Navigator(PASSAGES).step(grid, RES, (0, 0), (0.6, 0.6, 0.0), goal)
    assert no_look.status is NavStatus.UNREACHABLE


def test_an_approach_point_within_approach_m_is_not_driven_to() -> None:
    grid = room()
    grid[:, 12] = 0.95  # a wall across the room at x = 1.25: the goal behind it
    d = Navigator(APPROACH).step(grid, RES, (0, 0), (0.75, 2.0, 0.0), (3.0, 2.0))
    assert d.status is NavStatus.UNREACHABLE  # the nearest point (x 0.95) is 0.2 m away
    d = Navigator(APPROACH).step(grid, RES, (0, 0), (0.3, 0.4, 0.0), (3.0, 2.0))
    assert d.status is NavStatus.APPROACHING


def test_approach_settings_are_checked() -> None:
    with pytest.raises(ConfigError, match="approach_m"):
        PlannerParams(approach_m=-1.0)
    with pytest.raises(ConfigError, match="approach_gain_m"):
        PlannerParams(approach_gain_m=math.nan)


def test_a_goal_whose_only_seed_cell_lies_beyond_the_tolerance_is_still_reached() -> None:
    # random:9: a cell 0.28 m from the goal keeps all but one of the cells around the goal out
    # of the free space; that cell's centre is 0.094 m from the goal, and a robot standing on
    # it 0.107 m away found every step away from it "higher": the escape stopped 7 mm short
    grid = room(50, 80)
    grid[32, 67] = 0.95  # the cell (6.75, 3.25)
    goal = (7.0, 3.13)
    nav = Navigator(PASSAGES)
    nav.step(grid, RES, (0, 0), (7.05014, 3.03528, 2.13826), goal)
    # where the run was: escaping (the descent of the navigation function alone; no public way
    # into that mode at a given pose)
    nav._mode, nav._escape_exit_u = "escape", -1.0
    d = nav.step(grid, RES, (0, 0), (7.05014, 3.03528, 2.13826), goal)
    assert d.status is NavStatus.ESCAPING, d.reason
    assert d.target_xy_m is not None and math.dist(d.target_xy_m, goal) <= 0.1


def test_an_escape_inside_the_keep_out_goes_on_with_the_passage_margin() -> None:
    # random:26, uncalibrated, seed 2: the robot 0.30 m from mapped cells on three sides (the
    # keep-out is 0.32 m); every step that descended came nearer one of them, the steps that
    # kept away climbed, and the escape stopped "stuck" after 50 s of a 300 s budget
    cells = [(2.85, 1.35), (2.85, 1.45), (2.85, 1.95), (2.95, 1.45), (2.95, 1.55), (2.95, 1.65),
             (2.95, 1.75), (2.95, 1.85), (2.95, 1.95), (2.95, 2.05), (3.15, 1.45), (3.15, 2.15),
             (3.25, 1.45), (3.85, 1.35), (3.85, 1.45), (3.95, 1.05), (3.95, 1.15), (3.95, 1.25),
             (3.95, 1.35), (3.95, 1.45), (3.95, 1.55), (4.05, 0.55), (4.05, 0.65), (4.05, 0.75),
             (4.05, 0.85), (4.05, 0.95), (4.05, 1.05), (4.05, 1.15), (4.05, 1.45), (4.15, 0.55),
             (4.15, 0.65), (4.15, 0.75), (4.15, 0.95), (4.15, 1.05), (4.15, 1.55), (4.25, 0.65),
             (4.25, 1.55), (4.35, 1.55), (4.45, 1.65)]  # fmt: skip
    grid = room(45, 65)
    for x, y in cells:
        grid[round(y / RES - 0.5), round(x / RES - 0.5)] = 0.95
    pose, goal = (3.5524, 1.3135, 2.2617), (5.9, 2.87)
    usual = Navigator(PlannerParams(safety_margin_m=0.12))
    usual.step(grid, RES, (0, 0), pose, goal)
    usual._mode, usual._escape_exit_u = "escape", -1.0  # where the run was
    assert usual.step(grid, RES, (0, 0), pose, goal).status is NavStatus.STUCK
    nav = Navigator(PASSAGES)
    nav.step(grid, RES, (0, 0), pose, goal)
    nav._mode, nav._escape_exit_u = "escape", -1.0
    d = nav.step(grid, RES, (0, 0), pose, goal)
    assert d.status is NavStatus.ESCAPING and d.passage and "passage margin" in d.reason
    assert d.target_xy_m is not None
    # the step stays a robot radius and half a cell from every mapped cell's centre (the
    # keep-out is measured from the nearest obstacle of the point's cell: cell-quantised)
    assert min(math.dist(d.target_xy_m, c) for c in cells) > PASSAGES.robot_radius_m + RES / 2


def drive_confirming(nav: Navigator, grid: np.ndarray, start: tuple[float, float],
                     goal: tuple[float, float], change: Callable[[np.ndarray, float, float, int],
                                                                 None],
                     plans: int = 3000, confirm: int = 50,
                     ) -> tuple[list[Decision], tuple[float, float]]:  # fmt: skip
    """As the mission drives: an UNREACHABLE verdict ends the run only after ``confirm`` plans
    in a row (5 s at 10 Hz), the robot standing still meanwhile; ``change`` edits the map
    before each plan (what the sonar would show from there)."""
    x, y, yaw = start[0], start[1], 0.0
    decisions: list[Decision] = []
    held = 0
    for i in range(plans):
        change(grid, x, y, i)
        d = nav.step(grid, RES, (0.0, 0.0), (x, y, yaw), goal)
        decisions.append(d)
        held = held + 1 if d.status is NavStatus.UNREACHABLE else 0
        if held >= confirm or (d.terminal and d.status is not NavStatus.UNREACHABLE):
            break
        if d.status is not NavStatus.UNREACHABLE:
            assert d.target_xy_m is not None and d.heading_rad is not None
            (x, y), yaw = d.target_xy_m, d.heading_rad
    return decisions, (x, y)


def test_an_approach_whose_point_is_lost_on_the_way_sets_off_for_the_next_one() -> None:
    # the box of the enclosed-goal test; on the way a cell beside its left wall is mapped,
    # which takes the point in front of it out of the free space
    grid = room()
    grid[25, 40:50] = grid[35, 40:50] = 0.95
    grid[25:36, 40] = grid[25:36, 49] = 0.95

    def wall_mapped_closer(g: np.ndarray, x: float, y: float, i: int) -> None:
        if x > 2.0:
            g[30, 39] = 0.95

    nav = Navigator(APPROACH)
    decisions, end = drive_confirming(nav, grid, (0.6, 0.6), (4.45, 3.05), wall_mapped_closer)
    reasons = [d.reason for d in decisions if d.status is NavStatus.UNREACHABLE]
    assert "the way to the point to look from is lost" in reasons[0]
    assert any("looked from the nearest reachable point" in r for r in reasons)
    # it went on to the next nearest point (beside the box's lower-left corner), not stopping
    # where the first one was lost, 2.8 m from the goal
    assert math.dist(end, (4.45, 3.05)) < 1.0


def test_a_map_that_flickers_open_and_shut_ends_the_approaches_after_the_limit() -> None:
    # a door cell flips each plan: each closing could start a new approach
    grid = room()
    grid[:, 30] = 0.95
    grid[2:11, 30] = 0.1

    def flicker(g: np.ndarray, x: float, y: float, i: int) -> None:
        g[6, 30] = 0.95 if i % 2 else 0.1

    decisions, _ = drive_confirming(Navigator(APPROACH), grid, (2.5, 3.5), (3.6, 3.5), flicker)
    assert decisions[-1].terminal and len(decisions) < 3000
    approaching = [d.status is NavStatus.APPROACHING for d in decisions]
    starts = sum(1 for a, b in itertools.pairwise(approaching) if b and not a)
    assert 1 <= starts <= APPROACH.approach_limit


def test_the_navigation_function_of_a_single_point_by_the_goal_is_its_distance() -> None:
    nav = Navigator(PASSAGES)
    d = nav.step(room(), RES, (0, 0), (1.03, 1.02, 0.0), (1.0, 1.0))
    assert d.status is NavStatus.REACHED
    assert nav.planned_path().shape[1] == 2  # a point by the goal: no shape error
    navfn = NavigationFunction.build(obstacle_mask(room(), PASSAGES),
                                     GridFrame.of(room(), RES, (0, 0)), np.array([1.0, 1.0]),
                                     PASSAGES.keep_out_m, PASSAGES.goal_tolerance_m)  # fmt: skip
    assert navfn.value(np.array([1.03, 1.04])) == pytest.approx(0.05)
    assert navfn.value(np.array([1.0, 1.0])) == 0.0
