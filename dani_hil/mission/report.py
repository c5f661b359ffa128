"""What a finished mission leaves behind: ``summary.json``, ``trajectory.csv`` and the map files.

``summary.json`` has exactly these top-level keys: ``reached_goal`` (bool), ``collisions`` (int,
rising edges of the device's COLLISION flag), ``sim_time_s`` (device seconds), ``wall_time_s``,
``path_length_m`` (estimated trajectory), ``readings`` (int, sonar readings received),
``exit_reason`` (string, ``mission.ExitReason``), and on a simulator with a known scene ``map``:
``occupied_precision``, ``occupied_recall``, ``occupied_f1``, ``free_accuracy``, ``coverage``
(``mapping.evaluate.evaluate_map``, the code of ``dani-hil map eval``), and with the scene's
geometry also the strict scores ``strict_precision``, ``strict_recall``, ``strict_f1``,
``surface_distance_median_m``, ``surface_distance_p90_m``, ``surface_within_0_05_m``,
``surface_within_0_10_m`` (``mapping.evaluate.evaluate_strict``).

``trajectory.csv``: ``t_s`` (device seconds since the first encoder sample), the estimated pose
``x_m, y_m, yaw_rad`` at every encoder sample, and the true pose ``true_x_m, true_y_m,
true_yaw_rad`` interpolated from TRUTH_POSE (simulator only; empty otherwise). Every file is
written atomically (temp file + ``os.replace``), each on its own: one that cannot be written
(a full disk) does not keep the others from being tried, smallest and most needed first.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from dani_hil.angles import wrap_angle_closed_low
from dani_hil.atomic_file import atomic_write_bytes
from dani_hil.errors import DaniHilError
from dani_hil.mapping.evaluate import MapScores
from dani_hil.mapping.files import save_npz, save_png, save_ros
from dani_hil.mapping.sensor_model import SensorModelParams
from dani_hil.mission.settings import MissionResult

SUMMARY_KEYS = (
    "reached_goal",
    "collisions",
    "sim_time_s",
    "wall_time_s",
    "path_length_m",
    "readings",
    "exit_reason",
    "host",
)
#: summary["host"]: how the host kept up (HostReport's fields).
HOST_KEYS = (
    "cpu_s",
    "cpu_s_per_device_s",
    "peak_rss_mb",
    "braked_steps",
    "shed_readings",
    "events_dropped",
    "rejected_encoder_samples",
    "max_lag_s",
    "step_ms_p50",
    "step_ms_p99",
    "rtf",
    "reported_map",
    "reader_held_s",
)
MAP_KEYS = ("occupied_precision", "occupied_recall", "occupied_f1", "free_accuracy", "coverage")
STRICT_KEYS = (
    "strict_precision",
    "strict_recall",
    "strict_f1",
    "surface_distance_median_m",
    "surface_distance_p90_m",
    "surface_within_0_05_m",
    "surface_within_0_10_m",
)


def summary(result: MissionResult, scores: MapScores | None) -> dict[str, Any]:
    """The summary dictionary (exactly the documented keys)."""
    out: dict[str, Any] = {
        "reached_goal": bool(result.reached_goal),
        "collisions": int(result.collisions),
        "sim_time_s": round(float(result.sim_time_s), 3),
        "wall_time_s": round(float(result.wall_time_s), 3),
        "path_length_m": round(float(result.path_length_m), 3),
        "readings": int(result.readings),
        "exit_reason": str(result.exit_reason),
        "host": host_summary(result),
    }
    if scores is not None:
        out["map"] = {key: getattr(scores, key) for key in MAP_KEYS}
        if scores.strict is not None:
            out["map"].update({key: getattr(scores.strict, key) for key in STRICT_KEYS})
    return out


def host_summary(result: MissionResult) -> dict[str, Any] | None:
    """``summary["host"]``: the run's host figures, rounded (None without them)."""
    host = result.host
    if host is None:
        return None
    per_device_s = host.cpu_s_per_device_s
    return {
        "cpu_s": round(host.cpu_s, 3),
        "cpu_s_per_device_s": None if per_device_s is None else round(per_device_s, 5),
        "peak_rss_mb": round(host.peak_rss_mb, 1),
        "braked_steps": host.braked_steps,
        "shed_readings": host.shed_readings,
        "events_dropped": host.events_dropped,
        "rejected_encoder_samples": host.rejected_encoder_samples,
        "max_lag_s": round(host.max_lag_s, 3),
        "step_ms_p50": round(host.step_ms_p50, 3),
        "step_ms_p99": round(host.step_ms_p99, 3),
        "rtf": host.rtf,
        "reported_map": host.reported_map,
        "reader_held_s": round(host.reader_held_s, 3),
    }


def trajectory_csv(result: MissionResult) -> str:
    """The trajectory table (see the module docstring)."""
    buf = io.StringIO()
    buf.write("t_s,x_m,y_m,yaw_rad,true_x_m,true_y_m,true_yaw_rad\n")
    rows = result.trajectory
    truth = result.truth
    if truth:
        tt = np.array([r.t_s for r in truth])
        tx = np.array([r.x_m for r in truth])
        ty = np.array([r.y_m for r in truth])
        tyaw = np.unwrap(np.array([r.yaw_rad for r in truth]))
    for row in rows:
        true = ("", "", "")
        if truth and tt[0] <= row.t_s <= tt[-1]:
            yaw = float(np.interp(row.t_s, tt, tyaw))
            yaw = wrap_angle_closed_low(yaw)
            true = (
                f"{float(np.interp(row.t_s, tt, tx)):.5f}",
                f"{float(np.interp(row.t_s, tt, ty)):.5f}",
                f"{yaw:.5f}",
            )
        buf.write(f"{row.t_s:.4f},{row.x_m:.5f},{row.y_m:.5f},{row.yaw_rad:.5f},{','.join(true)}\n")
    return buf.getvalue()


class OutputsNotWritten(DaniHilError):
    """Some output files could not be written; the others were (``written``)."""

    def __init__(self, written: list[Path], failed: list[tuple[Path, str]]) -> None:
        self.written = written
        self.failed = failed
        names = ", ".join(f"{p.name} ({why})" for p, why in failed)
        kept = ", ".join(p.name for p in written) or "nothing"
        super().__init__(f"could not write {names}; written: {kept}")


def write_outputs(
    out_dir: Path,
    result: MissionResult,
    scores: MapScores | None,
    params: SensorModelParams | None = None,
) -> list[Path]:
    """Write every output file into ``out_dir`` (created); returns the paths written. Raises
    OutputsNotWritten after trying them all if any failed."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputsNotWritten([], [(out_dir, exc.strerror or str(exc))]) from exc
    grid = result.grid
    jobs: list[tuple[Path, Callable[[], list[Path]]]] = []

    def text(path: Path, make: Callable[[], str]) -> None:
        jobs.append((path, lambda: [_write(path, make().encode("utf-8"))]))

    text(out_dir / "summary.json", lambda: json.dumps(summary(result, scores), indent=2) + "\n")
    if grid is not None:
        jobs.append((out_dir / "map.yaml", lambda: list(save_ros(grid, out_dir / "map.yaml"))))
        jobs.append((out_dir / "map.npz", lambda: [save_npz(grid, out_dir / "map.npz", params)]))
        path_xy = np.array([(r.x_m, r.y_m) for r in result.trajectory]).reshape(-1, 2)
        pose = None if result.final_pose is None else tuple(result.final_pose)
        start = path_xy[0] if len(path_xy) else None

        def png() -> list[Path]:
            return [
                save_png(
                    grid,
                    out_dir / "map.png",
                    path_xy,
                    pose,
                    start_xy=start,
                    goal_xy=result.goal_xy_m,
                )
            ]

        jobs.append((out_dir / "map.png", png))
    text(out_dir / "trajectory.csv", lambda: trajectory_csv(result))
    written: list[Path] = []
    failed: list[tuple[Path, str]] = []
    for path, job in jobs:
        try:
            written += job()
        except OSError as exc:
            failed.append((path, exc.strerror or str(exc)))
    if failed:
        raise OutputsNotWritten(written, failed)
    return written


def _write(path: Path, data: bytes) -> Path:
    atomic_write_bytes(path, data)
    return path


def pose_error(path: Path) -> dict[str, Any]:
    """How far the estimated pose was from the mock's true one (``path``, a ``trajectory.csv``):
    at the end and at worst (m), and the heading at the end (deg). Drift moves every wall
    mapped after it, so these explain a map's cells off the true surface. None without the
    true columns."""
    none: dict[str, Any] = {"pose_error_end_m": None, "pose_error_max_m": None,
                            "yaw_error_end_deg": None}  # fmt: skip
    if not path.exists():
        return none
    with path.open(newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("true_x_m")]
    if not rows:
        return none
    err = [math.hypot(float(r["x_m"]) - float(r["true_x_m"]),
                      float(r["y_m"]) - float(r["true_y_m"])) for r in rows]  # fmt: skip
    last = rows[-1]
    yaw = math.remainder(float(last["yaw_rad"]) - float(last["true_yaw_rad"]), 2.0 * math.pi)
    return {
        "pose_error_end_m": round(err[-1], 4),
        "pose_error_max_m": round(max(err), 4),
        "yaw_error_end_deg": round(math.degrees(yaw), 2),
    }
