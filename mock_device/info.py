"""``python -m mock_device info SCENE``: a scene's room, start pose and goal as one JSON line.

The host (``dani-hil run`` on ``mock:``) learns where the robot starts and where the goal is
from this output, since ``dani_hil`` never imports ``mock_device``. Keys: ``name``, ``room``
(``width_m``, ``height_m``), ``start`` (``x_m``, ``y_m``, ``yaw_rad``), ``goal`` (``x_m``,
``y_m``, or null when the scene has none), ``obstacles`` (count), ``robots`` (the
``[[robot]]`` tables: ``name``, ``start``, ``goal`` as above; empty for a one-robot scene).
Bad scenes: one line, exit 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

from mock_device.scene import DEFAULT_ROBOT_RADIUS_M, Scene, SceneError, load_scene

PROG = "mock_device info"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def scene_info(scene: Scene) -> dict[str, Any]:
    """The JSON-ready description of a scene (SI units, scene frame)."""
    goal = scene.goal_xy_m
    return {
        "name": scene.name,
        "room": {"width_m": scene.width_m, "height_m": scene.height_m},
        "start": {"x_m": scene.start.x_m, "y_m": scene.start.y_m, "yaw_rad": scene.start.yaw_rad},
        "goal": None if goal is None else {"x_m": goal[0], "y_m": goal[1]},
        "obstacles": len(scene.obstacles),
        "robots": [
            {
                "name": r.name,
                "start": {"x_m": r.start.x_m, "y_m": r.start.y_m, "yaw_rad": r.start.yaw_rad},
                "goal": None
                if r.goal_xy_m is None
                else {"x_m": r.goal_xy_m[0], "y_m": r.goal_xy_m[1]},
            }
            for r in scene.robots
        ],
    }


def main(argv: Sequence[str]) -> int:
    parser = _Parser(prog=PROG, description="Print a scene's room, start and goal as JSON.")
    parser.add_argument("scene", metavar="SCENE", help="built-in name, random:SEED or a TOML file")
    parser.add_argument("--robot-radius", type=float, default=DEFAULT_ROBOT_RADIUS_M, metavar="M")
    args = parser.parse_args(argv)
    try:
        scene = load_scene(args.scene, args.robot_radius)
    except SceneError as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return 2
    print(json.dumps(scene_info(scene)))
    return 0
