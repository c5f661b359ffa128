"""The mission's settings table: every setting declared once (group, unit, range, help), the
checks, the dotted and flat names of ``--set``, and the help generated from it."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import pytest

from dani_hil.errors import ConfigError, LocalError
from dani_hil.mission import MissionSettings
from dani_hil.mission.setting_table import Limit, SettingRow
from dani_hil.mission.settings import (
    checked_overrides,
    replace_settings,
    setting_row,
    setting_rows,
    settings_help,
)

GOAL = (1.0, 1.0)
NOT_IN_THE_TABLE = {"goal_xy_m", "start_pose", "planner"}


def test_every_group_field_is_a_row_and_the_names_are_unique() -> None:
    groups = {f.name for f in dataclasses.fields(MissionSettings)} - NOT_IN_THE_TABLE
    rows = setting_rows()
    assert {r.group for r in rows} == groups
    for group in groups:
        cls = type(getattr(MissionSettings(goal_xy_m=GOAL), group))
        fields = [f.name for f in dataclasses.fields(cls)]
        assert fields == [r.field for r in rows if r.group == group]
    assert len({r.name for r in rows}) == len({r.dotted for r in rows}) == len(rows)
    for row in rows:
        assert row.spec.group == row.group and row.name.endswith(row.field)
        assert row.spec.help and row.spec.help == row.spec.help.strip()


def test_the_defaults_pass_their_own_checks() -> None:
    settings = MissionSettings(goal_xy_m=GOAL)
    assert list(settings.flat().values()) == [r.default for r in setting_rows()]
    assert list(settings.flat()) == [r.name for r in setting_rows()]


def numeric_rows() -> list[SettingRow]:
    return [r for r in setting_rows() if isinstance(r.spec.limit, Limit) and bool not in r.kinds]


@pytest.mark.parametrize("row", numeric_rows(), ids=lambda r: r.dotted)
def test_a_value_outside_the_range_is_refused_by_name(row: SettingRow) -> None:
    limit = row.spec.limit
    assert isinstance(limit, Limit)
    bad: list[object] = [math.nan, "1"]
    if limit.lo is not None:
        bad.append(limit.lo if limit.lo_open else limit.lo - 1)
    if isinstance(limit.hi, float):
        bad.append(limit.hi if limit.hi_open else limit.hi + 1)
    if type(None) not in row.kinds:
        bad.append(None)
    for value in bad:
        with pytest.raises(LocalError, match=f"MissionSettings.{row.dotted} must be"):
            replace_settings(MissionSettings(goal_xy_m=GOAL), **{row.name: value})


def test_an_end_of_the_range_is_taken_where_it_is_closed() -> None:
    assert MissionSettings.build(GOAL, free_edge_weight=0.0).sensor.free_edge_weight == 0.0
    assert MissionSettings.build(GOAL, free_edge_weight=1.0).sensor.free_edge_weight == 1.0
    cone = MissionSettings(goal_xy_m=GOAL).sensor.cone_half_width_rad
    at_cone = MissionSettings.build(GOAL, free_cone_half_width_rad=cone)
    assert at_cone.sensor.free_cone_half_width_rad == cone  # bounded by another setting
    with pytest.raises(LocalError, match="free_cone_half_width_rad must be in \\(0, cone_half"):
        MissionSettings.build(goal_xy_m=GOAL, free_cone_half_width_rad=cone * 1.01)


def test_integers_and_choices_are_checked_by_type() -> None:
    with pytest.raises(LocalError, match="free_frontier_passes must be an integer >= 1"):
        MissionSettings.build(goal_xy_m=GOAL, free_frontier_passes=1.5)
    with pytest.raises(LocalError, match="outside_window must be one of 'drop', 'downweight'"):
        MissionSettings.build(goal_xy_m=GOAL, outside_window="keep")
    with pytest.raises(LocalError, match="trim_free_frontier must be true or false"):
        MissionSettings.build(goal_xy_m=GOAL, trim_free_frontier=1)


def test_dotted_and_flat_names_reach_the_same_field() -> None:
    assert checked_overrides({"echo.confirm_sigmas": None}) == {"echo_confirm_sigmas": None}
    assert checked_overrides({"echo_confirm_sigmas": 3}) == {"echo_confirm_sigmas": 3.0}
    assert checked_overrides({"sweep.step_rad": 0.1}) == {"sweep_step_rad": 0.1}
    assert setting_row("sensor.p_miss") is setting_row("p_miss")


def test_a_renamed_or_unknown_setting_is_one_line_naming_what_to_use() -> None:
    with pytest.raises(ConfigError, match=r"'max_map_cells' is now 'limits\.max_start_grid_cells'"):
        checked_overrides({"max_map_cells": 10})
    with pytest.raises(ConfigError, match=r"unknown mission setting 'echo\.nope'.*echo\.confirm_m"):
        checked_overrides({"echo.nope": 1})
    with pytest.raises(ConfigError, match="unknown mission setting 'goal_xy_m'"):
        checked_overrides({"goal_xy_m": [1, 2]})


def test_the_far_goal_limit_is_the_mission_s_own_setting() -> None:
    with pytest.raises(ConfigError, match="over max_start_grid_cells 100"):
        MissionSettings.build(goal_xy_m=(5.0, 0.0), max_start_grid_cells=100)
    assert MissionSettings.build(goal_xy_m=(5.0, 0.0), max_start_grid_cells=10_000)


def test_the_help_lists_every_setting_once_by_group() -> None:
    text = settings_help()
    for row in setting_rows():
        assert sum(line.startswith(f"  {row.dotted} = ") for line in text.splitlines()) == 1
    groups = [line[:-1] for line in text.splitlines() if not line.startswith(" ")]
    assert len(groups) == len(set(groups)) == len({r.spec.group for r in setting_rows()})
    assert "  sensor.p_miss = 0.35  (in (0, 0.5)): " in text


def test_replay_list_settings_prints_the_table() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "replay", "--list-settings"],
        capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == settings_help()
