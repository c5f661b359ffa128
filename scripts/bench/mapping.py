"""Benchmark of the sonar mapper on a recorded sweep, against PythonRobotics run interleaved.

The input is ``scripts/bench/data/sonar_sweep_seed0.json`` (one 181-beam servo sweep with the
true walls; ``--scenario`` takes another). Times ``integrate`` (one call fusing the whole sweep
into a fresh grid; median of several runs, ``time.perf_counter``; also the minimum, and the
median process CPU time, which a loaded machine disturbs less), full model on (2-D Gaussian,
range-dependent σd, no-echo handling, clamping), at 0.1 m and 0.01 m cells. Each run is
followed by one run of PythonRobotics' ray casting (``lidar_to_grid_map``, Bresenham, hard
0/0.5/1 values, no fusion) on the same sweep and cell size, so both see the same machine load;
``x_pythonrobotics`` is the ratio of the two medians (``cpu_x_pythonrobotics`` of the CPU
medians). The result is scored as the reference was scored:

- occupied_precision: fraction of cells marked occupied (p > 0.5, Eq. 7) whose centre lies
  within 0.18 m of a true wall segment; ``occupied_precision_p065`` the same for cells above
  the map files' occupied threshold 0.65;
- noecho_marked_occupied: no-echo readings whose end cell (at the reported range) is marked
  occupied. A reading is "no echo" when it is within 3 noise σ of max range (the sweep's
  no-echo readings carry range noise too: 86 of 181, the reference's count). Two more figures
  say who raised such a cell: ``noecho_end_cells_off_wall`` counts those end cells farther than
  0.18 m from a true wall, ``occupied_from_noecho_alone`` the cells above 0.5 when only the
  no-echo readings are fused (the model never lets a no-echo reading mark occupied).

The sweep has world bearings and no robot frame, so the servo window does not apply here.
The last line printed is the JSON result.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.integrate import SonarReadings, integrate
from dani_hil.mapping.sensor_model import SensorModelParams

DEFAULT_SCENARIO = Path(__file__).resolve().parent / "data" / "sonar_sweep_seed0.json"


def distance_to_segments(x: NDArray[np.float64], y: NDArray[np.float64], segments: Any) -> Any:
    """Distance of each point to the nearest segment (vectorised over points and segments)."""
    seg = np.asarray(segments, np.float64).reshape(-1, 4)
    x1, y1, x2, y2 = (seg[:, i][None, :] for i in range(4))
    px, py = x[:, None], y[:, None]
    ex, ey = x2 - x1, y2 - y1
    t = np.clip(((px - x1) * ex + (py - y1) * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0, 1)
    d = np.hypot(px - (x1 + t * ex), py - (y1 + t * ey))
    return d.min(axis=1)


# ---- the reference: PythonRobotics' Mapping/lidar_to_grid_map/lidar_to_grid_map.py ----------
# Ported line for line (types added; the grid-size print left out of the timed call) from
# PythonRobotics, MIT License, Copyright (c) 2016 - now Atsushi Sakai and other contributors.
# EXTEND_AREA is 1.0 there: rounded to whole metres, that margin leaves a beam ending within a
# cell of the edge outside the grid (IndexError on this sweep); 2.0 keeps at least 0.5 m.
PR_EXTEND_AREA = 2.0


def pr_bresenham(start: tuple[int, int], end: tuple[int, int]) -> NDArray[np.int64]:
    x1, y1 = start
    x2, y2 = end
    dx = x2 - x1
    dy = y2 - y1
    is_steep = abs(dy) > abs(dx)
    if is_steep:
        x1, y1 = y1, x1
        x2, y2 = y2, x2
    swapped = False
    if x1 > x2:
        x1, x2 = x2, x1
        y1, y2 = y2, y1
        swapped = True
    dx = x2 - x1
    dy = y2 - y1
    error = int(dx / 2.0)
    y_step = 1 if y1 < y2 else -1
    y = y1
    points: list[Any] = []
    for x in range(x1, x2 + 1):
        coord = [y, x] if is_steep else (x, y)
        points.append(coord)
        error -= abs(dy)
        if error < 0:
            y += y_step
            error += dx
    if swapped:
        points.reverse()
    return np.array(points)


def pr_calc_grid_map_config(
    ox: NDArray[np.float64], oy: NDArray[np.float64], xy_resolution: float
) -> tuple[float, float, float, float, int, int]:
    min_x = round(min(ox) - PR_EXTEND_AREA / 2.0)
    min_y = round(min(oy) - PR_EXTEND_AREA / 2.0)
    max_x = round(max(ox) + PR_EXTEND_AREA / 2.0)
    max_y = round(max(oy) + PR_EXTEND_AREA / 2.0)
    xw = int(round((max_x - min_x) / xy_resolution))  # noqa: RUF046 (as in the original)
    yw = int(round((max_y - min_y) / xy_resolution))  # noqa: RUF046 (as in the original)
    return min_x, min_y, max_x, max_y, xw, yw


def pr_generate_ray_casting_grid_map(
    ox: NDArray[np.float64], oy: NDArray[np.float64], xy_resolution: float
) -> NDArray[np.float64]:
    """``generate_ray_casting_grid_map(ox, oy, xy_resolution, breshen=True)``: the obstacle
    points relative to the sensor; free 0.0 along each beam, occupied 1.0 at its end."""
    min_x, min_y, _, _, x_w, y_w = pr_calc_grid_map_config(ox, oy, xy_resolution)
    occupancy_map = np.ones((x_w, y_w)) / 2
    center_x = int(round(-min_x / xy_resolution))  # noqa: RUF046 (as in the original)
    center_y = int(round(-min_y / xy_resolution))  # noqa: RUF046 (as in the original)
    for x, y in zip(ox, oy, strict=True):
        ix = int(round((x - min_x) / xy_resolution))  # noqa: RUF046 (as in the original)
        iy = int(round((y - min_y) / xy_resolution))  # noqa: RUF046 (as in the original)
        laser_beams = pr_bresenham((center_x, center_y), (ix, iy))
        for laser_beam in laser_beams:
            occupancy_map[laser_beam[0]][laser_beam[1]] = 0.0
        occupancy_map[ix][iy] = 1.0
        occupancy_map[ix + 1][iy] = 1.0
        occupancy_map[ix][iy + 1] = 1.0
        occupancy_map[ix + 1][iy + 1] = 1.0
    return occupancy_map


def sweep(scenario: dict[str, Any], resolution_m: float, repeats: int) -> dict[str, Any]:
    sx, sy = (float(v) for v in scenario["sensor_xy"])
    angles = np.asarray(scenario["angles_rad"], np.float64)
    ranges = np.asarray(scenario["ranges_m"], np.float64)
    max_range = float(scenario["max_range_m"])
    no_echo = ranges >= max_range - 3.0 * float(scenario.get("noise_sigma_m", 0.0))
    params = SensorModelParams(max_range_m=max_range)
    readings = SonarReadings.from_arrays(sx, sy, angles, ranges, no_echo)
    half = max_range + 1.0

    def fresh() -> OccupancyGrid:
        return OccupancyGrid.centered((sx, sy), half, resolution_m)

    # PythonRobotics' input: every beam's end point relative to the sensor (no-echo included).
    pr_ox, pr_oy = ranges * np.cos(angles), ranges * np.sin(angles)
    integrate(fresh(), readings, params)  # warm the polar-table cache (built once per bucket)
    times, cpu_times, pr_times, pr_cpu_times = [], [], [], []
    grid = fresh()
    for _ in range(repeats):
        grid = fresh()
        c0 = time.process_time()
        t0 = time.perf_counter()
        integrate(grid, readings, params)
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
        c0 = time.process_time()
        t0 = time.perf_counter()
        pr_generate_ray_casting_grid_map(pr_ox, pr_oy, resolution_m)
        pr_times.append(time.perf_counter() - t0)
        pr_cpu_times.append(time.process_time() - c0)
    t_s = statistics.median(times)
    pr_s = statistics.median(pr_times)
    prob = grid.probability()
    rows, cols = np.nonzero(prob > 0.5)
    cx, cy = grid.grid_to_world(rows, cols)
    near = distance_to_segments(cx, cy, scenario["segments"]) <= 0.18
    rows65, cols65 = np.nonzero(prob > 0.65)
    cx65, cy65 = grid.grid_to_world(rows65, cols65)
    near65 = distance_to_segments(cx65, cy65, scenario["segments"]) <= 0.18
    end_r, end_c = grid.world_to_grid(
        sx + ranges[no_echo] * np.cos(angles[no_echo]),
        sy + ranges[no_echo] * np.sin(angles[no_echo]),
    )
    end_occupied = prob[end_r, end_c] > 0.5
    end_x, end_y = grid.grid_to_world(end_r[end_occupied], end_c[end_occupied])
    off_wall = distance_to_segments(end_x, end_y, scenario["segments"]) > 0.18
    alone = fresh()
    integrate(alone, readings.select(no_echo), params)
    return {
        "readings": len(readings),
        "ms_per_sweep": round(t_s * 1e3, 4),
        "ms_per_sweep_min": round(min(times) * 1e3, 4),
        "cpu_ms_per_sweep": round(statistics.median(cpu_times) * 1e3, 4),
        "readings_s": round(len(readings) / t_s),
        "us_per_reading": round(t_s * 1e6 / len(readings), 3),
        "occupied_cells": int(rows.size),
        "occupied_precision": round(float(near.mean()) if near.size else 1.0, 4),
        "occupied_cells_p065": int(rows65.size),
        "occupied_precision_p065": round(float(near65.mean()) if near65.size else 1.0, 4),
        "noecho_readings": int(no_echo.sum()),
        "noecho_marked_occupied": int(end_occupied.sum()),
        "noecho_end_cells_off_wall": int(off_wall.sum()),
        "occupied_from_noecho_alone": int((alone.probability() > 0.5).sum()),
        "free_cells": int((prob < 0.5).sum()),
        "repeats": repeats,
        "pr_ms_per_sweep": round(pr_s * 1e3, 4),
        "pr_cpu_ms_per_sweep": round(statistics.median(pr_cpu_times) * 1e3, 4),
        "pr_readings_s": round(len(readings) / pr_s),
        "x_pythonrobotics": round(pr_s / t_s, 2),
        "cpu_x_pythonrobotics": round(
            statistics.median(pr_cpu_times) / max(statistics.median(cpu_times), 1e-9), 2
        ),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO)
    parser.add_argument("--repeats", type=int, default=101)
    args = parser.parse_args(argv)
    try:
        scenario = json.loads(args.scenario.read_text())
    except (OSError, ValueError) as exc:
        print(f"bench mapping: error: cannot read {args.scenario}: {exc}", file=sys.stderr)
        return 2
    result = {
        "res_0.1": sweep(scenario, 0.1, args.repeats),
        "res_0.01": sweep(scenario, 0.01, max(3, args.repeats // 4)),
    }
    for key, block in result.items():
        print(
            f"{key}: {block['readings_s']} readings/s, precision {block['occupied_precision']}, "
            f"{block['x_pythonrobotics']}x PythonRobotics ({block['pr_readings_s']} readings/s)"
        )
    print(json.dumps(result))
    return 0


QUICK_ARGS = ["--repeats", "11"]


def run(options: argparse.Namespace) -> dict[str, Any]:
    """The runner's entry: this module's own options (``options.args``) through ``main``."""
    from . import last_json, run_main

    argv = [*QUICK_ARGS, *options.args] if options.quick else list(options.args)
    return last_json(run_main(main, argv))
