"""Sensor model, grid and batched integration on small hand-made cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid, logistic, logit
from dani_hil.mapping.integrate import SonarReadings, integrate, subcell_bins, table_set
from dani_hil.mapping.poses import (
    homogeneous,
    sensor_pose,
)
from dani_hil.mapping.sensor_model import (
    SensorModelParams,
    inverse_sensor_log_odds,
    misses_to_clear,
    servo_window_weights,
)

RES = 0.1
PARAMS = SensorModelParams()


def bucket_centre(res: float) -> float:
    """A sensor coordinate at the centre of sub-cell bucket 0: the polar table is exact there."""
    return 0.5 / subcell_bins(res) * res


def cell_polar(grid: OccupancyGrid, sx: float, sy: float, yaw: float):
    rows, cols = np.indices(grid.shape)
    cx, cy = grid.grid_to_world(rows, cols)
    r = np.hypot(cx - sx, cy - sy)
    th = (np.arctan2(cy - sy, cx - sx) - yaw + math.pi) % (2 * math.pi) - math.pi
    return r, th


def one(x: float, y: float, yaw: float, range_m: float, no_echo: bool = False) -> SonarReadings:
    return SonarReadings.from_arrays([x], [y], [yaw], [range_m], [no_echo])


def test_logistic_and_logit_are_inverse_and_fix_eq12_sign() -> None:
    p = np.array([0.12, 0.4, 0.5, 0.7, 0.97])
    assert np.allclose(logistic(logit(p)), p)
    assert logistic(2.0) == pytest.approx(1 - 1 / (1 + math.e**2))


def test_single_reading_matches_the_documented_profile() -> None:
    s = bucket_centre(RES)
    yaw, z = 0.3, 1.5
    grid = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(grid, one(s, s, yaw, z), PARAMS)
    r, th = cell_polar(grid, s, s, yaw)
    expected = inverse_sensor_log_odds(r, th, z, False, PARAMS, RES)
    got = grid.log_odds.astype(np.float64)
    # Cone edges are rounded to the 0.2° look-up step; compare away from them.
    away = np.abs(np.abs(th) - PARAMS.cone_half_width_rad) > math.radians(0.15)
    assert np.allclose(got[away], expected[away], atol=1e-5)
    assert np.count_nonzero(~np.isclose(got, expected, atol=1e-5)) <= 4
    # The shape of Fig. 6b along the axis: free, then the bump, then untouched.
    row, col = grid.world_to_grid(s + z * math.cos(yaw), s + z * math.sin(yaw))
    assert 0 < grid.log_odds[row, col] <= logit(0.5 + 0.2 * 0.8) + 1e-6
    row, col = grid.world_to_grid(s + 0.7 * math.cos(yaw), s + 0.7 * math.sin(yaw))
    assert grid.log_odds[row, col] == pytest.approx(PARAMS.l_miss)
    row, col = grid.world_to_grid(s + 2.2 * math.cos(yaw), s + 2.2 * math.sin(yaw))
    assert grid.log_odds[row, col] == 0.0
    # Outside the cone nothing changes.
    assert np.all(got[np.abs(th) > PARAMS.cone_half_width_rad + 0.01] == 0.0)


def test_two_d_model_keeps_the_bump_near_the_axis_and_one_d_raises_the_arc() -> None:
    s = bucket_centre(RES)
    counts = {}
    for model in ("gaussian_2d", "range_1d"):
        params = SensorModelParams(angular_model=model, cone_half_width_rad=math.radians(15))
        grid = OccupancyGrid.centered((0, 0), 3.0, RES)
        integrate(grid, one(s, s, 0.0, 2.0), params)
        r, th = cell_polar(grid, s, s, 0.0)
        occupied = grid.log_odds > 0
        counts[model] = int(occupied.sum())
        if model == "gaussian_2d":
            assert np.all(np.abs(th[occupied]) * r[occupied] < 0.2)
    assert counts["range_1d"] > 2.5 * counts["gaussian_2d"]


def test_no_echo_never_marks_occupied_and_frees_only_up_to_the_free_range() -> None:
    rng = np.random.default_rng(3)
    n = 300
    readings = SonarReadings.from_arrays(
        rng.uniform(-1, 1, n),
        rng.uniform(-1, 1, n),
        rng.uniform(-math.pi, math.pi, n),
        rng.uniform(0.2, 3.0, n),
        np.ones(n, bool),
    )
    grid = OccupancyGrid.centered((0, 0), 2.0, RES)
    integrate(grid, readings, PARAMS)
    assert grid.log_odds.max() <= 0.0
    assert grid.log_odds.min() < 0.0
    # A single no-echo reading: cells beyond no_echo_free_range_m stay unknown.
    s = bucket_centre(RES)
    grid = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(grid, one(s, s, 1.0, 3.0, no_echo=True), PARAMS)
    r, th = cell_polar(grid, s, s, 1.0)
    assert np.all(grid.log_odds[r > PARAMS.no_echo_free_range_m + 0.01] == 0.0)
    assert np.all(grid.log_odds[(r < 2.0) & (np.abs(th) < 0.1)] == pytest.approx(PARAMS.l_miss))
    # A range at or beyond max range counts as no echo even without the flag.
    grid2 = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(grid2, one(s, s, 1.0, PARAMS.max_range_m), PARAMS)
    assert np.array_equal(grid2.log_odds, grid.log_odds)


def wall_readings(sx: float, sy: float, wall_x: float, yaws: np.ndarray) -> SonarReadings:
    return SonarReadings.from_arrays(sx, sy, yaws, (wall_x - sx) / np.cos(yaws))


def test_a_wall_seen_from_two_poses() -> None:
    grid = OccupancyGrid.centered((0, 0), 4.5, RES)
    yaws = np.radians(np.arange(-30, 31, 3.0))
    integrate(grid, wall_readings(0.0, -0.4, 2.0, yaws), PARAMS)
    first = grid.log_odds.copy()
    integrate(grid, wall_readings(0.3, 0.5, 2.0, yaws), PARAMS)
    assert grid.log_odds.shape == first.shape
    rows, cols = np.nonzero(grid.log_odds > 0)
    cx, cy = grid.grid_to_world(rows, cols)
    assert rows.size > 10
    assert np.all(np.abs(cx - 2.0) <= 1.5 * RES)  # every occupied cell is on the wall
    # The second pose extends the wall upwards and reinforces the shared part.
    assert cy.max() > np.nonzero(first > 0)[0].max() * RES + grid.origin_xy_m[1]
    assert (grid.log_odds > first + 0.1).sum() > 0
    # Free space between the robot poses and the wall.
    row, col = grid.world_to_grid(1.0, 0.0)
    assert grid.log_odds[row, col] < logit(0.2)


def test_a_box_that_moves_away_clears_after_the_documented_number_of_misses() -> None:
    s = bucket_centre(RES)
    grid = OccupancyGrid.centered((0, 0), 4.0, RES)
    for _ in range(20):  # the box at 1.2 m ahead, seen until the cell saturates
        integrate(grid, one(s, s, 0.0, 1.2), PARAMS)
    row, col = grid.world_to_grid(s + 1.2, s)
    assert grid.log_odds[row, col] == pytest.approx(PARAMS.clamp_log_odds[1], abs=1e-5)
    n = misses_to_clear(PARAMS)
    assert n == 9  # logit(0.97) / -logit(0.4) = 8.6: the 9th miss clears it
    for i in range(1, n + 1):  # the box is gone: the wall behind it answers at 2.5 m
        integrate(grid, one(s, s, 0.0, 2.5), PARAMS)
        p = grid.probability()[row, col]
        assert (p < 0.5) == (i == n), (i, p)
    for _ in range(20):
        integrate(grid, one(s, s, 0.0, 2.5), PARAMS)
    assert grid.log_odds.min() >= PARAMS.clamp_log_odds[0] - 1e-6


def test_batch_equals_sequential_when_no_cell_reaches_a_clamp() -> None:
    rng = np.random.default_rng(7)
    n = 60
    x = np.repeat([0.013, 0.9, -0.55], n // 3)
    y = np.repeat([0.0, 0.31, -0.4], n // 3)
    readings = SonarReadings.from_arrays(
        x, y, rng.uniform(-3, 3, n), rng.uniform(0.3, 3.2, n), rng.random(n) < 0.2
    )
    wide = SensorModelParams(p_clamp_min=1e-6, p_clamp_max=1 - 1e-6)
    batch = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(batch, readings, wide)
    seq = OccupancyGrid.centered((0, 0), 4.0, RES)
    for i in range(n):
        integrate(seq, readings.select(np.array([i])), wide)
    assert batch.origin_xy_m == seq.origin_xy_m
    assert np.allclose(batch.log_odds, seq.log_odds, atol=1e-4)
    # With the default clamp the batch (summed, then clamped once) may differ, but never
    # leaves the clamp bounds.
    clamped = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(clamped, readings, PARAMS)
    lo, hi = PARAMS.clamp_log_odds
    assert clamped.log_odds.min() >= lo - 1e-6 and clamped.log_odds.max() <= hi + 1e-6


@pytest.mark.parametrize("res", [0.02, 0.1])
def test_moving_readings_in_one_batch_match_sequential(res: float) -> None:
    # 25 sensor positions: at 0.1 m they fall in more than FEW_BUCKETS sub-cell buckets, so
    # the batch takes the stacked-table path; one reading per call takes the single-table path.
    t = np.linspace(0, 1, 25)
    readings = SonarReadings.from_arrays(0.5 * t, 0.2 * t, 0.4 - t, np.full(25, 1.1))
    batch = OccupancyGrid.centered((0, 0), 4.0, res)
    integrate(batch, readings, PARAMS)
    seq = OccupancyGrid.centered((0, 0), 4.0, res)
    for i in range(25):
        integrate(seq, readings.select(np.array([i])), PARAMS)
    assert np.allclose(batch.log_odds, seq.log_odds, atol=1e-4)
    assert (batch.log_odds > 0).sum() > 5 and (batch.log_odds < 0).sum() > 20
    if res == 0.1:
        assert table_set.cache_info().currsize >= 1


def test_growth_keeps_world_coordinates() -> None:
    grid = OccupancyGrid.centered((0, 0), 0.5, RES)
    row, col = grid.world_to_grid(0.05, 0.05)
    grid.log_odds[row, col] = 1.5
    shape0, origin0 = grid.shape, grid.origin_xy_m
    integrate(grid, one(5.0, -4.0, 0.0, 1.0), PARAMS)
    assert grid.shape[0] > shape0[0] and grid.shape[1] > shape0[1]
    row, col = grid.world_to_grid(0.05, 0.05)
    assert grid.log_odds[row, col] == 1.5
    shift = (np.array(origin0) - np.array(grid.origin_xy_m)) / RES
    assert np.allclose(shift, np.round(shift))
    x0, _, x1, _ = grid.extent_m
    assert x0 <= 5.0 - PARAMS.max_range_m and x1 >= 5.0 + PARAMS.max_range_m


def test_world_grid_round_trip_and_conventions() -> None:
    grid = OccupancyGrid.empty(2.0, 1.0, RES, origin_xy_m=(-1.0, 3.0))
    assert grid.shape == (10, 20)
    row, col = grid.world_to_grid(-0.95, 3.95)
    assert (int(row), int(col)) == (9, 0)
    x, y = grid.grid_to_world(row, col)
    assert (float(x), float(y)) == pytest.approx((-0.95, 3.95))
    assert not grid.contains(*grid.world_to_grid(1.01, 3.5))
    with pytest.raises(ConfigError):
        OccupancyGrid.empty(1.0, 1.0, 0.0)


def test_sensor_pose_is_the_homogeneous_product_and_window_weights() -> None:
    rx, ry, ryaw, servo = 1.0, -2.0, 2.5, 0.4
    got = sensor_pose(rx, ry, ryaw, servo, mount_x_m=0.12, mount_y_m=-0.03)
    t = homogeneous(rx, ry, ryaw) @ homogeneous(0.12, -0.03, servo)
    assert float(got[0]) == pytest.approx(t[0, 2])
    assert float(got[1]) == pytest.approx(t[1, 2])
    assert float(got[2]) == pytest.approx(math.atan2(t[1, 0], t[0, 0]))
    w = servo_window_weights(np.radians([-30, -20, 0, 40, 41]), PARAMS)
    assert w.tolist() == [0.0, 1.0, 1.0, 1.0, 0.0]
    down = SensorModelParams(outside_window="downweight", outside_window_weight=0.25)
    assert servo_window_weights(np.radians([-30, 10]), down).tolist() == [0.25, 1.0]
    with pytest.raises(ConfigError):
        SensorModelParams(outside_window="ignore")  # type: ignore[arg-type]


def test_merging_two_robots_maps_adds_log_odds_on_the_common_lattice() -> None:
    from dani_hil.mapping.merge import merge_grids

    a = OccupancyGrid(np.full((2, 3), 0.5, np.float32), RES, (0.0, 0.0))
    b = OccupancyGrid(np.full((2, 2), -0.2, np.float32), RES, (0.2, 0.1))
    merged = merge_grids([a, b])
    assert merged.shape == (3, 4) and merged.origin_xy_m == pytest.approx((0.0, 0.0))
    row, col = merged.world_to_grid(0.25, 0.15)  # in both
    assert merged.log_odds[row, col] == pytest.approx(0.3)
    row, col = merged.world_to_grid(0.35, 0.25)  # only in b
    assert merged.log_odds[row, col] == pytest.approx(-0.2)
    assert merged.log_odds[2, 0] == 0.0  # in neither
    with pytest.raises(ConfigError):
        merge_grids([a, OccupancyGrid(np.zeros((1, 1), np.float32), RES, (0.05, 0.0))])
    with pytest.raises(ConfigError):
        merge_grids([a, OccupancyGrid(np.zeros((1, 1), np.float32), 0.05, (0.0, 0.0))])


def test_warm_up_builds_the_tables_integrate_uses() -> None:
    from dani_hil.mapping.integrate import polar_table, warm_up

    params = SensorModelParams(max_range_m=1.0, no_echo_free_range_m=1.0)
    warm_up(0.2, params)
    before = polar_table.cache_info().misses
    grid = OccupancyGrid.centered((0, 0), 2.0, 0.2)
    integrate(grid, SonarReadings.from_arrays([0.01, 0.13], [0.02, 0.17], [0.0, 1.0], 0.8), params)
    assert polar_table.cache_info().misses == before


def test_a_narrower_free_cone_frees_only_about_the_axis_and_keeps_the_bump_arc() -> None:
    s = bucket_centre(RES)
    yaw, z = 0.3, 2.0
    params = SensorModelParams(free_half_width_rad=math.radians(3.0))
    grid = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(grid, one(s, s, yaw, z), params)
    r, th = cell_polar(grid, s, s, yaw)
    expected = inverse_sensor_log_odds(r, th, z, False, params, RES)
    got = grid.log_odds.astype(np.float64)
    edge = np.abs(th)
    away = np.minimum(np.abs(edge - math.radians(3.0)), np.abs(edge - math.radians(7.5)))
    assert np.allclose(got[away > 0.003], expected[away > 0.003], atol=1e-5)
    free = got < 0
    assert free.any() and np.all(np.abs(th[free]) <= math.radians(3.2))
    # between the free cone and the cone's edge: untouched before the bump
    band = (np.abs(th) > math.radians(3.2)) & (np.abs(th) < math.radians(7.3)) & (r < 1.5)
    assert band.any() and np.all(got[band] == 0.0)
    # the bump is the whole cone's: the same as without the narrower free cone
    wide = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(wide, one(s, s, yaw, z), SensorModelParams())
    assert np.array_equal(grid.log_odds > 0, wide.log_odds > 0)
    # no echo: the same free cone
    grid = OccupancyGrid.centered((0, 0), 4.0, RES)
    integrate(grid, one(s, s, yaw, 3.0, no_echo=True), params)
    assert np.all(np.abs(th[grid.log_odds < 0]) <= math.radians(3.2))
    # a soft edge: the band gets that share of a miss, for a sweep from one cell too
    soft = SensorModelParams(free_half_width_rad=math.radians(3.0), free_edge_weight=0.5)
    yaws = np.radians(np.arange(-30.0, 31.0, 3.0))
    at = np.full(yaws.size, s)
    no_echo = np.zeros(yaws.size, bool)
    sweep = SonarReadings.from_arrays(at, at, yaws, np.full(yaws.size, 2.0), no_echo)
    for readings in (one(s, s, yaw, z), sweep, sweep.select(np.arange(yaws.size) % 2 == 0)):
        grid = OccupancyGrid.centered((0, 0), 4.0, RES)
        integrate(grid, readings, soft)
        expected = np.zeros(grid.shape)
        for i in range(len(readings)):
            r, th = cell_polar(grid, s, s, float(readings.yaw_rad[i]))
            expected += inverse_sensor_log_odds(r, th, 2.0, False, soft, RES)
        # cone edges are rounded to the 0.2° look-up step
        wrong = np.count_nonzero(~np.isclose(grid.log_odds, expected, atol=1e-4))
        assert wrong <= len(readings) + 2
        assert np.any(np.isclose(grid.log_odds, 0.5 * soft.l_miss, atol=1e-5))
    with pytest.raises(ConfigError, match="free_half_width_rad"):
        SensorModelParams(free_half_width_rad=math.radians(8.0))


def test_a_free_cone_as_wide_as_the_cone_is_the_plain_model() -> None:
    # no band between the free cone and the cone's edge: the edge weight must not apply
    s = bucket_centre(RES)
    same = SensorModelParams(free_half_width_rad=math.radians(7.5), free_edge_weight=0.5)
    for readings in (one(s, s, 0.3, 2.0), one(0.37, -0.21, 1.1, 1.4)):
        grid, plain = (
            OccupancyGrid.centered((0, 0), 4.0, RES),
            OccupancyGrid.centered((0, 0), 4.0, RES),
        )
        integrate(grid, readings, same)
        integrate(plain, readings, SensorModelParams())
        assert np.array_equal(grid.log_odds, plain.log_odds)
