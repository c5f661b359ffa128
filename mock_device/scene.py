"""Scenes: a rectangular room, box and polygon obstacles, the robot's start pose and a goal.

A scene comes from a TOML file (format in docs/mock-device.md), a built-in name (``paper-1``
..., the files in ``mock_device/scenes/``) or ``random:SEED`` (a generated room with a path from
start to goal wide enough for the robot). Everything is in metres in the scene frame: x east,
y north, the room spans (0, 0)..(width, height); yaw counter-clockwise from +x.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dani_hil.errors import ConfigError, SizeLimitError
from mock_device.geometry import (
    FloatArray,
    box_corners,
    point_segment_distance,
    points_in_polygon,
    polygon_edges,
)

DEFAULT_ROBOT_RADIUS_M = 0.2
RANDOM_PREFIX = "random:"
#: Limits on a scene, checked as it is read: a room side longer than this, more obstacles or
#: more vertices cannot be meant for a small robot, and would make the sonar's ray casts and
#: the truth map (a grid over the whole room) cost gigabytes.
MAX_ROOM_SIDE_M = 200.0
MAX_OBSTACLES = 2000
MAX_VERTICES = 20000
_SOLVABILITY_CELL_M = 0.05
_SOLVABILITY_MARGIN_M = 0.05  # free space kept around the robot disc on the checked path


class SceneError(ConfigError):
    """A scene file or name is invalid; the message is one line naming the problem."""


class SceneSizeError(SceneError, SizeLimitError):
    """A scene past one of the limits (room side, obstacles, vertices)."""


@dataclass(frozen=True)
class StartPose:
    x_m: float
    y_m: float
    yaw_rad: float


@dataclass(frozen=True)
class RobotSpec:
    """One robot of a multi-robot scene (a ``[[robot]]`` table)."""

    name: str
    start: StartPose
    goal_xy_m: tuple[float, float] | None


@dataclass(frozen=True, eq=False)
class Scene:
    """An immutable scene. ``obstacles`` are closed polygons (``(K, 2)`` vertex arrays)."""

    name: str
    width_m: float
    height_m: float
    obstacles: tuple[FloatArray, ...]
    start: StartPose
    goal_xy_m: tuple[float, float] | None
    #: ``[[robot]]`` tables; empty for a one-robot scene (``start``/``goal`` are the robot's).
    #: With robots, ``start``/``goal_xy_m`` are the first robot's.
    robots: tuple[RobotSpec, ...] = ()
    segments: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        w, h = self.width_m, self.height_m
        walls = np.array([[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]], dtype=float)
        parts = [walls, *(polygon_edges(p) for p in self.obstacles)]
        object.__setattr__(self, "segments", np.vstack(parts))

    def convex_corners(self) -> FloatArray:
        """Obstacle vertices that point out into the room (they scatter sonar echoes)."""
        out = []
        for poly in self.obstacles:
            prev, nxt = np.roll(poly, 1, axis=0), np.roll(poly, -1, axis=0)
            x, y = poly[:, 0], poly[:, 1]
            area2 = float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
            a, b = poly - prev, nxt - poly
            turn = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
            out.append(poly[turn * area2 > 0])  # turning with the winding: convex
        return np.vstack(out) if out else np.empty((0, 2))

    def is_solid(self, points_xy: FloatArray) -> np.ndarray[Any, np.dtype[np.bool_]]:
        """True where a point is outside the room or inside an obstacle."""
        x, y = points_xy[:, 0], points_xy[:, 1]
        solid = (x < 0) | (x > self.width_m) | (y < 0) | (y > self.height_m)
        for polygon in self.obstacles:
            solid |= points_in_polygon(points_xy, polygon)
        return np.asarray(solid)

    def clearance_m(self, x_m: float, y_m: float) -> float:
        """Distance from a point to the nearest wall or obstacle edge (0 inside solid)."""
        point = np.array([[x_m, y_m]])
        if self.is_solid(point)[0]:
            return 0.0
        return float(point_segment_distance(point, self.segments).min())


# -- loading ---------------------------------------------------------------------------------

_TOP_KEYS = {"name", "description", "room", "box", "polygon", "start", "goal", "robot"}
_ROBOT_KEYS = {"name", "start", "goal"}
_ROOM_KEYS = {"width", "height"}
_BOX_KEYS = {"x", "y", "w", "h", "yaw_deg"}
_POLYGON_KEYS = {"points"}
_START_KEYS = {"x", "y", "yaw_deg"}
_GOAL_KEYS = {"x", "y"}


def builtin_names() -> list[str]:
    """Names of the scenes shipped in mock_device/scenes/ (plus the ``random:SEED`` family)."""
    folder = resources.files("mock_device").joinpath("scenes")
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def load_scene(spec: str, robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M) -> Scene:
    """Load a scene by built-in name, ``random:SEED`` or TOML path; raises SceneError."""
    if spec.startswith(RANDOM_PREFIX):
        text = spec[len(RANDOM_PREFIX) :]
        try:
            seed = int(text)
        except ValueError:
            raise SceneError(f"scene {spec!r}: SEED must be a non-negative integer") from None
        if seed < 0:
            raise SceneError(f"scene {spec!r}: SEED must be a non-negative integer")
        return random_scene(seed, robot_radius_m)
    folder = resources.files("mock_device").joinpath("scenes")
    builtin = folder.joinpath(f"{spec}.toml")
    if "/" not in spec and not spec.endswith(".toml") and builtin.is_file():
        return parse_scene(builtin.read_text(encoding="utf-8"), spec, robot_radius_m)
    path = Path(spec)
    if path.is_dir():
        raise SceneError(f"scene {spec!r} is a directory, not a scene file (a .toml)")
    if not path.is_file():
        names = ", ".join([*builtin_names(), "random:SEED"])
        raise SceneError(f"scene {spec!r}: no such file or built-in scene (built-ins: {names})")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(f"scene {spec}: cannot read: {exc}") from None
    return parse_scene(text, path.stem, robot_radius_m, source=str(path))


def parse_scene(
    text: str, default_name: str, robot_radius_m: float, source: str | None = None
) -> Scene:
    """Parse and validate scene TOML text."""
    where = f"scene {source or default_name}"
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where}: invalid TOML: {exc}") from None
    _check_keys(data, _TOP_KEYS, where, "the top level")
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise SceneError(f"{where}: name must be a non-empty string")
    if "description" in data and not isinstance(data["description"], str):
        raise SceneError(f"{where}: description must be a string")
    room = _table(data, "room", where, required=True)
    _check_keys(room, _ROOM_KEYS, where, "[room]")
    width = _number(room, "width", where, "[room]", positive=True)
    height = _number(room, "height", where, "[room]", positive=True)
    for label, side in (("width", width), ("height", height)):
        if side > MAX_ROOM_SIDE_M:
            raise SceneSizeError(
                f"{where}: [room] {label} {side:g} m is over the limit of {MAX_ROOM_SIDE_M:g} m"
            )
    box_tables = _array_of_tables(data, "box", where)
    polygon_tables = _array_of_tables(data, "polygon", where)
    count = len(box_tables) + len(polygon_tables)
    if count > MAX_OBSTACLES:
        raise SceneSizeError(
            f"{where}: {count} obstacles ([[box]] and [[polygon]]) is over the limit of "
            f"{MAX_OBSTACLES}"
        )

    obstacles: list[FloatArray] = []
    for i, box in enumerate(box_tables):
        ctx = f"[[box]] #{i + 1}"
        _check_keys(box, _BOX_KEYS, where, ctx)
        corners = box_corners(
            _number(box, "x", where, ctx),
            _number(box, "y", where, ctx),
            _number(box, "w", where, ctx, positive=True),
            _number(box, "h", where, ctx, positive=True),
            math.radians(_number(box, "yaw_deg", where, ctx, default=0.0)),
        )
        obstacles.append(corners)
    for i, polygon in enumerate(polygon_tables):
        ctx = f"[[polygon]] #{i + 1}"
        _check_keys(polygon, _POLYGON_KEYS, where, ctx)
        obstacles.append(_polygon_points(polygon, where, ctx))

    robots = _robots(data, where)
    if robots:
        if "start" in data or "goal" in data:
            raise SceneError(f"{where}: use either [start]/[goal] or [[robot]] tables, not both")
        start, goal = robots[0].start, robots[0].goal_xy_m
    else:
        start, goal = _start_goal(data, where)
    vertices = sum(len(p) for p in obstacles)
    if vertices > MAX_VERTICES:
        raise SceneSizeError(
            f"{where}: {vertices} obstacle vertices is over the limit of {MAX_VERTICES}"
        )
    _check_inside(obstacles, width, height, where, len(box_tables))
    scene = Scene(name, width, height, tuple(obstacles), start, goal, robots)
    _check_placement(scene, robot_radius_m, where)
    return scene


def _start_goal(data: dict[str, Any], where: str) -> tuple[StartPose, tuple[float, float] | None]:
    start_t = _table(data, "start", where, required=True)
    _check_keys(start_t, _START_KEYS, where, "[start]")
    start = StartPose(
        _number(start_t, "x", where, "[start]"),
        _number(start_t, "y", where, "[start]"),
        math.radians(_number(start_t, "yaw_deg", where, "[start]", default=0.0)),
    )
    goal: tuple[float, float] | None = None
    if "goal" in data:
        goal_t = _table(data, "goal", where, required=True)
        _check_keys(goal_t, _GOAL_KEYS, where, "[goal]")
        goal = (_number(goal_t, "x", where, "[goal]"), _number(goal_t, "y", where, "[goal]"))
    return start, goal


def _robots(data: dict[str, Any], where: str) -> tuple[RobotSpec, ...]:
    """The ``[[robot]]`` tables: ``name``, ``start = [x, y, yaw_deg]``, ``goal = [x, y]``."""
    robots: list[RobotSpec] = []
    for i, table in enumerate(_array_of_tables(data, "robot", where)):
        ctx = f"[[robot]] #{i + 1}"
        _check_keys(table, _ROBOT_KEYS, where, ctx)
        name = table.get("name")
        if not isinstance(name, str) or not name.isidentifier():
            raise SceneError(f"{where}: {ctx} name must be a word of letters, digits or _")
        if any(r.name == name for r in robots):
            raise SceneError(f"{where}: {ctx} name {name!r} is used twice")
        x, y, yaw_deg = _numbers(table, "start", 3, where, ctx)
        goal = _numbers(table, "goal", 2, where, ctx) if "goal" in table else None
        start = StartPose(x, y, math.radians(yaw_deg))
        robots.append(RobotSpec(name, start, None if goal is None else (goal[0], goal[1])))
    return tuple(robots)


def _numbers(
    table: dict[str, Any], key: str, count: int, where: str, ctx: str
) -> tuple[float, ...]:
    value = table.get(key)
    ok = isinstance(value, list) and len(value) == count
    ok = ok and all(
        isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
        for v in value  # type: ignore[union-attr]
    )
    if not ok:
        raise SceneError(f"{where}: {ctx} {key} must be a list of {count} numbers")
    return tuple(float(v) for v in value)  # type: ignore[union-attr]


def _check_inside(
    obstacles: list[FloatArray], width: float, height: float, where: str, boxes: int
) -> None:
    """Every obstacle must reach into the room: one wholly outside it is a typo (a swapped
    coordinate, centimetres for metres), and the sonar could never see it."""
    for i, poly in enumerate(obstacles):
        lo, hi = poly.min(axis=0), poly.max(axis=0)
        if hi[0] <= 0 or hi[1] <= 0 or lo[0] >= width or lo[1] >= height:
            ctx = f"[[box]] #{i + 1}" if i < boxes else f"[[polygon]] #{i - boxes + 1}"
            raise SceneError(
                f"{where}: {ctx} spans ({lo[0]:g}, {lo[1]:g})..({hi[0]:g}, {hi[1]:g}), entirely "
                f"outside the room (0..{width:g} x 0..{height:g})"
            )


def _check_placement(scene: Scene, radius_m: float, where: str) -> None:
    places = [("start", scene.start.x_m, scene.start.y_m)]
    if scene.goal_xy_m is not None:
        places.append(("goal", *scene.goal_xy_m))
    for r in scene.robots:
        places.append((f"robot {r.name} start", r.start.x_m, r.start.y_m))
        if r.goal_xy_m is not None:
            places.append((f"robot {r.name} goal", *r.goal_xy_m))
    starts = [(r.name, r.start.x_m, r.start.y_m) for r in scene.robots]
    goals = [(r.name, *r.goal_xy_m) for r in scene.robots if r.goal_xy_m is not None]
    for kind, spots in (("start", starts), ("goal", goals)):
        for i, (a, ax, ay) in enumerate(spots):
            for b, bx, by in spots[i + 1 :]:
                if math.hypot(ax - bx, ay - by) < 2.0 * radius_m:
                    raise SceneError(
                        f"{where}: robots {a} and {b} overlap at their {kind}s "
                        f"(closer than {2.0 * radius_m:g} m)"
                    )
    for label, x, y in places:
        if not (0.0 < x < scene.width_m and 0.0 < y < scene.height_m):
            raise SceneError(
                f"{where}: {label} ({x:g}, {y:g}) is outside the room "
                f"(0..{scene.width_m:g} x 0..{scene.height_m:g})"
            )
        clearance = scene.clearance_m(x, y)
        if clearance < radius_m:
            raise SceneError(
                f"{where}: {label} ({x:g}, {y:g}) overlaps a wall or obstacle: the robot "
                f"(radius {radius_m:g} m) needs that much clearance, it has {clearance:.3f} m"
            )


def _check_keys(table: dict[str, Any], allowed: set[str], where: str, ctx: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise SceneError(
            f"{where}: unknown key {unknown[0]!r} in {ctx} (allowed: {', '.join(sorted(allowed))})"
        )


def _table(data: dict[str, Any], key: str, where: str, required: bool) -> dict[str, Any]:
    value = data.get(key)
    if value is None and required:
        raise SceneError(f"{where}: missing [{key}] table")
    if not isinstance(value, dict):
        raise SceneError(f"{where}: {key} must be a table ([{key}])")
    return value


def _array_of_tables(data: dict[str, Any], key: str, where: str) -> list[dict[str, Any]]:
    value = data.get(key, [])
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise SceneError(f"{where}: {key} must be an array of tables ([[{key}]])")
    return value


def _number(
    table: dict[str, Any],
    key: str,
    where: str,
    ctx: str,
    positive: bool = False,
    default: float | None = None,
) -> float:
    if key not in table:
        if default is not None:
            return default
        raise SceneError(f"{where}: missing key {key!r} in {ctx}")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise SceneError(f"{where}: {ctx} {key} must be a number, got {value!r}")
    if positive and value <= 0:
        raise SceneError(f"{where}: {ctx} {key} must be positive, got {value!r}")
    return float(value)


def _polygon_points(table: dict[str, Any], where: str, ctx: str) -> FloatArray:
    points = table.get("points")
    ok = isinstance(points, list) and len(points) >= 3
    ok = ok and all(
        isinstance(p, list)
        and len(p) == 2
        and all(isinstance(c, int | float) and not isinstance(c, bool) for c in p)
        for p in points  # type: ignore[union-attr]
    )
    if not ok:
        raise SceneError(f"{where}: {ctx} points must be a list of at least 3 [x, y] pairs")
    array = np.array(points, dtype=float)
    x, y = array[:, 0], array[:, 1]
    area = 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    if abs(area) < 1e-6:
        raise SceneError(f"{where}: {ctx} has zero area")
    return array


# -- generated rooms -------------------------------------------------------------------------


def random_scene(seed: int, robot_radius_m: float = DEFAULT_ROBOT_RADIUS_M) -> Scene:
    """A seeded room with 3-6 obstacles and a path from start to goal with room for the robot."""
    for attempt in range(200):
        rng = np.random.default_rng([seed, attempt])
        scene = _draw_room(rng, seed, robot_radius_m)
        if scene is not None and path_exists(scene, robot_radius_m + _SOLVABILITY_MARGIN_M):
            return scene
    raise SceneError(f"scene random:{seed}: could not generate a solvable room")  # pragma: no cover


def _draw_room(rng: np.random.Generator, seed: int, radius_m: float) -> Scene | None:
    width = float(np.round(rng.uniform(5.0, 8.0), 1))
    height = float(np.round(rng.uniform(4.0, 6.0), 1))
    start = StartPose(0.6, float(np.round(rng.uniform(0.8, height - 0.8), 2)), 0.0)
    goal = (width - 0.6, float(np.round(rng.uniform(0.8, height - 0.8), 2)))
    keep_clear = [(start.x_m, start.y_m), goal]
    obstacles: list[FloatArray] = []
    for _ in range(int(rng.integers(3, 7))):
        cx = rng.uniform(1.3, width - 1.3)
        cy = rng.uniform(0.5, height - 0.5)
        w, h = rng.uniform(0.25, 1.0, size=2)
        yaw = rng.uniform(0.0, math.pi) if rng.random() < 0.5 else 0.0
        if rng.random() < 0.25:  # a triangle now and then, to exercise polygons
            angles = np.sort(rng.uniform(0, 2 * math.pi, size=3))
            size = rng.uniform(0.25, 0.5)
            poly = np.column_stack([cx + size * np.cos(angles), cy + size * np.sin(angles)])
        else:
            poly = box_corners(cx, cy, w, h, yaw)
        if np.any(poly[:, 0] < 0.1) or np.any(poly[:, 0] > width - 0.1):
            continue
        if np.any(poly[:, 1] < 0.1) or np.any(poly[:, 1] > height - 0.1):
            continue
        edges = polygon_edges(poly)
        near = point_segment_distance(np.array(keep_clear), edges).min() < radius_m + 0.3
        if near or points_in_polygon(np.array(keep_clear), poly).any():
            continue
        obstacles.append(poly)
    if len(obstacles) < 2:
        return None
    return Scene(f"random:{seed}", width, height, tuple(obstacles), start, goal)


def path_exists(scene: Scene, inflation_m: float, cell_m: float = _SOLVABILITY_CELL_M) -> bool:
    """True when start and goal are 4-connected through cells farther than ``inflation_m``
    from every wall and obstacle (a breadth-first flood fill on an inflated grid)."""
    if scene.goal_xy_m is None:
        return True
    nx = math.ceil(scene.width_m / cell_m)
    ny = math.ceil(scene.height_m / cell_m)
    xs = (np.arange(nx) + 0.5) * cell_m
    ys = (np.arange(ny) + 0.5) * cell_m
    gx, gy = np.meshgrid(xs, ys)
    points = np.column_stack([gx.ravel(), gy.ravel()])
    free = point_segment_distance(points, scene.segments).min(axis=1) > inflation_m
    free &= ~scene.is_solid(points)
    from scipy import ndimage  # only random scenes need it; keeps start-up quick

    labels, _count = ndimage.label(free.reshape(ny, nx))

    def cell(x: float, y: float) -> int:
        i = min(ny - 1, int(y / cell_m))
        j = min(nx - 1, int(x / cell_m))
        return int(labels[i, j])

    a = cell(scene.start.x_m, scene.start.y_m)
    b = cell(*scene.goal_xy_m)
    return a != 0 and a == b
