"""Readings that look through a known wall, and the reported map rebuilt without them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dani_hil.errors import LocalError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.occlusion import (
    grazes_extensions,
    looks_through_walls,
    merge_extensions,
    wall_end_caps,
    wall_extensions,
)
from dani_hil.mapping.reported import ReportedMap
from dani_hil.mapping.sensor_model import SensorModelParams
from dani_hil.mapping.sonar_batch import fuse_batch
from dani_hil.mission.mapper import place_readings, sensor_model_params
from dani_hil.mission.settings import MissionSettings, replace_settings
from dani_hil.protocol import SonarStatus
from dani_hil.robot.config import RobotConfig

RES = 0.1


def rebuild(
    log: ReportedMap,
    live: OccupancyGrid,
    config: RobotConfig,
    model: SensorModelParams,
    no_echo_model: SensorModelParams | None,
    settings: MissionSettings,
) -> tuple[OccupancyGrid, int]:
    """``log.rebuild`` as the mission calls it (``MissionMapper.reported_grid``)."""
    return log.rebuild(live, model, no_echo_model, settings.reported_map,
                       0.5 * config.sonar_model.beam_width_rad,
                       0.5 * settings.planner.robot_radius_m)  # fmt: skip


def cells(
    x_lo_m: float, x_hi_m: float, y_lo_m: float, y_hi_m: float, log_odds: float = 3.0
) -> OccupancyGrid:
    """A 4 x 4 m reference around the origin holding a wall over a rectangle of cells."""
    grid = OccupancyGrid(np.zeros((40, 40), np.float32), RES, (-2.0, -2.0))
    rows = slice(round((y_lo_m + 2.0) / RES), round((y_hi_m + 2.0) / RES))
    cols = slice(round((x_lo_m + 2.0) / RES), round((x_hi_m + 2.0) / RES))
    grid.log_odds[rows, cols] = log_odds
    return grid


def test_a_ray_through_a_wall_before_the_free_part_ends_looks_through_it() -> None:
    grid = cells(1.0, 1.1, -1.0, 1.0)  # a wall column 1 m ahead
    got = looks_through_walls(
        grid, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, math.pi], [2.0, 0.8, 2.0], [0.0], 2.0
    )
    # through the wall; stops short of it; looks the other way
    assert got.tolist() == [True, False, False]


def test_the_cone_edge_sees_a_wall_the_axis_misses() -> None:
    grid = cells(1.5, 1.6, -0.4, -0.2)  # below the axis: the -8 deg edge crosses it at y=-0.21
    edges = np.radians([-8.0, 0.0, 8.0])
    assert not looks_through_walls(grid, [0.0], [0.0], [0.0], [2.5], [0.0], 2.0)[0]
    assert looks_through_walls(grid, [0.0], [0.0], [0.0], [2.5], edges, 2.0)[0]


def test_a_weak_cell_is_not_a_wall_and_outside_the_grid_is_unknown() -> None:
    weak = cells(1.0, 1.1, -1.0, 1.0, log_odds=1.5)  # one echo, not two
    assert not looks_through_walls(weak, [0.0], [0.0], [0.0], [2.0], [0.0], 2.0)[0]
    assert not looks_through_walls(weak, [5.0], [5.0], [0.0], [2.9], [0.0], 2.0)[0]


def _fuse(
    grid: OccupancyGrid,
    log: ReportedMap,
    ranges: list[float],
    yaw: float = 0.0,
    at: tuple[float, float] = (0.0, 0.0),
) -> None:
    """Readings from ``at`` on the beam axis ``yaw`` (the servo at 0), one batch."""
    config = RobotConfig()
    model = sensor_model_params(config, MissionSettings.build(goal_xy_m=(1.0, 0.0)))
    n = len(ranges)
    poses = np.tile([at[0], at[1], yaw], (n, 1))
    sigma, servo = np.zeros(n), np.zeros(n)
    rng = np.array(ranges)
    status = np.full(n, int(SonarStatus.OK))
    batch = place_readings(poses, sigma, servo, rng, status, config, model)
    fuse_batch(grid, batch, model, None)
    log.add(batch)


def test_the_beam_edge_near_the_echo_is_a_corner_well_before_it_a_wall_looked_through() -> None:
    log = ReportedMap()
    _fuse(OccupancyGrid.centered((0.0, 0.0), 1.0, RES), log, [1.5])
    # The free part ends about 1.35 m out. The 7.5 deg edge enters these cells at 1.01 m, within
    # CORNER_MARGIN_M of that end: the corner the echo came from.
    _, dropped = _rebuild(cells(1.0, 1.4, 0.1, 0.3), log)
    assert dropped == 0
    # It enters these at 0.77 m, well before the end (the axis passes both below them).
    _, dropped = _rebuild(cells(0.4, 0.9, 0.1, 0.2), log)
    assert dropped == 1


def _rebuild(
    live: OccupancyGrid, log: ReportedMap, extension_m: float | None = None
) -> tuple[OccupancyGrid, int]:
    config = RobotConfig()
    settings = MissionSettings.build(
        goal_xy_m=(1.0, 0.0), wall_extension_m=extension_m, explained_silence_margin_m=None
    )
    model = sensor_model_params(config, settings)
    return rebuild(log, live, config, model, None, settings)


def test_with_nothing_left_out_the_rebuild_is_the_live_grid() -> None:
    live = OccupancyGrid.centered((0.0, 0.0), 1.0, RES)
    log = ReportedMap()
    _fuse(live, log, [1.0, 1.02])
    _fuse(live, log, [1.5], yaw=math.pi / 2)
    _fuse(live, log, [0.98, 1.01, 1.0])
    rebuilt, dropped = _rebuild(live, log)
    assert dropped == 0
    assert rebuilt.origin_xy_m == live.origin_xy_m
    np.testing.assert_array_equal(rebuilt.log_odds, live.log_odds)


def test_a_ghost_through_a_wall_is_left_out_of_the_reported_map() -> None:
    live = OccupancyGrid.centered((0.0, 0.0), 1.0, RES)
    log = ReportedMap()
    probe = OccupancyGrid.centered((0.0, 0.0), 1.0, RES)
    _fuse(probe, ReportedMap(), [1.0])
    row, col = np.unravel_index(np.argmax(probe.log_odds), probe.shape)  # the echo's cell
    _fuse(live, log, [1.0] * 6)  # a wall about 1 m ahead
    _fuse(live, log, [2.0] * 3)  # mirror bounces from beyond it
    _fuse(live, log, [1.0] * 6)  # the wall seen again
    wall = (np.array([row]), np.array([col]))
    behind = live.world_to_grid(1.6, 0.0)
    assert live.log_odds[behind] < 0  # the ghosts cleared the room behind the wall
    rebuilt, dropped = _rebuild(live, log)
    assert dropped == 3
    assert rebuilt.log_odds[wall] >= live.log_odds[wall] > 2.0
    assert rebuilt.log_odds[behind] == 0.0  # unknown again
    assert rebuilt.log_odds[live.world_to_grid(0.5, 0.0)] < 0  # the room before it stays free


def _centres(grid: OccupancyGrid, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(mask)
    x = grid.origin_xy_m[0] + (cols + 0.5) * grid.resolution_m
    y = grid.origin_xy_m[1] + (rows + 0.5) * grid.resolution_m
    return np.round(x, 2), np.round(y, 2)


WALL_ROW = (-1.5, 0.0, 0.5, 0.6)  # one row of cells along y = 0.55, from x = -1.5 to 0


def test_a_straight_wall_is_continued_along_its_own_line() -> None:
    live = cells(*WALL_ROW)
    ext = wall_extensions(live, 2.0, 0.5)
    x, y = _centres(live, ext.mask)
    assert set(y.tolist()) == {0.55}  # on the wall's line, never beside it
    past_end = x > 0.0
    # past the open end by up to 0.5 m (from the last cells that have a direction), and past
    # the other end toward the grid's edge
    assert past_end.any() and x.max() <= 0.5 and (x < -1.5).any()
    assert not ((x > -1.5) & (x < 0.0)).any()  # the wall's own cells are not extensions
    along = np.mod(ext.direction_rad[ext.mask], math.pi)
    assert np.all(np.minimum(along, math.pi - along) < 1e-9)  # the line runs along x


def test_a_continuation_ends_where_the_robot_drove() -> None:
    live = cells(*WALL_ROW)
    passed = np.zeros(live.log_odds.shape, np.bool_)
    passed[live.world_to_grid(0.25, 0.55)] = True  # the robot crossed the line at x = 0.25
    x, _ = _centres(live, wall_extensions(live, 2.0, 1.0, passed).mask)
    past_end = x[x > 0.0]
    assert past_end.size and past_end.max() < 0.25  # not on the path, nor beyond it
    x_free, _ = _centres(live, wall_extensions(live, 2.0, 1.0).mask)
    assert x_free.max() > 0.7  # no path: a metre from the last cells that have a direction


def test_a_continuation_reaches_a_wall_across_its_line_as_a_corner() -> None:
    live = cells(*WALL_ROW)
    cross_y = np.linspace(0.85, 1.55, 8)  # a cross wall at x = 1.85 that ends 0.3 m short of
    live.log_odds[live.world_to_grid(np.full(8, 1.85), cross_y)] = 3.0  # the line, y = 0.55
    live.log_odds[live.world_to_grid(np.array([0.95, 1.05]), np.full(2, 0.55))] = 3.0  # a stub
    ext = wall_extensions(live, 2.0, 0.5, corner_reach_m=2.5)
    x, y = _centres(live, ext.mask)
    on_line = y == 0.55
    # past the stub, up to the cross wall's own continuation (x = 1.85, in it), no further
    reached = set(np.round(x[on_line & (x > 0.5)], 2).tolist())
    assert reached == set(np.round(np.arange(0.55, 1.9, 0.1), 2).tolist()) - {0.95, 1.05}
    # a reach shorter than the gap: the line ends at its own 0.5 m
    x_short, y_short = _centres(live, wall_extensions(live, 2.0, 0.5, corner_reach_m=1.5).mask)
    assert x_short[(y_short == 0.55) & (x_short < 1.8)].max() <= 0.5
    # with nothing across the line within reach, the continuation ends at its own 0.5 m too
    alone = cells(*WALL_ROW)
    x_alone, _ = _centres(alone, wall_extensions(alone, 2.0, 0.5, corner_reach_m=2.5).mask)
    assert x_alone.max() <= 0.5


def test_a_stub_of_four_cells_is_continued_and_of_three_is_not() -> None:
    four = wall_extensions(cells(0.0, 0.1, 0.0, 0.4), 2.0, 0.5)  # a column of 4 cells
    _, y = _centres(cells(0.0, 0.1, 0.0, 0.4), four.mask)
    assert y.max() > 0.6 and y.min() < -0.2  # up and down its own line
    assert not wall_extensions(cells(0.0, 0.1, 0.0, 0.3), 2.0, 0.5).mask.any()


FREE_LOG_ODDS = -1.4  # p 0.196: the map files' free threshold


def box_seen_from_above() -> OccupancyGrid:
    """A box's top face (one row of five cells along y = 0.55, x = 0 .. 0.5) the robot saw from
    above: free above it and beyond its ends, unknown below it (inside the box)."""
    live = cells(-1.0, 1.5, 0.6, 1.5, log_odds=-2.0)  # seen free above the face
    live.log_odds[live.world_to_grid(np.full(10, -0.55), np.linspace(-0.95, -0.05, 10))] = -2.0
    live.log_odds[:, 30:] = -2.0  # and far right of the box, where the robot drove past
    live.log_odds[slice(25, 26), slice(20, 25)] = 3.0  # the face: row y = 0.55, x = 0 .. 0.5
    return live


def test_a_face_seen_from_one_side_gets_caps_at_its_ends_on_the_hidden_side() -> None:
    live = box_seen_from_above()
    caps = wall_end_caps(live, 2.0, FREE_LOG_ODDS, 0.4)
    x, y = _centres(live, caps.mask)
    # two caps, down from both ends (x = 0.05 and 0.45) into the box, 0.4 m long
    assert set(x.tolist()) == {0.05, 0.45}
    assert set(y.tolist()) == {0.45, 0.35, 0.25, 0.15}
    along = np.mod(caps.direction_rad[caps.mask], math.pi)
    assert np.allclose(along, 0.5 * math.pi)  # the caps run along y
    # a reading down the box's side at a shallow incidence grazes a cap, one across it does not
    down = grazes_extensions(live, caps, [0.46, -0.5], [0.9, 0.3], [-math.pi / 2 - 0.05, 0.0],
                             [1.2, 1.2], math.radians(40.0))  # fmt: skip
    assert down.tolist() == [True, False]


def test_a_wall_seen_from_both_sides_or_reaching_the_path_gets_no_cap_there() -> None:
    both = box_seen_from_above()
    both.log_odds[0:25, 0:30] = -2.0  # the space below the face is seen free too: a thin wall
    assert not wall_end_caps(both, 2.0, FREE_LOG_ODDS, 0.4).mask.any()
    live = box_seen_from_above()
    passed = np.zeros(live.log_odds.shape, np.bool_)
    passed[live.world_to_grid(0.45, 0.25)] = True  # the robot drove through (0.45, 0.25)
    live.log_odds[live.world_to_grid(0.05, 0.25)] = 3.0  # and the box's far corner echoed
    x, y = _centres(live, wall_end_caps(live, 2.0, FREE_LOG_ODDS, 0.4, passed).mask)
    got = sorted(zip(x.tolist(), y.tolist(), strict=True))
    assert got == [(0.05, 0.35), (0.05, 0.45), (0.45, 0.35), (0.45, 0.45)]


def test_caps_on_an_empty_map_a_blob_and_a_wall_on_the_grids_edge() -> None:
    assert not wall_end_caps(cells(0.0, 0.0, 0.0, 0.0), 2.0, FREE_LOG_ODDS, 0.5).mask.any()
    assert not wall_end_caps(cells(0.0, 0.5, 0.0, 0.5), 2.0, FREE_LOG_ODDS, 0.5).mask.any()
    edge = cells(-2.0, -1.5, -2.0, 1.9, log_odds=-2.0)  # free along the left edge ...
    edge.log_odds[0, 0:5] = 3.0  # ... and a wall on the bottom row, seen from above
    caps = wall_end_caps(edge, 2.0, FREE_LOG_ODDS, 0.5)
    assert not caps.mask.any()  # its hidden side is off the grid


def test_merged_extensions_keep_the_first_direction_where_both_hold_a_cell() -> None:
    live = box_seen_from_above()
    line = wall_extensions(live, 2.0, 0.5)
    caps = wall_end_caps(live, 2.0, FREE_LOG_ODDS, 0.4)
    both = merge_extensions(line, caps)
    assert np.array_equal(both.mask, line.mask | caps.mask)
    assert np.array_equal(both.direction_rad[line.mask], line.direction_rad[line.mask])
    only_caps = caps.mask & ~line.mask
    assert only_caps.any()
    assert np.array_equal(both.direction_rad[only_caps], caps.direction_rad[only_caps])


def test_the_rebuild_keeps_a_grazing_reading_past_where_the_robot_crossed_the_line() -> None:
    live = cells(*WALL_ROW)
    log, probe = ReportedMap(), OccupancyGrid.centered((0.0, 0.0), 2.0, RES)
    # from (-0.2, 0) at 45 deg the axis crosses the wall's line (y = 0.55) at x = 0.35, at 45
    # deg of incidence (its edges pass the wall's end); later the robot stands on that line at
    # x = 0.05, looking up it
    _fuse(probe, log, [1.5], yaw=math.pi / 4, at=(-0.2, 0.0))
    _fuse(probe, log, [0.3], yaw=math.pi / 2, at=(0.05, 0.55))
    config = RobotConfig()
    settings = MissionSettings.build(goal_xy_m=(1.0, 0.0), explained_silence_margin_m=None)
    model = sensor_model_params(config, settings)
    no_path = replace_settings(settings, wall_extension_ends_on_path=False)
    assert rebuild(log, live, config, model, None, no_path)[1] == 1  # it grazes
    assert rebuild(log, live, config, model, None, settings)[1] == 0  # no wall past x = 0


def test_a_blob_or_a_weak_wall_is_not_continued() -> None:
    assert not wall_extensions(cells(0.0, 0.5, 0.0, 0.5), 2.0, 1.0).mask.any()
    assert not wall_extensions(cells(*WALL_ROW, log_odds=1.5), 2.0, 1.0).mask.any()
    assert not wall_extensions(cells(*WALL_ROW), 2.0, 0.0).mask.any()


def test_a_beam_that_crosses_the_continuation_at_a_shallow_incidence_grazes_it() -> None:
    live = cells(*WALL_ROW)
    ext = wall_extensions(live, 2.0, 0.5)
    # from (-0.4, 0) at 45 deg the axis crosses y = 0.55 at x = 0.15, 0.78 m out: 45 deg of
    # incidence; from (0.15, 0) straight up it meets the same cell head-on
    x, y = [-0.4, 0.15, -0.4], [0.0, 0.0, 0.0]
    yaw = [math.pi / 4, math.pi / 2, math.pi / 4]
    got = grazes_extensions(live, ext, x, y, yaw, [1.5, 1.5, 0.6], math.radians(40.0))
    # grazing; head-on (a wall there would have echoed); its free part ends before the line
    assert got.tolist() == [True, False, False]


def test_an_edge_of_the_beam_that_grazes_the_continuation_counts_too() -> None:
    live = cells(*WALL_ROW)
    ext = wall_extensions(live, 2.0, 0.5)
    # from (-1, 0) at 15 deg the axis crosses y = 0.55 at x = 1.05, past the continuation; the
    # edge at +7.5 deg crosses it at x = 0.33, 1.44 m out, at 67.5 deg of incidence
    x, y, yaw = [-1.0, -1.0], [0.0, 0.0], math.radians(15.0)
    edges = np.radians([-7.5, 0.0, 7.5])
    shallow = math.radians(40.0)
    assert grazes_extensions(live, ext, x, y, yaw, [2.0, 1.2], shallow).tolist() == [False] * 2
    # with the edges: the free part that reaches the crossing grazes, the shorter one does not
    got = grazes_extensions(live, ext, x, y, yaw, [2.0, 1.2], shallow, edges)
    assert got.tolist() == [True, False]
    # the reported map tests the sonar's beam edges (7.5 deg) as well as its axis
    log = ReportedMap()
    _fuse(OccupancyGrid.centered((0.0, 0.0), 2.0, RES), log, [2.2], yaw=yaw, at=(-1.0, 0.0))
    assert _rebuild(live, log)[1] == 0
    assert _rebuild(live, log, extension_m=0.5)[1] == 1


def test_the_rebuild_leaves_out_a_beam_that_grazed_a_walls_continuation() -> None:
    live = cells(*WALL_ROW)
    log = ReportedMap()
    probe = OccupancyGrid.centered((0.0, 0.0), 1.0, RES)
    # the axis crosses the wall's line at x = 0.55, past its end; the beam's edges miss it too
    _fuse(probe, log, [1.5, 1.5], yaw=math.pi / 4, at=(0.0, 0.0))
    assert _rebuild(live, log)[1] == 0
    rebuilt, dropped = _rebuild(live, log, extension_m=1.0)
    assert dropped == 2
    assert not rebuilt.log_odds.any()  # nothing else was fused


def test_the_rebuild_leaves_out_a_beam_down_a_box_side_it_never_heard() -> None:
    live = box_seen_from_above()
    log = ReportedMap()
    probe = OccupancyGrid.centered((0.0, 0.0), 2.0, RES)
    # from above right of the box, down past its right end into its side (x = 0.5): the axis
    # meets the side at y = 0.17 at 73 deg of incidence and the beam's far edge at y = 0.44,
    # while the near edge passes the face's end cell; the echo comes from below the box
    _fuse(probe, log, [1.4], yaw=math.atan2(-1.0, -0.3), at=(0.75, 1.0))
    config = RobotConfig()
    settings = MissionSettings.build(
        goal_xy_m=(1.0, 0.0), explained_silence_margin_m=None, wall_end_cap_m=None
    )
    model = sensor_model_params(config, settings)
    assert rebuild(log, live, config, model, None, settings)[1] == 0
    capped = replace_settings(settings, wall_end_cap_m=0.5)  # the default
    rebuilt, dropped = rebuild(log, live, config, model, None, capped)
    assert dropped == 1
    assert not rebuilt.log_odds.any()


def _rebuild_silent(live: OccupancyGrid, yaw: float, margin_m: float | None) -> OccupancyGrid:
    """One NO_ECHO reading from (0, 0.05) (a row of cell centres) along ``yaw``, fused and
    rebuilt on ``live``."""
    config = RobotConfig()
    settings = MissionSettings.build(goal_xy_m=(1.0, 0.0))
    model = sensor_model_params(config, settings)
    quiet = replace(model, no_echo_free_range_m=settings.sensor.no_echo_free_range_m)
    log = ReportedMap()
    poses, sigma, servo = np.array([[0.0, 0.05, yaw]]), np.zeros(1), np.zeros(1)
    rng, status = np.array([model.max_range_m]), np.array([int(SonarStatus.NO_ECHO)])
    probe = OccupancyGrid.centered((0.0, 0.0), 2.0, RES)
    batch = place_readings(poses, sigma, servo, rng, status, config, model)
    fuse_batch(probe, batch, model, quiet)
    log.add(batch)
    s = replace_settings(settings, wall_extension_m=1.1, explained_silence_margin_m=margin_m)
    rebuilt, _ = rebuild(log, live, config, model, quiet, s)
    return rebuilt


def test_a_silence_explained_by_a_wall_on_its_axis_clears_up_to_that_wall() -> None:
    live = cells(1.5, 1.6, -1.0, 1.0)  # a wall across the axis, 1.5 m out

    def at(grid: OccupancyGrid, x_m: float) -> float:
        return float(grid.log_odds[grid.world_to_grid(x_m, 0.05)])

    plain = _rebuild_silent(live, 0.0, None)
    assert at(plain, 0.3) < 0 and at(plain, 0.9) == 0  # the near range, 0.6 m
    explained = _rebuild_silent(live, 0.0, 0.3)
    assert at(explained, 0.3) == at(plain, 0.3)
    assert at(explained, 0.9) < 0 and at(explained, 1.15) < 0  # up to 0.3 m before the wall
    assert at(explained, 1.35) == 0 and at(explained, 1.55) == 0
    # no wall on the axis (it points away from the wall): the near range only
    away = _rebuild_silent(live, math.pi, 0.3)
    assert (away.log_odds < 0).sum() == (plain.log_odds < 0).sum()
    assert at(away, -0.3) < 0 and at(away, -0.9) == 0


def test_a_silence_whose_longer_cone_grazes_a_continuation_keeps_its_near_range() -> None:
    live = cells(*WALL_ROW)  # y = 0.55, x -1.5 .. 0; continued 1.1 m to x = 1.1
    live.log_odds[cells(1.5, 1.6, -1.0, 1.5).log_odds > 0] = 3.0  # and a wall at x = 1.55
    # the axis meets the far wall at y = 0.6; the beam's upper edge (27.5 deg) crosses the
    # continuation at x = 0.96, 62.5 deg from its normal: the longer cone is not believed
    yaw = math.radians(20.0)
    plain, explained = _rebuild_silent(live, yaw, None), _rebuild_silent(live, yaw, 0.3)
    np.testing.assert_array_equal(explained.log_odds, plain.log_odds)
    assert (_rebuild_silent(live, 0.0, 0.3).log_odds < 0).sum() > (plain.log_odds < 0).sum()


def test_the_extension_settings_are_validated() -> None:
    assert MissionSettings.build(goal_xy_m=(1.0, 0.0), wall_extension_m=None)
    for bad in (0.0, -1.0, math.inf):
        with pytest.raises(LocalError, match="wall_extension_m"):
            MissionSettings.build(goal_xy_m=(1.0, 0.0), wall_extension_m=bad)
    for bad_rad in (0.0, math.pi / 2, math.nan):
        with pytest.raises(LocalError, match="wall_extension_incidence_rad"):
            MissionSettings.build(goal_xy_m=(1.0, 0.0), wall_extension_incidence_rad=bad_rad)
    assert MissionSettings.build(goal_xy_m=(1.0, 0.0), explained_silence_margin_m=None)
    for bad in (-0.1, math.nan, math.inf):
        with pytest.raises(LocalError, match="explained_silence_margin_m"):
            MissionSettings.build(goal_xy_m=(1.0, 0.0), explained_silence_margin_m=bad)
    assert MissionSettings.build(goal_xy_m=(1.0, 0.0), wall_corner_reach_m=None)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(LocalError, match="wall_corner_reach_m"):
            MissionSettings.build(goal_xy_m=(1.0, 0.0), wall_corner_reach_m=bad)


def test_the_setting_is_a_positive_log_odds_or_none() -> None:
    assert MissionSettings.build(goal_xy_m=(1.0, 0.0), occluded_wall_log_odds=None)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(LocalError, match="occluded_wall_log_odds"):
            MissionSettings.build(goal_xy_m=(1.0, 0.0), occluded_wall_log_odds=bad)
