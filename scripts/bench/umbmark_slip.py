"""How often UMBmark falls short of a 10x improvement because of random wheel slip alone.

A Monte Carlo of the whole calibration (n runs each way, correct, n runs each way again) on a
kinematic model of the mock's robot: its default systematic errors (half wheelbase 90/86 of the
nominal 0.1778 m, wheel diameters 0.3 % apart, mean radius 0.116 m) and its random slip (each
wheel's ground travel gets N(0, sigma^2 |ds|), sigma = 2 mm per sqrt(m)). The odometry follows
the planned moves exactly (no executor, no tick quantisation): what is measured is the random
part only. Vectorised over experiments; the analysis is ``dani_hil.robot.umbmark``.

- p_below_10x: fraction of experiments whose E_max,syst after / before is < 1/10;
- ratio_median, ratio_p10: the improvement factor's median and 10th percentile;
- scatter_cw_m, scatter_ccw_m: the per-run return-position scatter (per-axis standard
  deviation, x and y, before the correction), to compare with the mock's (``--json`` of
  ``calibrate odometry``).
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.robot.config import Geometry
from dani_hil.robot.umbmark import Direction, corrected_geometry, e_max_syst, umbmark

from . import BenchError

NOMINAL = Geometry(wheel_radius_left_m=0.116, wheel_radius_right_m=0.116, half_wheelbase_m=0.1778)
DIAMETER_RATIO = 1.003
TRUE_RADII_M = (2 * 0.116 / (1 + DIAMETER_RATIO), 2 * 0.116 * DIAMETER_RATIO / (1 + DIAMETER_RATIO))
TRUE_HALF_WHEELBASE_M = 0.1778 * 90.0 / 86.0
SLIP_M_PER_SQRT_M = 0.002
STEP_M = 0.02  # integration step along a leg; the slip variance per metre does not depend on it
TURN_STEPS = 15


def squares(
    geometry: Geometry, side_m: float, direction: Direction, count: int, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Return errors (count, 2) of ``count`` squares planned with ``geometry`` on the true robot
    (the odometry closes each square exactly, so the error is where the true robot ends)."""
    x, y, yaw = np.zeros(count), np.zeros(count), np.zeros(count)
    scale_l = TRUE_RADII_M[0] / geometry.wheel_radius_left_m
    scale_r = TRUE_RADII_M[1] / geometry.wheel_radius_right_m
    arc_m = geometry.half_wheelbase_m * math.pi / 2 * (1.0 if direction == "ccw" else -1.0)
    leg_steps = max(1, round(side_m / STEP_M))
    plan = ([(side_m / leg_steps, side_m / leg_steps)] * leg_steps) + (
        [(-arc_m / TURN_STEPS, arc_m / TURN_STEPS)] * TURN_STEPS
    )
    for _ in range(4):
        for odo_l, odo_r in plan:
            true_l, true_r = odo_l * scale_l, odo_r * scale_r
            ds_l = true_l + SLIP_M_PER_SQRT_M * math.sqrt(abs(true_l)) * rng.standard_normal(count)
            ds_r = true_r + SLIP_M_PER_SQRT_M * math.sqrt(abs(true_r)) * rng.standard_normal(count)
            ds = 0.5 * (ds_l + ds_r)
            dyaw = (ds_r - ds_l) / (2.0 * TRUE_HALF_WHEELBASE_M)
            x = x + ds * np.cos(yaw + 0.5 * dyaw)
            y = y + ds * np.sin(yaw + 0.5 * dyaw)
            yaw = yaw + dyaw
    return np.stack([x, y], axis=1)


def experiment(
    side_m: float, runs: int, experiments: int, rng: np.random.Generator
) -> dict[str, object]:
    cw = squares(NOMINAL, side_m, "cw", experiments * runs, rng).reshape(experiments, runs, 2)
    ccw = squares(NOMINAL, side_m, "ccw", experiments * runs, rng).reshape(experiments, runs, 2)
    ratios = []
    for k in range(experiments):
        before = umbmark(cw[k], ccw[k], side_m, NOMINAL.half_wheelbase_m)
        geometry = corrected_geometry(NOMINAL, before)
        after = e_max_syst(
            squares(geometry, side_m, "cw", runs, rng), squares(geometry, side_m, "ccw", runs, rng)
        )
        ratios.append(before.e_max_syst_m / after)
    r = np.array(ratios)
    return {
        "side_m": side_m,
        "runs": runs,
        "experiments": experiments,
        "p_below_10x": float(np.mean(r < 10.0)),
        "ratio_median": float(np.median(r)),
        "ratio_p10": float(np.percentile(r, 10)),
        "scatter_cw_m": [round(v, 5) for v in cw.reshape(-1, 2).std(axis=0).tolist()],
        "scatter_ccw_m": [round(v, 5) for v in ccw.reshape(-1, 2).std(axis=0).tolist()],
    }


QUICK = {"experiments": 40}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--side", type=float, default=2.0, help="square side in m (default 2)")
    parser.add_argument("--runs", default="5,10", help="runs each way to try (default 5,10)")
    parser.add_argument("--experiments", type=int, default=300, help="per runs value")
    parser.add_argument("--seed", type=int, default=0)


def run(args: argparse.Namespace) -> dict[str, Any]:
    try:
        runs_values = [int(v) for v in args.runs.split(",")]
    except ValueError:
        raise BenchError(f"--runs takes integers separated by commas, got {args.runs!r}") from None
    if args.experiments < 1 or args.side <= 0 or min(runs_values) < 2:
        raise BenchError("--experiments >= 1, --side > 0 and every --runs value >= 2 are needed")
    rng = np.random.default_rng(args.seed)
    results: dict[str, Any] = {"seed": args.seed}
    for runs in runs_values:
        result = experiment(args.side, runs, args.experiments, rng)
        print(
            f"side {args.side:g} m, {runs} runs: P(< 10x) {result['p_below_10x']:.3f}, "
            f"median {result['ratio_median']:.1f}x, p10 {result['ratio_p10']:.1f}x",
            flush=True,
        )
        results[f"runs_{runs}"] = result
    return results
