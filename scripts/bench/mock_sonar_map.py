"""How mappable the mock's sonar is: sweeps along a start -> goal path in each paper-* scene,
a plain log-odds mapper (axis-only inverse model, 1 dm cells, true poses), scored against
``mock_device.truth``.

Occupied F1 counts only cells the mapper observed (others are unknown to any mapper); a mapped
occupied cell also counts as right when a true occupied cell is within one cell (the sonar's
cell-boundary ambiguity).
"""

from __future__ import annotations

import argparse
import itertools
import math
import time
from typing import Any

import numpy as np
from scipy import ndimage

from dani_hil.protocol.messages import SonarStatus
from mock_device.scene import load_scene
from mock_device.sonar import SonarModel, SonarParams
from mock_device.truth import truth_grid

RES = 0.1
L_OCC, L_FREE, L_MIN, L_MAX = 0.85, -0.4, -4.0, 4.0

# Waypoints (m) around the obstacles, start to goal.
PATHS = {
    "paper-1": [(0.5, 2.0), (5.5, 2.0)],
    "paper-2": [(0.5, 2.0), (1.6, 3.0), (3.2, 3.0), (4.8, 2.5), (5.5, 2.0)],
    "paper-3": [(0.5, 2.0), (1.5, 2.6), (2.8, 2.6), (3.0, 1.6), (4.8, 1.6), (5.5, 2.0)],
}


def poses(path: list[tuple[float, float]], step_m: float) -> list[tuple[float, float, float]]:
    out = []
    for (x0, y0), (x1, y1) in itertools.pairwise(path):
        yaw = math.atan2(y1 - y0, x1 - x0)
        n = max(1, int(math.hypot(x1 - x0, y1 - y0) / step_m))
        out += [(x0 + (x1 - x0) * k / n, y0 + (y1 - y0) * k / n, yaw) for k in range(n)]
    return out


def map_scene(
    name: str, seed: int, window_only: bool, ideal: bool, clear_on_no_echo: bool
) -> dict[str, float]:
    scene = load_scene(name)
    occ_truth, origin = truth_grid(scene, RES)
    ny, nx = int(occ_truth.shape[0]), int(occ_truth.shape[-1])
    grid = np.zeros((ny, nx), dtype=np.float32)
    seen = np.zeros(occ_truth.shape, dtype=bool)
    params = SonarParams()
    if ideal:
        params = SonarParams(
            specular=False, cone=False, unstable_window=False, noise=False, corner_echoes=False
        )
    model = SonarModel(params, scene.segments, scene.convex_corners())
    rng = np.random.default_rng(seed)
    angles = np.arange(-90.0, 90.1, 3.0)
    count = 0
    # Two static sweeps at the start (paper §4.1), then 0.1 m/s with one reading per 80 ms:
    # 8 mm per reading, one sweep per ~0.5 m.
    path = PATHS[name]
    start = [(path[0][0], path[0][1], math.atan2(path[1][1] - path[0][1], path[1][0] - path[0][0]))]
    for i, (x, y, yaw) in enumerate(start * (2 * len(angles)) + poses(path, 0.008)):
        servo = (
            angles[i % len(angles)]
            if (i // len(angles)) % 2 == 0
            else angles[::-1][i % len(angles)]
        )
        if window_only and not -20.0 <= servo <= 40.0:
            continue
        r = model.measure(x, y, yaw, math.radians(servo), rng)
        count += 1
        hit = r.status == SonarStatus.OK
        if not hit and not clear_on_no_echo:
            continue  # a lost echo says nothing certain: specular walls lie along such rays
        reach = r.range_m if hit else model.params.max_range_m
        a = yaw + math.radians(servo)
        ts = np.arange(0.0, max(0.0, reach - RES / 2), RES / 2)
        fx, fy = x + ts * math.cos(a), y + ts * math.sin(a)
        fi = np.floor((fy - origin[1]) / RES).astype(int)
        fj = np.floor((fx - origin[0]) / RES).astype(int)
        ok = (fi >= 0) & (fi < ny) & (fj >= 0) & (fj < nx)
        cells = np.unique(np.stack([fi[ok], fj[ok]], axis=1), axis=0)
        grid[cells[:, 0], cells[:, 1]] += L_FREE
        seen[cells[:, 0], cells[:, 1]] = True
        if hit:
            hi = int((y + reach * math.sin(a) - origin[1]) // RES)
            hj = int((x + reach * math.cos(a) - origin[0]) // RES)
            if 0 <= hi < ny and 0 <= hj < nx:
                grid[hi, hj] += L_OCC
                seen[hi, hj] = True
        np.clip(grid, L_MIN, L_MAX, out=grid)
    mapped = (grid > 0) & seen
    near_truth = ndimage.binary_dilation(occ_truth, structure=np.ones((3, 3), bool))
    tp = int(np.count_nonzero(mapped & near_truth))
    fp = int(np.count_nonzero(mapped & ~near_truth))
    # Recall: true occupied cells the mapper observed at all, found (within one cell).
    observed_truth = occ_truth & seen
    found = observed_truth & ndimage.binary_dilation(mapped, structure=np.ones((3, 3), bool))
    precision = tp / max(1, tp + fp)
    recall = int(found.sum()) / max(1, int(observed_truth.sum()))
    f1 = 2 * precision * recall / max(1e-9, precision + recall)
    return {
        "readings": count,
        "precision": round(precision, 3),
        "recall": round(recall, 3),
        "f1": round(f1, 3),
    }


QUICK: dict[str, Any] = {}  # one pass over the three scenes already takes seconds


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--window", action="store_true", help="use only servo -20..40 deg")
    parser.add_argument("--ideal", action="store_true", help="failure modes and noise off")
    parser.add_argument(
        "--clear-no-echo",
        action="store_true",
        help="mark cells free along no-echo readings (up to max range)",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    t0 = time.perf_counter()
    results = {
        name: map_scene(name, args.seed, args.window, args.ideal, args.clear_no_echo)
        for name in PATHS
    }
    return {
        "seed": args.seed,
        "window_only": args.window,
        "ideal": args.ideal,
        "clear_no_echo": args.clear_no_echo,
        "scenes": results,
        "seconds": round(time.perf_counter() - t0, 2),
    }
