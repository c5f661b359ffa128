"""``python -m mock_device info SCENE``: a scene's room, start pose and goal as one JSON line.

The host (``dani-hil run`` on ``mock:``) learns where the robot starts and where the goal is
from this output, since ``dani_hil`` never imports ``mock_device``. Keys: ``name``, ``room``
(``width_m``, ``height_m``), ``start`` (``x_m``, ``y_m``, ``yaw_rad``), ``goal`` (``x_m``,
``y_m``, or null when the scene has none), ``obstacles`` (count), ``robots`` (the
``[[robot]]`` tables: ``name``, ``start``, ``goal`` as above; empty for a one-robot scene).
Bad scenes: one line, exit 2.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from typing import Any

from mock_device.cli import (
    OneLineParser,
    add_robot_radius,
    add_verbose,
    log_scene,
    scene_help,
    setup_logging,
)
from mock_device.scene import Scene, SceneError, load_scene

PROG = "mock_device info"
EXAMPLES = """examples:
  python -m mock_device info paper-1
  python -m mock_device info my-room.toml --robot-radius 0.18 -v
"""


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


def info_parser() -> OneLineParser:
    p = OneLineParser(
        prog=PROG,
        description="Print a scene's room, start and goal as one JSON line.",
        epilog=EXAMPLES,
    )
    p.add_argument("scene", metavar="SCENE", help=scene_help("paper-1"))
    add_robot_radius(p)
    add_verbose(p, "the scene's size to stderr")
    return p


def main(argv: Sequence[str]) -> int:
    args = info_parser().parse_args(argv)
    setup_logging(args.verbose)
    try:
        scene = load_scene(args.scene, args.robot_radius)
    except SceneError as exc:
        sys.stderr.write(f"{PROG}: error: {exc}\n")
        return 2
    log_scene(scene)
    print(json.dumps(scene_info(scene)))
    return 0
