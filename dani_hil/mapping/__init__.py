"""Occupancy mapping: sonar inverse sensor model, log-odds grid, map files, evaluation.

Pure numpy; no I/O in the algorithms (``files`` is the only module that touches the disk).
A reading flows: SONAR samples + pose history -> ``readings_from_samples`` (pose at the
reading's time, Eq. 8, servo window) -> ``integrate`` (inverse model + Algorithm 1) -> grid.
"""

from dani_hil.mapping.evaluate import MapScores, evaluate_map
from dani_hil.mapping.files import classify, load_map, save_map, save_png
from dani_hil.mapping.grid import OccupancyGrid, logistic, logit
from dani_hil.mapping.integrate import SonarReadings, integrate, warm_up
from dani_hil.mapping.merge import merge_grids
from dani_hil.mapping.poses import interpolate_poses, readings_from_samples, sensor_pose
from dani_hil.mapping.sensor_model import SensorModelParams, echo_flags, misses_to_clear

__all__ = [
    "MapScores",
    "OccupancyGrid",
    "SensorModelParams",
    "SonarReadings",
    "classify",
    "echo_flags",
    "evaluate_map",
    "integrate",
    "interpolate_poses",
    "load_map",
    "logistic",
    "logit",
    "merge_grids",
    "misses_to_clear",
    "readings_from_samples",
    "save_map",
    "save_png",
    "sensor_pose",
    "warm_up",
]
