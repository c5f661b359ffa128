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
written atomically (temp file + ``os.replace``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from dani_hil.angles import wrap_angle_closed_low
from dani_hil.atomic_file import atomic_write_bytes
from dani_hil.mapping.evaluate import MapScores
from dani_hil.mapping.files import save_npz, save_png, save_ros
from dani_hil.mapping.sensor_model import SensorModelParams
from dani_hil.mission import MissionResult

SUMMARY_KEYS = (
    "reached_goal",
    "collisions",
    "sim_time_s",
    "wall_time_s",
    "path_length_m",
    "readings",
    "exit_reason",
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
    }
    if scores is not None:
        out["map"] = {key: getattr(scores, key) for key in MAP_KEYS}
        if scores.strict is not None:
            out["map"].update({key: getattr(scores.strict, key) for key in STRICT_KEYS})
    return out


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


def write_outputs(
    out_dir: Path,
    result: MissionResult,
    scores: MapScores | None,
    params: SensorModelParams | None = None,
) -> list[Path]:
    """Write every output file into ``out_dir`` (created); returns the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    grid = result.grid
    if grid is not None:
        written += list(save_ros(grid, out_dir / "map.yaml"))
        written.append(save_npz(grid, out_dir / "map.npz", params))
        path_xy = np.array([(r.x_m, r.y_m) for r in result.trajectory]).reshape(-1, 2)
        pose = None if result.final_pose is None else tuple(result.final_pose)
        written.append(save_png(grid, out_dir / "map.png", path_xy, pose))
    traj = out_dir / "trajectory.csv"
    atomic_write_bytes(traj, trajectory_csv(result).encode("utf-8"))
    written.append(traj)
    summary_path = out_dir / "summary.json"
    text = json.dumps(summary(result, scores), indent=2) + "\n"
    atomic_write_bytes(summary_path, text.encode("utf-8"))
    written.append(summary_path)
    return written
