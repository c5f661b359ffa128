"""Heading decision -> (v, omega) within limits; the bench script as a real subprocess."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.planning import Navigator, NavStatus, TwistLimits, command_for, heading_to_twist

ROOT = Path(__file__).resolve().parents[1]
PLANNER_BENCH = [sys.executable, "-m", "scripts.bench", "planner"]


@pytest.mark.parametrize("yaw", np.linspace(-math.pi, math.pi, 7))
@pytest.mark.parametrize("heading", np.linspace(-math.pi, math.pi, 13))
def test_twist_respects_speed_turn_and_wheel_limits(yaw: float, heading: float) -> None:
    limits = TwistLimits(max_speed_m_s=0.3, max_turn_rate_rad_s=1.0, half_wheelbase_m=0.1,
                         wheel_radius_m=0.05, max_wheel_speed_rad_s=6.0)  # fmt: skip
    v, omega = heading_to_twist(yaw, heading, 2.0, limits)
    assert 0.0 <= v <= 0.3 + 1e-12
    assert abs(omega) <= 1.0 + 1e-12
    wheels = [(v + omega * 0.1) / 0.05, (v - omega * 0.1) / 0.05]
    assert max(abs(w) for w in wheels) <= 6.0 + 1e-9
    error = (heading - yaw + math.pi) % (2 * math.pi) - math.pi
    if abs(error) >= math.pi / 2:
        assert v == 0.0  # turn in place, never drive away from the chosen heading
    if abs(error) > 1e-9:
        assert math.copysign(1, omega) == math.copysign(1, error)


def test_twist_goes_straight_on_heading_and_slows_near_the_end() -> None:
    limits = TwistLimits(max_speed_m_s=0.2)
    assert heading_to_twist(0.3, 0.3, 5.0, limits) == pytest.approx((0.2, 0.0))
    v, _ = heading_to_twist(0.0, 0.0, 0.05, limits)
    assert v == pytest.approx(0.05)  # approach gain 1/s * 0.05 m


def test_twist_limits_reject_partial_geometry() -> None:
    with pytest.raises(ConfigError):
        TwistLimits(half_wheelbase_m=0.1)
    with pytest.raises(ConfigError):
        TwistLimits(max_speed_m_s=0.0)


def test_bench_script_prints_both_planners_as_json_on_its_last_line(tmp_path: Path) -> None:
    wall = [round(0.1 * i, 1) for i in range(31)]
    scenario = {
        "name": "tiny", "sx": 0.5, "sy": 1.5, "gx": 2.5, "gy": 1.5, "reso": 0.1, "rho0": 0.5,
        "area_width": 0.4, "clearance": 0.15,
        "ox": wall + wall + [0.0] * 31 + [3.0] * 31, "oy": [0.0] * 31 + [3.0] * 31 + wall + wall,
    }  # fmt: skip
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps(scenario))
    result = subprocess.run(
        [*PLANNER_BENCH, "--json", "--scenario", str(path)],
        capture_output=True, text=True, timeout=60, check=False, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout)
    for name in ("paper", "escape"):
        r = out[name]
        assert r["reached_goal"] is True
        assert {"plan_ms", "steps", "path_length_m", "min_clearance_m", "path_ratio"} <= set(r)
        assert 1.85 < r["path_length_m"] < 2.2  # stops within 0.1 m of the goal
    assert out["grid_shortest_m"] == pytest.approx(2.0, abs=0.05)


def test_bench_script_bad_file_is_one_line_and_exit_2(tmp_path: Path) -> None:
    result = subprocess.run(
        [*PLANNER_BENCH, "--scenario", str(tmp_path / "missing.json")],
        capture_output=True, text=True, timeout=60, check=False, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1


def test_command_for_stops_on_terminal_decisions_and_drives_otherwise() -> None:
    grid = np.full((30, 30), 0.1)
    nav = Navigator()
    limits = TwistLimits(max_speed_m_s=0.2)
    moving = nav.step(grid, 0.1, (0.0, 0.0), (0.5, 0.5, 0.0), (2.5, 0.5))
    assert command_for(moving, 0.0, limits)[0] == pytest.approx(0.2)
    reached = nav.step(grid, 0.1, (0.0, 0.0), (2.45, 0.5, 0.0), (2.5, 0.5))
    assert reached.status is NavStatus.REACHED
    assert command_for(reached, 0.0, limits) == (0.0, 0.0)


def test_bench_script_refuses_a_mapping_scenario_in_one_line(tmp_path: Path) -> None:
    path = tmp_path / "sweep.json"
    path.write_text(json.dumps({"sensor_xy": [0, 0], "ranges_m": [1.0]}))
    result = subprocess.run(
        [*PLANNER_BENCH, "--scenario", str(path)],
        capture_output=True, text=True, timeout=60, check=False, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "not a planner scenario" in result.stderr
