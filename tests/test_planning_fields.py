"""Eq. 16/17 on small hand-made grids, the EDT window, the navigation function, the params."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.planning import (
    GridFrame,
    NavigationFunction,
    NearestObstacles,
    PlannerParams,
    UnknownPolicy,
    attractive_force,
    attractive_potential,
    cover_points,
    obstacle_mask,
    repulsive_force,
    repulsive_potential,
    resultant_force,
)

RES = 0.1


def one_obstacle_grid(rows: int = 21, cols: int = 21) -> tuple[np.ndarray, GridFrame]:
    grid = np.full((rows, cols), 0.2)
    grid[10, 10] = 0.9  # centre (1.05, 1.05)
    return grid, GridFrame.of(grid, RES, (0.0, 0.0))


def test_attraction_is_eq16_vector_and_its_potential() -> None:
    q = np.array([1.0, 2.0])
    goal = np.array([4.0, 6.0])
    assert np.allclose(attractive_force(q, goal, 0.5), [1.5, 2.0])
    assert attractive_potential(q, goal, 0.5) == pytest.approx(0.5 * 0.5 * 25.0)


@pytest.mark.parametrize("rho", [0.05, 0.2, 0.49])
def test_repulsion_matches_eq17_inside_rho0(rho: float) -> None:
    k, rho0 = 0.3, 0.5
    away = np.array([[0.6, 0.8]])
    force = repulsive_force(np.array([rho]), away, k, rho0)[0]
    expected = k * (1 / rho - 1 / rho0) / rho**2
    assert np.allclose(force, expected * away[0])
    assert repulsive_potential(np.array([rho]), k, rho0)[0] == pytest.approx(
        0.5 * k * (1 / rho - 1 / rho0) ** 2
    )


def test_repulsion_vanishes_beyond_rho0_and_is_infinite_at_contact() -> None:
    rho = np.array([0.51, 2.0, 0.0, -0.1])
    pot = repulsive_potential(rho, 1.0, 0.5)
    assert pot[0] == 0 and pot[1] == 0 and np.isinf(pot[2]) and np.isinf(pot[3])
    assert np.all(repulsive_force(rho[:2], np.array([[1.0, 0.0]] * 2), 1.0, 0.5) == 0)
    contact = repulsive_force(np.array([0.0]), np.array([[0.0, -1.0]]), 1.0, 0.5)[0]
    assert contact[0] == 0 and contact[1] == -np.inf


def test_repulsion_on_the_grid_points_away_from_the_obstacle_with_eq17_magnitude() -> None:
    grid, frame = one_obstacle_grid()
    params = PlannerParams(k_att=1.0, k_rep=0.05, rho0_m=0.5, robot_radius_m=0.1)
    mask = obstacle_mask(grid, params)
    obstacles = NearestObstacles.around(mask, frame, np.array([1.05, 1.05]), 1.5)
    goal = np.array([1.45, 1.05])  # the query point itself: attraction 0
    q = np.array([[1.45, 1.05], [1.05, 0.75]])
    dist, away = obstacles.query(q)
    assert np.allclose(dist, [0.4, 0.3])
    assert np.allclose(away, [[1, 0], [0, -1]])
    force = resultant_force(q[:1], goal, obstacles, params)[0]
    rho = 0.4 - 0.1
    assert np.allclose(force, [0.05 * (1 / rho - 1 / 0.5) / rho**2, 0.0])


def test_window_edt_agrees_with_brute_force_within_its_reach() -> None:
    rng = np.random.default_rng(3)
    grid = np.where(rng.random((60, 80)) > 0.97, 1.0, 0.0)
    frame = GridFrame.of(grid, RES, (-1.0, 2.0))
    mask = obstacle_mask(grid, PlannerParams())
    rows, cols = np.nonzero(mask)
    obstacle_xy = frame.centres_of(rows, cols)
    centre = np.array([3.0, 5.0])
    obstacles = NearestObstacles.around(mask, frame, centre, reach_m=1.0)
    points = centre + rng.uniform(-0.3, 0.3, size=(200, 2))
    dist, _ = obstacles.query(points)
    brute = np.min(np.hypot(*(points[:, None, :] - obstacle_xy[None]).transpose(2, 0, 1)), axis=1)
    close = brute < 0.6  # within reach - offset: must be exact (up to the cell of the point)
    assert close.any()
    assert np.all(np.abs(dist[close] - brute[close]) <= RES * math.sqrt(2) + 1e-9)
    assert np.all(dist >= brute - RES * math.sqrt(2) - 1e-9)


def test_no_obstacle_in_reach_means_infinite_distance_and_outside_the_grid_means_zero() -> None:
    grid = np.zeros((20, 20))
    frame = GridFrame.of(grid, RES, (0.0, 0.0))
    obstacles = NearestObstacles.around(obstacle_mask(grid, PlannerParams()), frame,
                                        np.array([1.0, 1.0]), 0.5)  # fmt: skip
    dist, _ = obstacles.query(np.array([[1.0, 1.0], [-0.5, 1.0]]))
    assert np.isinf(dist[0]) and dist[1] == 0


def test_unknown_policy_decides_whether_unknown_cells_are_obstacles() -> None:
    grid = np.array([[0.5, 0.1, 0.9, 0.51, np.nan]])
    free = obstacle_mask(grid, PlannerParams(unknown_policy=UnknownPolicy.FREE))
    blocked = obstacle_mask(grid, PlannerParams(unknown_policy=UnknownPolicy.OBSTACLE))
    assert free.tolist() == [[False, False, True, False, False]]
    assert blocked.tolist() == [[True, False, True, True, True]]


def test_navigation_function_is_geodesic_and_infinite_behind_a_closed_wall() -> None:
    grid = np.zeros((40, 40))
    grid[:, 20] = 1.0  # a full wall at x = 2.05
    frame = GridFrame.of(grid, RES, (0.0, 0.0))
    mask = obstacle_mask(grid, PlannerParams())
    goal = np.array([1.0, 2.0])
    navfn = NavigationFunction.build(mask, frame, goal, keep_out_m=0.15, goal_reach_m=0.1)
    same_side = navfn.value(np.array([[1.0, 0.5], [0.3, 3.5]]))
    straight = np.hypot(*(np.array([[1.0, 0.5], [0.3, 3.5]]) - goal).T)
    assert np.all(same_side >= straight - 1e-9)
    assert np.all(same_side <= straight * 1.09)  # 8-connected: at most ~8 % longer
    assert np.isinf(navfn.value(np.array([3.0, 2.0])))
    assert not navfn.free[:, 19:22].any()  # inflated by keep-out 0.15 m: one cell each side


def test_navigation_function_goes_round_a_wall_with_a_gap() -> None:
    grid = np.zeros((40, 40))
    grid[:30, 20] = 1.0  # wall with a gap at the top
    frame = GridFrame.of(grid, RES, (0.0, 0.0))
    navfn = NavigationFunction.build(
        obstacle_mask(grid, PlannerParams()), frame, np.array([3.0, 0.5]), 0.15, 0.1
    )
    d = float(navfn.value(np.array([1.0, 0.5])))
    # round the wall's end (2.05, 2.95) at the first free cell centre above it (keep-out 0.15)
    detour = math.dist((1.0, 0.5), (2.05, 3.15)) + math.dist((2.05, 3.15), (3.0, 0.5))
    assert detour - 0.01 < d < detour * 1.15  # 8-connected moves on steep legs: ~8-12 % longer
    path = navfn.path_from(np.array([1.0, 0.5]))
    assert path[:, 1].max() > 3.0 and math.dist(path[-1], (3.0, 0.5)) < 0.15


@pytest.mark.parametrize(
    "kwargs",
    [{"k_att": 0.0}, {"step_m": -1.0}, {"occupied_threshold": 0.5}, {"candidate_count": 1},
     {"fov_rad": 7.0}, {"robot_radius_m": math.nan}, {"unknown_band": 0.2}],
)  # fmt: skip
def test_bad_params_raise_config_error(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError):
        PlannerParams(**kwargs)  # type: ignore[arg-type]


def test_paper_rule_params_are_the_published_planner() -> None:
    p = PlannerParams.paper_rule(step_m=0.2)
    assert p.escape is False and p.attraction.value == "euclidean" and p.step_m == 0.2


def test_cover_points_pads_with_unknown_and_keeps_cells_in_place() -> None:
    grid = np.full((10, 10), 0.1)
    grid[3, 4] = 0.9
    frame = GridFrame.of(grid, RES, (1.0, 2.0))
    same, same_frame = cover_points(grid, frame, np.array([[1.5, 2.5]]), 0.2)
    assert same_frame == frame and same.shape == (10, 10)
    padded, moved = cover_points(grid, frame, np.array([[0.0, 2.5], [2.5, 3.55]]), 0.2)
    assert moved.origin_x_m <= -0.2 + 1e-9 and moved.origin_x_m + moved.cols * RES >= 2.7 - 1e-9
    assert moved.origin_y_m + moved.rows * RES >= 3.75 - 1e-9
    r, c = moved.cells_of(np.array([1.45, 2.35]))  # the occupied cell's centre
    assert padded[r, c] == 0.9 and padded[0, 0] == 0.5


def test_a_point_inside_the_keep_out_is_not_led_through_the_wall_beside_it() -> None:
    grid = np.zeros((40, 40))
    grid[:, 20] = 1.0  # a closed wall at x = 2.05, the goal beyond it
    frame = GridFrame.of(grid, RES, (0.0, 0.0))
    mask = obstacle_mask(grid, PlannerParams())
    navfn = NavigationFunction.build(mask, frame, np.array([3.0, 2.0]), 0.15, 0.1)
    pressed = np.array([1.93, 2.0])  # 0.12 m from the wall: inside the keep-out
    # the free cells within 3 cells that the point can see are all on its side, cut off
    assert np.isinf(navfn.value(pressed, reach_cells=3))
    # without the obstacle cells the hop reaches the free space beyond the wall
    blind = NavigationFunction.over(navfn.free, frame, np.array([3.0, 2.0]), 0.1)
    assert blind.blocked is None and np.isfinite(blind.value(pressed, reach_cells=3))
