"""Several robots in one scene: each robot's body is solid to the others' sonar and wheels.

A multi-robot scene (``[[robot]]`` tables) runs one firmware per robot on one simulated clock
(``world_server.py``). Before a robot's firmware runs, :meth:`World.sync` shows it where the
others stand: their bodies become discs its wheels cannot enter and polygons (regular 16-gons
circumscribing the disc) its sonar echoes from. A robot that drives into another stops as at a
wall, and both report COLLISION.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from mock_device.firmwares import AnyFirmware
from mock_device.geometry import FloatArray, polygon_edges
from mock_device.scene import RobotSpec, Scene

FOOTPRINT_SIDES = 16


def robot_scene(scene: Scene, robot: RobotSpec) -> Scene:
    """The scene as one robot of it sees it at power-up: its own start pose and goal."""
    return dataclasses.replace(scene, start=robot.start, goal_xy_m=robot.goal_xy_m, robots=())


def footprint_segments(centres_xy: Sequence[tuple[float, float]], radius_m: float) -> FloatArray:
    """The edges of a regular polygon around each centre whose sides touch the disc from
    outside (so no ray passes closer to the centre than ``radius_m``), stacked ``(K*16, 4)``."""
    if not centres_xy:
        return np.empty((0, 4))
    angles = np.arange(FOOTPRINT_SIDES) * (2.0 * math.pi / FOOTPRINT_SIDES)
    vertex_r = radius_m / math.cos(math.pi / FOOTPRINT_SIDES)
    ring = np.column_stack([np.cos(angles), np.sin(angles)]) * vertex_r
    return np.vstack([polygon_edges(ring + np.asarray(c)) for c in centres_xy])


class World:
    """The robots of one scene; call :meth:`sync` before a robot's firmware runs."""

    def __init__(self, scene: Scene, firmwares: Sequence[AnyFirmware]) -> None:
        self.scene = scene
        self.firmwares = list(firmwares)

    def positions(self) -> list[tuple[float, float]]:
        return [(f.board.physics.state.x_m, f.board.physics.state.y_m) for f in self.firmwares]

    def sync(self, index: int) -> None:
        """Show robot ``index`` the others where they stand now, and pass on a contact it
        made with one of them since the last sync (both robots report COLLISION)."""
        me = self.firmwares[index]
        others = [i for i in range(len(self.firmwares)) if i != index]
        body = me.board.physics.blocked_by_body
        if body is not None:
            hit = self.firmwares[others[body]].board.physics
            hit.last_contact_s = max(hit.last_contact_s, hit.time_s)
            me.board.physics.blocked_by_body = None
        where = self.positions()
        centres = [where[i] for i in others]
        me.board.physics.other_bodies_xy = centres
        me.board.physics.other_body_radius_m = max(
            (self.firmwares[i].board.physics.params.robot_radius_m for i in others), default=0.0
        )
        extra = footprint_segments(centres, me.board.physics.other_body_radius_m)
        me.board.sonar.segments = np.vstack([self.scene.segments, extra])
