"""What the host may know about a ``mock:`` scene: start pose, goal, true map.

``dani_hil`` never imports ``mock_device``; it asks the mock's command line instead, exactly as
a user would: ``python -m mock_device info SCENE`` (start, goal, room as JSON) and
``python -m mock_device truth SCENE --resolution R --out DIR`` (the true occupancy map).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import unquote

from dani_hil.errors import ConfigError
from dani_hil.mapping.files import load_ros
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.truth_geometry import SceneGeometry, geometry_path_for, load_geometry

TIMEOUT_S = 60.0


@dataclass(frozen=True)
class SceneInfo:
    name: str
    start_x_m: float
    start_y_m: float
    start_yaw_rad: float
    goal_xy_m: tuple[float, float] | None
    room_wh_m: tuple[float, float]


def mock_scene_of(url: str) -> str | None:
    """The scene spec of a ``mock:SCENE?...`` URL; None for any other URL."""
    if not url.startswith("mock:"):
        return None
    body = url.removeprefix("mock:").removeprefix("//")
    scene = unquote(body.partition("?")[0])
    if not scene:
        raise ConfigError(f"{url}: no scene (expected mock:paper-1?seed=1&rtf=10)")
    return scene


def _mock_cli(args: list[str]) -> str:
    try:
        done = subprocess.run(
            [sys.executable, "-m", "mock_device", *args],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
            stdin=subprocess.DEVNULL,
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise ConfigError(f"mock_device {args[0]}: {exc}") from None
    if done.returncode != 0:
        lines = done.stderr.strip().splitlines() or [f"exit code {done.returncode}"]
        raise ConfigError(lines[-1])
    return done.stdout


def scene_info(scene: str) -> SceneInfo:
    """Start, goal and room of a built-in, random:SEED or TOML scene (ConfigError if bad)."""
    text = _mock_cli(["info", scene])
    try:
        data = json.loads(text.strip().splitlines()[-1])
        start = data["start"]
        goal = data["goal"]
        room = data["room"]
        return SceneInfo(
            name=str(data["name"]),
            start_x_m=float(start["x_m"]),
            start_y_m=float(start["y_m"]),
            start_yaw_rad=float(start["yaw_rad"]),
            goal_xy_m=None if goal is None else (float(goal["x_m"]), float(goal["y_m"])),
            room_wh_m=(float(room["width_m"]), float(room["height_m"])),
        )
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise ConfigError(f"mock_device info {scene}: unexpected output ({exc})") from None


def scene_truth(scene: str, resolution_m: float) -> tuple[OccupancyGrid, SceneGeometry]:
    """The scene's true occupancy grid at ``resolution_m`` and its geometry (walls and
    obstacle polygons, for the strict scores), written by the mock and read back."""
    if not (math.isfinite(resolution_m) and resolution_m > 0):
        raise ConfigError(f"resolution must be positive, got {resolution_m!r}")
    with tempfile.TemporaryDirectory(prefix="dani-hil-truth-") as tmp:
        _mock_cli(["truth", scene, "--resolution", repr(resolution_m), "--out", tmp])
        yaml = Path(tmp) / "truth.yaml"
        return load_ros(yaml), load_geometry(geometry_path_for(yaml))


def truth_map(scene: str, resolution_m: float) -> OccupancyGrid:
    """The scene's true occupancy grid at ``resolution_m`` (written by the mock, read back)."""
    return scene_truth(scene, resolution_m)[0]
