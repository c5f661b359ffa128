"""Benchmark of the sonar mapper on a recorded sweep (see data/README.md).

Times ``integrate`` (one call fusing the whole sweep into a fresh grid; median of several runs,
``time.perf_counter``; also the minimum, and the median process CPU time, which a loaded
machine disturbs less), full model on (2-D Gaussian, range-dependent σd, no-echo handling,
clamping), at 0.1 m and 0.01 m cells, and scores the result as the reference was scored:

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


def distance_to_segments(x: NDArray[np.float64], y: NDArray[np.float64], segments: Any) -> Any:
    """Distance of each point to the nearest segment (vectorised over points and segments)."""
    seg = np.asarray(segments, np.float64).reshape(-1, 4)
    x1, y1, x2, y2 = (seg[:, i][None, :] for i in range(4))
    px, py = x[:, None], y[:, None]
    ex, ey = x2 - x1, y2 - y1
    t = np.clip(((px - x1) * ex + (py - y1) * ey) / np.maximum(ex * ex + ey * ey, 1e-12), 0, 1)
    d = np.hypot(px - (x1 + t * ex), py - (y1 + t * ey))
    return d.min(axis=1)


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

    integrate(fresh(), readings, params)  # warm the polar-table cache (built once per bucket)
    times, cpu_times = [], []
    grid = fresh()
    for _ in range(repeats):
        grid = fresh()
        c0 = time.process_time()
        t0 = time.perf_counter()
        integrate(grid, readings, params)
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
    t_s = statistics.median(times)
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
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--scenario", required=True, type=Path)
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
        print(f"{key}: {block['readings_s']} readings/s, precision {block['occupied_precision']}")
    print(json.dumps(result))
    return 0


QUICK_ARGS = ["--repeats", "11"]


def run(options: argparse.Namespace) -> dict[str, Any]:
    """The runner's entry: this module's own options (``options.args``) through ``main``."""
    from . import DATA, last_json, run_main

    argv = [*QUICK_ARGS, *options.args] if options.quick else list(options.args)
    if not any(a.startswith("--scenario") for a in argv):
        argv += ["--scenario", str(DATA / "sonar_sweep_seed0.json")]
    return last_json(run_main(main, argv))
