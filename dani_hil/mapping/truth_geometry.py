"""A scene's true geometry for the strict map scores: the room and its obstacles' polygons.

The mock's ``truth`` command writes it beside the truth map as ``truth.geometry.json``::

    {"room_m": [width, height], "obstacles": [[[x, y], ...], ...]}

metres in the scene frame, the room spanning (0, 0)..(width, height). Solid is everything
outside the room and inside any obstacle; the surface is the room's four walls and every
obstacle edge.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.errors import ConfigError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

GEOMETRY_SUFFIX = ".geometry.json"


@dataclass(frozen=True, eq=False)
class SceneGeometry:
    """The room ``width_m x height_m`` and closed obstacle polygons (``(K, 2)`` vertices)."""

    width_m: float
    height_m: float
    obstacles: tuple[FloatArray, ...] = ()
    segments: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        w, h = self.width_m, self.height_m
        if not (w > 0 and h > 0 and np.isfinite(w) and np.isfinite(h)):
            raise ConfigError(f"geometry: room must be positive, got {w!r} x {h!r}")
        walls = np.array([[0, 0, w, 0], [w, 0, w, h], [w, h, 0, h], [0, h, 0, 0]], float)
        parts = [walls]
        for poly in self.obstacles:
            if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 2:
                raise ConfigError("geometry: an obstacle needs at least 3 [x, y] points")
            parts.append(np.hstack([poly, np.roll(poly, -1, axis=0)]))
        object.__setattr__(self, "segments", np.vstack(parts).astype(np.float64))

    def is_solid(self, points_xy: FloatArray) -> BoolArray:
        """True where a point is outside the room or inside an obstacle (even-odd rule)."""
        x, y = points_xy[:, 0], points_xy[:, 1]
        solid = (x < 0) | (x > self.width_m) | (y < 0) | (y > self.height_m)
        for poly in self.obstacles:
            xa, ya = poly[:, 0][None, :], poly[:, 1][None, :]
            xb, yb = np.roll(poly[:, 0], -1)[None, :], np.roll(poly[:, 1], -1)[None, :]
            py = y[:, None]
            crosses = (ya > py) != (yb > py)
            with np.errstate(divide="ignore", invalid="ignore"):
                x_cross = xa + (py - ya) * (xb - xa) / (yb - ya)
            solid |= np.count_nonzero(crosses & (x[:, None] < x_cross), axis=1) % 2 == 1
        return np.asarray(solid)

    def to_dict(self) -> dict[str, Any]:
        return {
            "room_m": [self.width_m, self.height_m],
            "obstacles": [p.tolist() for p in self.obstacles],
        }

    @classmethod
    def from_dict(cls, data: Any, source: str = "geometry") -> SceneGeometry:
        try:
            width, height = (float(v) for v in data["room_m"])
            obstacles = tuple(np.array(p, np.float64) for p in data["obstacles"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ConfigError(f"{source}: not a scene geometry ({exc!r})") from None
        try:
            return cls(width, height, obstacles)
        except ConfigError as exc:
            raise ConfigError(f"{source}: {exc}") from None


def geometry_path_for(truth_path: str | os.PathLike[str]) -> Path:
    """Where the mock writes the geometry of a truth map: ``truth.yaml`` ->
    ``truth.geometry.json`` (same folder, same stem)."""
    path = Path(truth_path)
    return path.with_name(path.stem + GEOMETRY_SUFFIX)


def load_geometry(path: str | os.PathLike[str]) -> SceneGeometry:
    """Read a ``*.geometry.json`` file; ConfigError with a one-line reason if it is bad."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read: {exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: invalid JSON: {exc}") from None
    return SceneGeometry.from_dict(data, str(path))
