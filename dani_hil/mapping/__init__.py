"""Occupancy mapping: sonar inverse sensor model, log-odds grid, map files, evaluation.

Pure numpy; no I/O in the algorithms (``files`` is the only module that touches the disk).
A reading flows: the pose at the reading's own time (``dani_hil.robot.pose_filter``) ->
``sensor_pose`` (Eq. 8) -> a ``SonarBatch`` -> ``fuse_batch`` -> ``integrate`` (inverse model +
Algorithm 1) -> grid; the mission, its replay and the monitor place and fuse their readings
that way (``dani_hil.mission.mapper``). ``reported``: the run's map rebuilt at its end.
"""

from dani_hil.mapping.evaluate import MapScores, evaluate_map
from dani_hil.mapping.files import classify, load_map, save_map, save_png
from dani_hil.mapping.grid import OccupancyGrid, logistic, logit
from dani_hil.mapping.integrate import SonarReadings, integrate, warm_up
from dani_hil.mapping.merge import merge_grids
from dani_hil.mapping.poses import sensor_pose
from dani_hil.mapping.sensor_model import SensorModelParams, echo_flags, misses_to_clear
from dani_hil.mapping.sonar_batch import SonarBatch, fuse_batch

__all__ = [
    "MapScores",
    "OccupancyGrid",
    "SensorModelParams",
    "SonarBatch",
    "SonarReadings",
    "classify",
    "echo_flags",
    "evaluate_map",
    "fuse_batch",
    "integrate",
    "load_map",
    "logistic",
    "logit",
    "merge_grids",
    "misses_to_clear",
    "save_map",
    "save_png",
    "sensor_pose",
    "warm_up",
]
