"""The mission plans around the caps across wall ends (a box's faces that turn away from the
sonar): they are walls in what the planner and the wheels' checks read, not on the map."""

from __future__ import annotations

import numpy as np

from dani_hil.mapping.grid import OccupancyGrid, logistic
from dani_hil.mission import MissionSettings, replace_settings
from dani_hil.mission.mapper import MissionMapper
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.pose_filter import PoseFilter
from tests.test_mapping_occlusion import box_seen_from_above


def mapper_of(settings: MissionSettings, grid: OccupancyGrid) -> MissionMapper:
    """The mission's map update on ``grid`` (no readings fused: only its map reading is used)."""
    config = RobotConfig()
    return MissionMapper(settings, config, PoseFilter(config), grid, lambda us: us * 1e-6)


def test_the_planner_reads_a_box_s_unheard_side_faces_as_walls() -> None:
    settings = MissionSettings.build(goal_xy_m=(1.0, 0.0))
    grid = box_seen_from_above()
    plain = grid.probability()
    planned = mapper_of(settings, grid).planning_probability(0.0)
    changed = planned != plain
    _rows, cols = np.nonzero(changed)
    x = np.round(grid.origin_xy_m[0] + (cols + 0.5) * grid.resolution_m, 2)
    assert set(x.tolist()) == {0.05, 0.45}  # the two caps below the face's ends, and only them
    assert planned.dtype == plain.dtype
    wall = settings.reported_map.occluded_wall_log_odds
    assert wall is not None
    assert np.all(planned[changed] == plain.dtype.type(logistic(wall)))
    assert np.all(plain[changed] < planned[changed])
    off = mapper_of(replace_settings(settings, plan_around_caps=False), grid)
    assert np.array_equal(off.planning_probability(0.0), plain)
