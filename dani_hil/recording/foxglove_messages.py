"""Foxglove's well-known messages as JSON (pure functions; the JSON encoding Foxglove reads).

Each function returns one message as a dict in the JSON encoding of Foxglove's schemas
(``foxglove_schemas.json``, generated from the definitions foxglove-sdk ships): times as
``{"sec", "nsec"}``, bytes as base64, enums as their numbers, every field present. Frames:
``map`` (the mission's map frame; on the mock, the scene's), ``base_link`` (the robot's point P,
x forward, y left) and ``sonar`` (the transducer, x along the beam: the servo angle turns it).
"""

from __future__ import annotations

import base64
import functools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

MAP_FRAME = "map"
BASE_FRAME = "base_link"
SONAR_FRAME = "sonar"

FLOAT32 = 7  # foxglove.NumericType
LINE_STRIP = 0  # foxglove.LinePrimitive.Type
LOG_LEVELS = {"DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "FATAL": 5}  # foxglove.Log.Level

Color = tuple[float, float, float, float]
ECHO = (1.0, 0.55, 0.0, 0.45)
NO_ECHO = (0.6, 0.6, 0.6, 0.2)
PATH = (0.1, 0.5, 1.0, 1.0)
TRUE_PATH = (0.2, 0.8, 0.2, 1.0)
HEADING = (1.0, 0.2, 0.8, 1.0)
GOAL = (0.9, 0.1, 0.1, 0.8)
CONE_SEGMENTS = 6
ECHO_ARC_POINTS = 5


def stamp(t_ns: int) -> dict[str, int]:
    """foxglove time of Unix nanoseconds."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _duration(seconds: float) -> dict[str, int]:
    sec, nsec = divmod(round(seconds * 1e9), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _xyz(x: float, y: float, z: float = 0.0) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _yaw(yaw_rad: float) -> dict[str, float]:
    """The quaternion of a rotation by ``yaw_rad`` about z."""
    half = 0.5 * float(yaw_rad)
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def _pose(x: float = 0.0, y: float = 0.0, yaw_rad: float = 0.0) -> dict[str, Any]:
    return {"position": _xyz(x, y), "orientation": _yaw(yaw_rad)}


def _color(c: Color) -> dict[str, float]:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def grid(
    t_ns: int,
    probability: npt.ArrayLike,
    resolution_m: float,
    origin_xy_m: tuple[float, float],
) -> dict[str, Any]:
    """foxglove.Grid of an occupancy grid: one FLOAT32 field ``probability`` (occupied, 0..1),
    rows along +y from the grid's corner at ``origin_xy_m`` (row 0 at the bottom, as ours)."""
    cells = np.ascontiguousarray(probability, dtype="<f4")
    cols = cells.shape[1]
    return {
        "timestamp": stamp(t_ns),
        "frame_id": MAP_FRAME,
        "pose": _pose(origin_xy_m[0], origin_xy_m[1]),
        "column_count": int(cols),
        "cell_size": {"x": float(resolution_m), "y": float(resolution_m)},
        "row_stride": 4 * int(cols),
        "cell_stride": 4,
        "fields": [{"name": "probability", "offset": 0, "type": FLOAT32}],
        "data": base64.b64encode(cells.tobytes()).decode("ascii"),
    }


def pose_in_frame(t_ns: int, x_m: float, y_m: float, yaw_rad: float) -> dict[str, Any]:
    """foxglove.PoseInFrame of a robot pose in the map frame."""
    return {"timestamp": stamp(t_ns), "frame_id": MAP_FRAME, "pose": _pose(x_m, y_m, yaw_rad)}


def frame_transform(
    t_ns: int, parent: str, child: str, x_m: float, y_m: float, yaw_rad: float
) -> dict[str, Any]:
    """foxglove.FrameTransform: ``child``'s pose in ``parent`` (planar)."""
    return {
        "timestamp": stamp(t_ns),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": _xyz(x_m, y_m),
        "rotation": _yaw(yaw_rad),
    }


def _entity(t_ns: int, frame_id: str, entity_id: str, **primitives: list[Any]) -> dict[str, Any]:
    entity: dict[str, Any] = {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "id": entity_id,
        "lifetime": _duration(0.0),  # until replaced by the next entity of this id
        "frame_locked": False,
        "metadata": [],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts"):
        entity[kind] = primitives.get(kind, [])
    entity["models"] = []
    return entity


def scene_update(*entities: dict[str, Any]) -> dict[str, Any]:
    return {"deletions": [], "entities": list(entities)}


@functools.lru_cache(maxsize=8)
def _rim(beam_width_rad: float) -> tuple[tuple[float, float], ...]:
    """Unit vectors across the beam, edge to edge (a cone's rim is these times the range)."""
    half = 0.5 * beam_width_rad
    step = beam_width_rad / CONE_SEGMENTS
    return tuple((math.cos(-half + i * step), math.sin(-half + i * step))
                 for i in range(CONE_SEGMENTS + 1))  # fmt: skip


_FAN = [v for i in range(1, CONE_SEGMENTS + 1) for v in (0, i, i + 1)]  # apex, rim i, rim i+1


def sonar_cone(t_ns: int, range_m: float, beam_width_rad: float, echo: bool) -> dict[str, Any]:
    """foxglove.SceneUpdate: one ping as a flat wedge in the sonar frame (apex at the
    transducer, ``range_m`` long, the beam's full width; a fan of triangles over the apex and
    the rim), orange for an echo, grey without."""
    r = float(range_m)
    points = [_xyz(0.0, 0.0), *(_xyz(r * c, r * s) for c, s in _rim(float(beam_width_rad)))]
    wedge = {
        "pose": _pose(),
        "points": points,
        "color": _color(ECHO if echo else NO_ECHO),
        "colors": [],
        "indices": _FAN,
    }
    return scene_update(_entity(t_ns, SONAR_FRAME, "sonar", triangles=[wedge]))


def laser_scan(t_ns: int, range_m: float, beam_width_rad: float) -> dict[str, Any]:
    """foxglove.LaserScan of one echo, as the arc of the beam at its range in the sonar frame
    (the echo came from somewhere across the cone; the 3D panel keeps the points for its decay
    time, so the echoes trace the walls). Several points: Foxglove spaces a scan's points by
    (end - start) / (count - 1)."""
    half = 0.5 * float(beam_width_rad)
    return {
        "timestamp": stamp(t_ns),
        "frame_id": SONAR_FRAME,
        "pose": _pose(),
        "start_angle": -half,
        "end_angle": half,
        "ranges": [float(range_m)] * ECHO_ARC_POINTS,
        "intensities": [],
    }


def plan(
    t_ns: int,
    pose: tuple[float, float, float] | None,
    heading_rad: float | None,
    goal_xy_m: tuple[float, float] | None,
) -> dict[str, Any]:
    """foxglove.SceneUpdate in the map frame: the planned direction as an arrow from the robot
    (none when the planner did not run) and the goal as a disc with a label."""
    arrows, cylinders, texts = [], [], []
    if pose is not None and heading_rad is not None:
        arrows.append(
            {
                "pose": _pose(pose[0], pose[1], heading_rad),
                "shaft_length": 0.3,
                "shaft_diameter": 0.02,
                "head_length": 0.08,
                "head_diameter": 0.06,
                "color": _color(HEADING),
            }
        )
    if goal_xy_m is not None:
        gx, gy = goal_xy_m
        cylinders.append(
            {
                "pose": _pose(gx, gy),
                "size": _xyz(0.15, 0.15, 0.02),
                "bottom_scale": 1.0,
                "top_scale": 1.0,
                "color": _color(GOAL),
            }
        )
        texts.append(
            {
                "pose": {"position": _xyz(gx, gy, 0.1), "orientation": _yaw(0.0)},
                "billboard": True,
                "font_size": 14.0,
                "scale_invariant": True,
                "color": _color(GOAL),
                "text": "goal",
            }
        )
    heading = _entity(t_ns, MAP_FRAME, "heading", arrows=arrows)
    goal = _entity(t_ns, MAP_FRAME, "goal", cylinders=cylinders, texts=texts)
    return scene_update(heading, goal)


def _line(points: Sequence[tuple[float, float]], color: Color) -> dict[str, Any]:
    return {
        "type": LINE_STRIP,
        "pose": _pose(),
        "thickness": 0.02,
        "scale_invariant": False,
        "points": [_xyz(x, y) for x, y in points],
        "color": _color(color),
        "colors": [],
        "indices": [],
    }


def trajectory(
    t_ns: int,
    estimated: Sequence[tuple[float, float]],
    true: Sequence[tuple[float, float]] = (),
) -> dict[str, Any]:
    """foxglove.SceneUpdate in the map frame: the estimated path (blue) and, on a simulator,
    the true one (green), as line strips."""
    entities = [_entity(t_ns, MAP_FRAME, "path", lines=[_line(estimated, PATH)])]
    if true:
        entities.append(_entity(t_ns, MAP_FRAME, "true_path", lines=[_line(true, TRUE_PATH)]))
    return scene_update(*entities)


def log_line(t_ns: int, level: str, name: str, message: str) -> dict[str, Any]:
    """foxglove.Log (``level``: DEBUG, INFO, WARNING, ERROR or FATAL)."""
    return {
        "timestamp": stamp(t_ns),
        "level": LOG_LEVELS.get(level, LOG_LEVELS["INFO"]),
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }
