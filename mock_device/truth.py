"""The scene's true occupancy as a ROS map_server pair (PGM + YAML), for map evaluation.

A cell is occupied (0) when its closed square touches a wall or obstacle edge or its centre is
inside solid (an obstacle or beyond the walls); every other cell is free (254). The grid has a
one-cell border around the room; image row 0 is the top (largest y); ``origin`` is the
lower-left corner of the lower-left pixel. Beside them ``STEM.geometry.json`` holds the
scene's geometry (room size and obstacle polygons, the format of
``dani_hil.mapping.truth_geometry``) for the strict scores, which need the true surface rather
than a grid. Written atomically (temp file + os.replace).
"""

from __future__ import annotations

import json
import logging
import math
import os
import tempfile
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from dani_hil.limits import check_cells
from mock_device.scene import Scene

log = logging.getLogger(__name__)

FREE = 254
OCCUPIED = 0


def truth_grid(scene: Scene, resolution_m: float) -> tuple[NDArray[np.bool_], tuple[float, float]]:
    """Occupied mask (row 0 = lowest y) and the origin (x, y) of its lower-left cell corner."""
    origin = (-resolution_m, -resolution_m)
    nx = math.ceil(scene.width_m / resolution_m - 1e-9) + 2
    ny = math.ceil(scene.height_m / resolution_m - 1e-9) + 2
    check_cells(ny, nx, f"truth map of scene {scene.name} at {resolution_m:g} m")
    xs = origin[0] + (np.arange(nx) + 0.5) * resolution_m
    ys = origin[1] + (np.arange(ny) + 0.5) * resolution_m
    gx, gy = np.meshgrid(xs, ys)
    occupied = scene.is_solid(np.column_stack([gx.ravel(), gy.ravel()])).reshape(ny, nx)
    # Every cell an edge passes through or touches: dense samples, nudged both ways so a point
    # exactly on a cell boundary marks the cells on both sides.
    seg = scene.segments
    lengths = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
    counts = np.maximum(2, np.ceil(lengths / (resolution_m / 8)).astype(int) + 1)
    t = np.concatenate([np.linspace(0.0, 1.0, c) for c in counts])
    rows = np.repeat(np.arange(len(seg)), counts)
    px = seg[rows, 0] + t * (seg[rows, 2] - seg[rows, 0])
    py = seg[rows, 1] + t * (seg[rows, 3] - seg[rows, 1])
    eps = 1e-9
    for ox in (-eps, eps):
        for oy in (-eps, eps):
            j = np.floor((px + ox - origin[0]) / resolution_m).astype(int)
            i = np.floor((py + oy - origin[1]) / resolution_m).astype(int)
            keep = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
            occupied[i[keep], j[keep]] = True
    return occupied, origin


def _atomic_write(path: Path, data: bytes) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def geometry_json(scene: Scene) -> str:
    """The scene's room and obstacle polygons as JSON (``{"room_m": ..., "obstacles": ...}``)."""
    data = {
        "room_m": [scene.width_m, scene.height_m],
        "obstacles": [np.asarray(p, float).tolist() for p in scene.obstacles],
    }
    return json.dumps(data)


def write_truth(scene: Scene, resolution_m: float, out_dir: Path, stem: str = "truth") -> Path:
    """Write ``stem.pgm``, ``stem.yaml`` and ``stem.geometry.json`` into ``out_dir``; returns
    the YAML path."""
    occupied, origin = truth_grid(scene, resolution_m)
    image = np.where(occupied, OCCUPIED, FREE).astype(np.uint8)[::-1]  # row 0 at the top
    height, width = image.shape
    out_dir.mkdir(parents=True, exist_ok=True)
    pgm = out_dir / f"{stem}.pgm"
    _atomic_write(pgm, f"P5\n{width} {height}\n255\n".encode("ascii") + image.tobytes())
    log.info(
        "%s: %d x %d cells at %g m, %d occupied",
        pgm,
        width,
        height,
        resolution_m,
        int(occupied.sum()),
    )
    yaml = out_dir / f"{stem}.yaml"
    text = (
        f"image: {pgm.name}\n"
        f"resolution: {resolution_m!r}\n"
        f"origin: [{origin[0]!r}, {origin[1]!r}, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        "mode: trinary\n"
    )
    _atomic_write(yaml, text.encode("ascii"))
    _atomic_write(out_dir / f"{stem}.geometry.json", geometry_json(scene).encode("ascii"))
    return yaml
