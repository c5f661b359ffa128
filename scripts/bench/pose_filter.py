"""Benchmark the pose filter: filterpy import, EKF step per encoder sample, history queries.

Times in microseconds unless named otherwise.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np

from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import poses_from_ticks

from . import BenchError

QUICK = {"samples": 1000}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=5000, help="encoder samples (50 Hz)")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.samples < 2:
        raise BenchError("--samples must be at least 2")
    config = RobotConfig()
    rng = np.random.default_rng(0)
    left = np.concatenate([[0], np.cumsum(rng.integers(0, 60, args.samples - 1))])
    right = np.concatenate([[0], np.cumsum(rng.integers(0, 60, args.samples - 1))])
    times = 0.02 * np.arange(args.samples)

    start = time.perf_counter()
    from dani_hil.robot.pose_filter import PoseFilter

    pose_filter = PoseFilter(config, history_capacity=args.samples)
    import_s = time.perf_counter() - start

    start = time.perf_counter()
    for t, lt, rt in zip(times.tolist(), left.tolist(), right.tolist(), strict=True):
        pose_filter.update_encoders(t, lt, rt)
    step_us = (time.perf_counter() - start) / args.samples * 1e6

    queries = rng.uniform(times[0], times[-1], 1000)
    start = time.perf_counter()
    pose_filter.history.at(queries)
    batch_us = (time.perf_counter() - start) / queries.size * 1e6
    start = time.perf_counter()
    for q in queries[:200].tolist():
        pose_filter.history.at(q)
    single_us = (time.perf_counter() - start) / 200 * 1e6

    start = time.perf_counter()
    batch = poses_from_ticks(left, right, config.geometry)
    odometry_batch_us = (time.perf_counter() - start) / args.samples * 1e6
    max_diff_m = float(np.abs(batch[:, :2] - pose_filter.history.means[:, :2]).max())

    return {
        "samples": args.samples,
        "filterpy_import_and_first_filter_s": round(import_s, 3),
        "ekf_step_us": round(step_us, 1),
        "history_query_batch_us_per_time": round(batch_us, 2),
        "history_query_single_us": round(single_us, 1),
        "odometry_batch_us_per_sample": round(odometry_batch_us, 3),
        "filter_vs_batch_odometry_max_diff_m": max_diff_m,
    }
