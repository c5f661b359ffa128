"""The planner's cached and batched paths give what a full computation gives: the navigation
function updated on its kept graph after random map edits equals a fresh build (bit for bit, and
a plain Dijkstra on small maps), and the choice rule's one batched potential call equals one
call per candidate."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from dani_hil.mission.settings import MissionSettings
from dani_hil.planning import (
    GridFrame,
    Navigator,
    NearestObstacles,
    PlannerParams,
    candidate_headings,
    choose_heading,
    free_space,
    motion_is_safe,
    obstacle_mask,
    safe_steps,
)
from dani_hil.planning.navfn import _BOTH_WAYS, GoalGraph, NavigationFunction, _goal_seeds

RES = 0.1


def plain_dijkstra(
    free: np.ndarray, frame: GridFrame, goal: np.ndarray, reach_m: float
) -> np.ndarray:
    """The navigation function's distances by a textbook Dijkstra on the 16-neighbourhood."""
    h, w = free.shape
    seeds, seed_cells = _goal_seeds(free, frame, goal, reach_m)
    dist = np.full((h, w), np.inf)
    heap = [(float(d), int(s) // w, int(s) % w) for s, d in zip(seeds, seed_cells, strict=True)]
    heapq.heapify(heap)
    while heap:
        d, r, c = heapq.heappop(heap)
        if d >= dist[r, c]:
            continue
        dist[r, c] = d
        for dr, dc, via in _BOTH_WAYS:
            cells = [(r + dr, c + dc)] + [(r + vr, c + vc) for vr, vc in via]
            if all(0 <= y < h and 0 <= x < w and free[y, x] for y, x in cells):
                heapq.heappush(heap, (d + math.hypot(dr, dc), r + dr, c + dc))
    out: np.ndarray = dist * frame.resolution_m
    return out


def random_edit(rng: np.random.Generator, mask: np.ndarray, goal_cell: tuple[int, int]) -> None:
    """Obstacle cells added or cleared in a small patch, in place; at the goal, now and then,
    half of the time a patch that closes it, half of the time one that opens it again."""
    h, w = mask.shape
    at_goal = rng.random() < 0.1
    r, c = goal_cell if at_goal else (int(rng.integers(0, h)), int(rng.integers(0, w)))
    near_goal = max(abs(r - goal_cell[0]), abs(c - goal_cell[1])) < 8
    kind = rng.random()
    if at_goal or near_goal:  # close the goal with a small patch, open it with a large one
        size = 1 if at_goal and kind < 0.5 else 4
        mask[max(r - size, 0) : r + size, max(c - size, 0) : c + size] = at_goal and kind < 0.5
        return
    size = int(rng.integers(1, 4))
    patch = mask[max(r - size, 0) : r + size, max(c - size, 0) : c + size]
    if kind < 0.5:
        patch |= rng.random(patch.shape) < 0.2  # new obstacle cells
    elif kind < 0.9:
        patch[...] = False  # cleared cells
    else:
        patch ^= rng.random(patch.shape) < 0.3  # both


@pytest.mark.parametrize("seed", range(6))
def test_updated_navigation_function_equals_a_full_rebuild_after_random_edits(seed: int) -> None:
    rng = np.random.default_rng(seed)
    h, w = 30, 45
    mask = rng.random((h, w)) < 0.01
    mask[0, :] = mask[-1, :] = mask[:, 0] = mask[:, -1] = True
    frame = GridFrame(RES, -1.0, 0.5, h, w)
    col, row = rng.integers(5, w - 5), rng.integers(5, h - 5)
    goal = np.array([-1.0 + 0.1 * col + 0.03, 0.5 + 0.1 * row])
    goal_cell = tuple(int(v) for v in frame.cells_of(goal))
    keep_out, reach = 0.15, 0.15
    graph = GoalGraph(free_space(mask, frame, keep_out), frame, goal, reach)
    graph.distance_m()
    repaired = 0
    for step in range(60):
        random_edit(rng, mask, goal_cell)  # type: ignore[arg-type]
        free = free_space(mask, frame, keep_out)
        before = graph.free.copy()
        assert graph.update(free) == (not np.array_equal(before, free))
        repaired += graph._solved is not None and not np.array_equal(before, free)
        fresh = NavigationFunction.over(free, frame, goal, reach).distance_m
        assert np.array_equal(graph.distance_m(), fresh), f"step {step}"
        if step % 10 == 0:
            assert np.array_equal(fresh, plain_dijkstra(free, frame, goal, reach))
    assert repaired >= 5  # walls found (cells lost only): repaired, not searched again


def test_an_unchanged_free_space_is_not_an_update_and_a_closed_goal_is_unreachable() -> None:
    mask = np.zeros((20, 20), dtype=bool)
    frame = GridFrame(RES, 0.0, 0.0, 20, 20)
    goal = np.array([1.05, 1.05])
    graph = GoalGraph(free_space(mask, frame, 0.15), frame, goal, 0.1)
    assert not graph.update(free_space(mask, frame, 0.15))
    mask[8:13, 8:13] = True  # the goal inside an obstacle: no seed left
    assert graph.update(free_space(mask, frame, 0.15))
    assert np.isinf(graph.distance_m()).all()
    mask[8:13, 8:13] = False
    graph.update(free_space(mask, frame, 0.15))
    assert np.array_equal(graph.distance_m(), plain_dijkstra(graph.free, frame, goal, 0.1))


def corridor_scene() -> tuple[np.ndarray, GridFrame, np.ndarray, np.ndarray]:
    """A room with a wall stub near the robot and the goal behind it."""
    grid = np.full((40, 60), 0.1)
    grid[0, :] = grid[-1, :] = grid[:, 0] = grid[:, -1] = 0.95
    grid[10:25, 22] = 0.95
    frame = GridFrame.of(grid, RES, (0.0, 0.0))
    return grid, frame, np.array([1.83, 1.71]), np.array([4.5, 2.0])


@pytest.mark.parametrize("reach_cells", [1, 4])
def test_batched_choice_equals_one_potential_call_per_candidate(reach_cells: int) -> None:
    grid, frame, here, goal = corridor_scene()
    params = PlannerParams()
    mask = obstacle_mask(grid, params)
    navfn = NavigationFunction.build(mask, frame, goal, params.keep_out_m, 0.1)
    obstacles = NearestObstacles.around(mask, frame, here, 1.2)

    def potential(points: np.ndarray) -> np.ndarray:
        dist, _ = obstacles.query(points)
        d = navfn.value(points, reach_cells=reach_cells)
        return 0.5 * d * d + 1.0 / np.maximum(dist, 1e-3)

    for yaw, count, fov in [(0.3, 37, math.pi), (-2.0, 72, 2 * math.pi)]:
        headings = candidate_headings(yaw, count, fov)
        choice = choose_heading(potential, obstacles, here, headings, 0.1, params)
        one_by_one = np.array([potential(t[None, :])[0] for t in choice.targets_xy_m])
        assert np.array_equal(choice.potentials, np.where(choice.safe, one_by_one, np.inf))
        assert choice.current_potential == potential(here[None, :])[0]
        assert choice.best == (int(np.argmin(choice.potentials)) if choice.safe.any() else None)


def test_navigator_on_a_changing_map_decides_as_one_that_rebuilds_everything() -> None:
    """The kept graph against a navigator whose caches are dropped before every plan."""
    grid, _, here, goal = corridor_scene()
    params = MissionSettings(goal_xy_m=(0.0, 0.0)).planner
    kept, fresh = Navigator(params), Navigator(params)
    rng = np.random.default_rng(3)
    pose = (float(here[0]), float(here[1]), 0.0)
    goal_xy = (float(goal[0]), float(goal[1]))
    distances: list[np.ndarray] = []  # each navigation function the kept navigator followed
    for _ in range(80):
        for _ in range(int(rng.integers(0, 3))):  # a few cells change between plans
            r, c = int(rng.integers(1, 39)), int(rng.integers(1, 59))
            grid[r, c] = 0.95 if rng.random() < 0.7 else 0.1
        fresh._built.clear()
        fresh._free.clear()
        decision = kept.step(grid, RES, (0.0, 0.0), pose, goal_xy)
        assert decision == fresh.step(grid, RES, (0.0, 0.0), pose, goal_xy)
        followed = kept._built[False][1].distance_m
        if not any(d is followed for d in distances):
            distances.append(followed)
        if decision.terminal:
            break
        assert decision.target_xy_m is not None and decision.heading_rad is not None
        pose = (*decision.target_xy_m, decision.heading_rad)
    assert len(distances) > 10  # the map changed under it, and so did its graph


def test_motion_check_on_its_window_of_the_mask_equals_the_check_on_the_whole_mask() -> None:
    rng = np.random.default_rng(5)
    params = MissionSettings(goal_xy_m=(0.0, 0.0)).planner
    grid = np.where(rng.random((40, 60)) < 0.05, 0.95, 0.1)
    frame = GridFrame.of(grid, RES, (-0.3, 0.2))
    verdicts = []
    for _ in range(200):
        xy = (float(rng.uniform(-0.5, 6.0)), float(rng.uniform(0.0, 4.4)))
        heading, distance = float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(-0.3, 0.4))
        got = motion_is_safe(grid, RES, (-0.3, 0.2), xy, heading, distance, params)
        start = np.array(xy)
        end = start + distance * np.array([math.cos(heading), math.sin(heading)])
        whole = NearestObstacles.around(obstacle_mask(grid, params), frame, start,
                                        abs(distance) + params.keep_out_m)  # fmt: skip
        assert got == bool(safe_steps(whole, start, end[None, :], params)[0])
        verdicts.append(got)
    assert 20 < sum(verdicts) < 180  # both verdicts were checked
