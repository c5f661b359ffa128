"""Map files: ROS map_server / nav2 ``NAME.pgm`` + ``NAME.yaml``, lossless ``NAME.npz``, and a
``NAME.png`` picture in the paper's colours (``picture.py``). Every write is atomic (temp file +
``os.replace``). Every read checks what it is given (``map_yaml.py`` the YAML, ``images.py`` any
image, ``load_npz`` the npz) and the declared size against the cell limit (``dani_hil.limits``)
before allocating; a bad file is one MapFileError line.

Cell classes (the trinary view used by the ROS files, the PNG, ``map show`` and ``map eval``):
occupied when ``p > occupied_thresh`` (0.65), free when ``p < free_thresh`` (0.196), else unknown
— the same thresholds the YAML announces, so a saved map means the same thing to nav2.

ROS format: pixels 254 free, 0 occupied, 205 unknown; image row 0 is the top (highest y);
``origin`` is the lower-left pixel's corner; ``negate: 0``, ``mode: trinary``. Under nav2's load
rule (occupancy = (255 - v) / 255; occupied if > occupied_thresh, free if < free_thresh) 254 reads
0.004 (free), 0 reads 1.0 (occupied) and 205 reads 0.19608 — *above* our free_thresh 0.196, so
unknown stays unknown (nav2's saver writes free_thresh 0.25 and loses it: slam_toolbox #587).
Loading a trinary map gives log-odds ``logit(p_clamp_max)`` / ``logit(p_clamp_min)`` / 0.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.atomic_file import atomic_write_bytes as atomic_write_bytes  # re-exported
from dani_hil.errors import ConfigError, MapFileError
from dani_hil.limits import check_cells
from dani_hil.mapping import picture
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.images import png_bytes, read_png, read_shade
from dani_hil.mapping.map_yaml import FREE_THRESH as FREE_THRESH  # re-exported
from dani_hil.mapping.map_yaml import OCCUPIED_THRESH as OCCUPIED_THRESH
from dani_hil.mapping.map_yaml import read_map_yaml
from dani_hil.mapping.picture import draw_cross, draw_disc, draw_polyline, draw_ring
from dani_hil.mapping.sensor_model import SensorModelParams

#: ROS class values (nav_msgs/OccupancyGrid): -1 unknown, 0 free, 100 occupied.
UNKNOWN, FREE, OCCUPIED = -1, 0, 100
PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN = 254, 0, 205
#: The paper's colours (Fig. 10-12): blue free, red occupied, green unknown.
PNG_COLOURS = {FREE: (40, 90, 230), OCCUPIED: (220, 30, 30), UNKNOWN: (60, 170, 70)}
#: The map_server greys (nav2, RViz): free white, occupied black, unknown grey.
ROS_COLOURS = {
    FREE: (PGM_FREE, PGM_FREE, PGM_FREE),
    OCCUPIED: (PGM_OCCUPIED, PGM_OCCUPIED, PGM_OCCUPIED),
    UNKNOWN: (PGM_UNKNOWN, PGM_UNKNOWN, PGM_UNKNOWN),
}
PALETTES: dict[str, dict[int, tuple[int, int, int]]] = {"paper": PNG_COLOURS, "ros": ROS_COLOURS}
NPZ_FORMAT = "dani-hil-map/1"
PNG_TEXT_KEY = "dani-hil"

ClassArray = NDArray[np.int8]


def path_colour(palette: str) -> tuple[int, int, int]:
    return picture.PATH_COLOUR if palette == "paper" else picture.PATH_COLOUR_ON_GREY


def palette_colours(name: str) -> dict[int, tuple[int, int, int]]:
    if name not in PALETTES:
        raise ConfigError(f"unknown palette {name!r} (use {', '.join(PALETTES)})")
    return PALETTES[name]


# -- classes ------------------------------------------------------------------------------------
def classify(
    grid: OccupancyGrid, occupied_thresh: float = OCCUPIED_THRESH, free_thresh: float = FREE_THRESH
) -> ClassArray:
    """Trinary classes of the cells (rows bottom-up, like the grid): -1 / 0 / 100."""
    p = grid.probability()
    out = np.full(p.shape, UNKNOWN, np.int8)
    out[p < free_thresh] = FREE
    out[p > occupied_thresh] = OCCUPIED
    return out


def grid_from_classes(
    classes: NDArray[np.integer[Any]],
    resolution_m: float,
    origin_xy_m: tuple[float, float],
    params: SensorModelParams | None = None,
) -> OccupancyGrid:
    """A grid holding trinary classes as log-odds at the clamp bounds (0 for unknown)."""
    lo, hi = (params or SensorModelParams()).clamp_log_odds
    log_odds = np.zeros(classes.shape, np.float32)
    log_odds[classes == FREE] = lo
    log_odds[classes == OCCUPIED] = hi
    return OccupancyGrid(log_odds, resolution_m, origin_xy_m)


# -- ROS map_server / nav2 ------------------------------------------------------------------------
def ros_yaml_text(image_name: str, resolution_m: float, origin_xy_m: tuple[float, float]) -> str:
    return (
        f"image: {image_name}\n"
        "mode: trinary\n"
        f"resolution: {resolution_m!r}\n"
        f"origin: [{origin_xy_m[0]!r}, {origin_xy_m[1]!r}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
    )


def save_ros(
    grid: OccupancyGrid,
    path: str | os.PathLike[str],
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> tuple[Path, Path]:
    """Write ``NAME.pgm`` and ``NAME.yaml`` (``path`` may end in .yaml, .yml, .pgm or neither);
    ``occupied_thresh`` / ``free_thresh`` classify the grid's probabilities. Returns the paths
    (yaml, pgm)."""
    stem = Path(path)
    if stem.suffix.lower() in (".yaml", ".yml", ".pgm"):
        stem = stem.with_suffix("")
    yaml_path, pgm_path = stem.with_suffix(".yaml"), stem.with_suffix(".pgm")
    classes = classify(grid, occupied_thresh, free_thresh)
    pixels = np.full(classes.shape, PGM_UNKNOWN, np.uint8)
    pixels[classes == FREE] = PGM_FREE
    pixels[classes == OCCUPIED] = PGM_OCCUPIED
    rows, cols = grid.shape
    header = f"P5\n{cols} {rows}\n255\n".encode("ascii")
    atomic_write_bytes(pgm_path, header + np.flipud(pixels).tobytes())
    text = ros_yaml_text(pgm_path.name, grid.resolution_m, grid.origin_xy_m)
    atomic_write_bytes(yaml_path, text.encode("utf-8"))
    return yaml_path, pgm_path


def load_ros_classes(path: str | os.PathLike[str]) -> tuple[ClassArray, float, tuple[float, float]]:
    """Classes (rows bottom-up), resolution and origin of a map_server YAML + image, by nav2's
    rules: occupancy = 1 - shade (shade when negate), trinary/scale thresholds."""
    meta = read_map_yaml(Path(path))
    shade = read_shade(meta.image, trinary=meta.mode == "trinary")
    occupancy = shade if meta.negate else 1.0 - shade
    classes = np.full(shade.shape, UNKNOWN, np.int8)
    classes[occupancy < meta.free_thresh] = FREE
    classes[occupancy > meta.occupied_thresh] = OCCUPIED
    return np.flipud(classes).copy(), meta.resolution_m, meta.origin_xy_m


def load_ros(path: str | os.PathLike[str]) -> OccupancyGrid:
    """A map_server YAML (+ its image) as a grid; see ``grid_from_classes``."""
    classes, resolution, origin = load_ros_classes(path)
    return grid_from_classes(classes, resolution, origin)


# -- npz ------------------------------------------------------------------------------------------
def save_npz(
    grid: OccupancyGrid, path: str | os.PathLike[str], params: SensorModelParams | None = None
) -> Path:
    """Lossless: the float32 log-odds, resolution, origin and the model parameters."""
    target = Path(path)
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        format=np.array(NPZ_FORMAT),
        log_odds=grid.log_odds,
        resolution_m=np.float64(grid.resolution_m),
        origin_xy_m=np.array(grid.origin_xy_m, np.float64),
        params_json=np.array(json.dumps(params.to_dict() if params else None)),
    )
    atomic_write_bytes(target, buffer.getvalue())
    return target


def _npz_member(archive: zipfile.ZipFile, name: str, path: object) -> NDArray[Any]:
    """One array of an npz, its header checked (dtype, shape, cell limit) before its data is
    read: a small file can declare a huge array."""
    try:
        info = archive.getinfo(f"{name}.npy")
    except KeyError:
        raise MapFileError(f"map {path}: no '{name}' array (not a dani-hil map npz)") from None
    with archive.open(info) as stream:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
        if dtype.hasobject:
            raise MapFileError(f"map {path}: '{name}' holds Python objects, not numbers")
        if name == "log_odds":
            if len(shape) != 2:
                raise MapFileError(f"map {path}: log_odds has shape {shape}, expected 2-D")
            check_cells(shape[0], shape[1], f"map {path}")
        elif math.prod(shape) > 16:
            raise MapFileError(f"map {path}: '{name}' has shape {shape}, expected a scalar")
        count = math.prod(shape)
        data = stream.read(count * dtype.itemsize)
        if len(data) != count * dtype.itemsize:
            raise MapFileError(f"map {path}: '{name}' is truncated")
    array = np.frombuffer(data, dtype)
    return array.reshape(shape[::-1]).T if fortran else array.reshape(shape)


def load_npz(path: str | os.PathLike[str]) -> tuple[OccupancyGrid, SensorModelParams | None]:
    """A map written by ``save_npz``; every field checked (one MapFileError line)."""
    source = Path(path)
    if source.is_dir():
        raise MapFileError(f"map {source} is a directory, not a file")
    try:
        with zipfile.ZipFile(source) as archive:
            fmt = _npz_member(archive, "format", source)
            if fmt.dtype.kind != "U" or str(fmt.reshape(-1)[0]) != NPZ_FORMAT:
                raise MapFileError(f"map {source}: not a {NPZ_FORMAT} file")
            log_odds = _npz_member(archive, "log_odds", source)
            resolution = _npz_member(archive, "resolution_m", source).reshape(-1)
            origin = _npz_member(archive, "origin_xy_m", source).reshape(-1)
            params_text = _npz_member(archive, "params_json", source).reshape(-1)
    except OSError as exc:
        raise MapFileError(f"cannot read map {source}: {exc.strerror or exc}") from None
    except (zipfile.BadZipFile, EOFError, ValueError, zlib.error, NotImplementedError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise MapFileError(f"map {source}: not a readable npz (zip) file ({exc})") from None
    if log_odds.dtype.kind != "f" or not np.all(np.isfinite(log_odds)):
        raise MapFileError(f"map {source}: log_odds must be finite floats")
    if resolution.size != 1 or resolution.dtype.kind not in "fiu":
        raise MapFileError(f"map {source}: resolution_m must be one number")
    res = float(resolution[0])
    if not (math.isfinite(res) and res > 0):
        raise MapFileError(f"map {source}: resolution_m must be > 0, got {res!r}")
    if origin.size != 2 or origin.dtype.kind not in "fiu" or not np.all(np.isfinite(origin)):
        raise MapFileError(
            f"map {source}: origin_xy_m must be two finite numbers, got {origin.tolist()!r}"
        )
    try:
        params_raw = json.loads(str(params_text[0])) if params_text.size == 1 else None
        params = SensorModelParams.from_dict(params_raw) if params_raw else None
    except (ValueError, TypeError, KeyError, ConfigError) as exc:
        raise MapFileError(f"map {source}: bad params_json ({exc})") from None
    grid = OccupancyGrid(log_odds.astype(np.float32), res, (float(origin[0]), float(origin[1])))
    return grid, params


# -- png ------------------------------------------------------------------------------------------
def render_rgb(
    grid: OccupancyGrid,
    scale: int = 1,
    path_xy: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    pose: Sequence[float] | None = None,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
    palette: str = "paper",
    start_xy: Sequence[float] | None = None,
    goal_xy: Sequence[float] | None = None,
) -> NDArray[np.uint8]:
    """The map as an RGB image (row 0 = top), ``scale`` pixels per cell, with the robot's path
    (white polyline; blue on the ROS greys), its start (cyan ring), the goal (magenta cross in
    a ring) and the final pose ``(x, y, yaw)`` (yellow disc with a heading tick)."""
    colours = palette_colours(palette)
    classes = np.flipud(classify(grid, occupied_thresh, free_thresh))
    img = np.zeros((*classes.shape, 3), np.uint8)
    for value, colour in colours.items():
        img[classes == value] = colour
    img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    ox, oy = grid.origin_xy_m
    height = classes.shape[0] * scale

    def to_rc(xy: NDArray[np.float64]) -> NDArray[np.float64]:
        col = (xy[:, 0] - ox) / grid.resolution_m * scale
        row = height - (xy[:, 1] - oy) / grid.resolution_m * scale
        return np.stack([row, col], axis=1) - 0.5

    radius = max(3.0, 1.5 * scale)
    if path_xy is not None and len(path_xy):
        xy = np.asarray(path_xy, np.float64).reshape(-1, 2)
        draw_polyline(img, to_rc(xy), path_colour(palette))
    if start_xy is not None:
        r, c = to_rc(np.array([start_xy[:2]], np.float64))[0]
        draw_ring(img, r, c, radius + 1, picture.START_COLOUR)
    if goal_xy is not None:
        r, c = to_rc(np.array([goal_xy[:2]], np.float64))[0]
        draw_ring(img, r, c, radius + 1, picture.GOAL_COLOUR)
        draw_cross(img, r, c, radius * 0.7, picture.GOAL_COLOUR)
    if pose is not None:
        x, y, yaw = (float(v) for v in pose)
        centre = to_rc(np.array([[x, y]]))[0]
        draw_disc(img, centre[0], centre[1], radius, picture.POSE_COLOUR)
        reach = 3 * radius / scale * grid.resolution_m
        tip = to_rc(np.array([[x + reach * math.cos(yaw), y + reach * math.sin(yaw)]]))[0]
        draw_polyline(img, np.vstack([centre, tip]), picture.POSE_COLOUR)
    return img


def default_png_scale(grid: OccupancyGrid) -> int:
    """Pixels per cell: the long side at least ~400 px, at most 8 per cell."""
    return int(max(1, min(8, math.ceil(400 / max(grid.shape)))))


def save_png(
    grid: OccupancyGrid,
    path: str | os.PathLike[str],
    path_xy: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    pose: Sequence[float] | None = None,
    scale: int | None = None,
    *,
    palette: str = "paper",
    start_xy: Sequence[float] | None = None,
    goal_xy: Sequence[float] | None = None,
    legend: bool = True,
) -> Path:
    """The picture (the paper's colours, or ``palette="ros"``'s greys), a legend and scale bar
    below it; the metadata (a tEXt chunk) holds the resolution, origin, pixels per cell, the
    palette and the map's size in cells, so ``load_png`` reads the classes back (exactly, where
    nothing is drawn over them)."""
    target = Path(path)
    k = default_png_scale(grid) if scale is None else int(scale)
    if k < 1:
        raise ConfigError(f"png scale must be >= 1, got {k}")
    colours = palette_colours(palette)
    rows, cols = grid.shape
    meta = {
        "resolution_m": grid.resolution_m,
        "origin_xy_m": list(grid.origin_xy_m),
        "scale": k,
        "cells": [cols, rows],
        "palette": palette,
        "occupied_thresh": OCCUPIED_THRESH,
        "free_thresh": FREE_THRESH,
    }
    img = render_rgb(grid, k, path_xy, pose, palette=palette, start_xy=start_xy, goal_xy=goal_xy)
    if legend:
        entries = [("free", colours[FREE]), ("occupied", colours[OCCUPIED])]
        entries.append(("unknown", colours[UNKNOWN]))
        if start_xy is not None:
            entries.append(("start", picture.START_COLOUR))
        if goal_xy is not None:
            entries.append(("goal", picture.GOAL_COLOUR))
        if path_xy is not None and len(path_xy):
            entries.append(("path", path_colour(palette)))
        if pose is not None:
            entries.append(("robot", picture.POSE_COLOUR))
        img = picture.add_strip(img, entries, grid.resolution_m / k)
    atomic_write_bytes(target, png_bytes(img, {PNG_TEXT_KEY: json.dumps(meta)}))
    return target


def _png_meta(text: dict[str, str], source: Path) -> tuple[int, float, tuple[float, float]]:
    """Scale, resolution and origin from a map PNG's dani-hil metadata, each one checked
    (``_png_layout`` reads the rest)."""
    if PNG_TEXT_KEY not in text:
        raise _NoPngMeta(
            f"{source}: no dani-hil metadata (resolution, origin) in this PNG and no "
            f"{source.stem}.yaml beside it"
        )
    try:
        meta = json.loads(text[PNG_TEXT_KEY])
    except ValueError as exc:
        raise MapFileError(f"{source}: dani-hil metadata is not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise MapFileError(f"{source}: dani-hil metadata must be a JSON object")
    for key in ("scale", "resolution_m", "origin_xy_m"):
        if key not in meta:
            raise MapFileError(f"{source}: dani-hil metadata has no '{key}'")
    scale, res, origin = meta["scale"], meta["resolution_m"], meta["origin_xy_m"]
    if isinstance(scale, bool) or not isinstance(scale, int) or not 1 <= scale <= 1024:
        raise MapFileError(f"{source}: metadata scale must be an integer 1..1024, got {scale!r}")
    if not _finite_number(res) or not res > 0:
        raise MapFileError(f"{source}: metadata resolution_m must be > 0, got {res!r}")
    if not (isinstance(origin, list) and len(origin) == 2 and all(map(_finite_number, origin))):
        raise MapFileError(f"{source}: metadata origin_xy_m must be [x, y], got {origin!r}")
    return scale, float(res), (float(origin[0]), float(origin[1]))


def _png_layout(text: dict[str, str], source: Path) -> tuple[str, tuple[int, int] | None]:
    """The palette and the map's size in cells (None: the whole image, as older files)."""
    meta = json.loads(text[PNG_TEXT_KEY])
    palette = meta.get("palette", "paper")
    if palette not in PALETTES:
        raise MapFileError(
            f"{source}: metadata palette {palette!r} is not one of {', '.join(PALETTES)}"
        )
    cells = meta.get("cells")
    if cells is None:
        return palette, None
    ok = isinstance(cells, list) and len(cells) == 2
    if not ok or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in cells):
        raise MapFileError(f"{source}: metadata cells must be [columns, rows], got {cells!r}")
    return palette, (cells[0], cells[1])


class _NoPngMeta(MapFileError):
    """A PNG without dani-hil metadata: a nav2 image, read through its YAML when one is beside
    it."""


def _finite_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def load_png(path: str | os.PathLike[str]) -> OccupancyGrid:
    """Classes back from a PNG written by ``save_png`` (the centre pixel of each cell's block;
    path/pose pixels and other colours read as unknown)."""
    source = Path(path)
    img, text = read_png(source)
    k, resolution, origin = _png_meta(text, source)
    palette, cells = _png_layout(text, source)
    if cells is not None:
        cols, rows = cells
        if cols * k > img.shape[1] or rows * k > img.shape[0]:
            raise MapFileError(
                f"{source}: metadata says {cols} x {rows} cells of {k} px, the image is "
                f"{img.shape[1]} x {img.shape[0]} px"
            )
        img = img[: rows * k, : cols * k]
    centre = img[k // 2 :: k, k // 2 :: k]
    if centre.shape[0] == 0 or centre.shape[1] == 0:
        raise MapFileError(f"{source}: metadata scale {k} is larger than the image")
    classes = np.full(centre.shape[:2], UNKNOWN, np.int8)
    for value, colour in palette_colours(palette).items():
        classes[np.all(centre == np.array(colour, np.uint8), axis=2)] = value
    return grid_from_classes(np.flipud(classes).copy(), resolution, origin)


# -- by suffix ------------------------------------------------------------------------------------
MAP_SUFFIXES = (".yaml", ".yml", ".pgm", ".npz", ".png")


def load_map(path: str | os.PathLike[str]) -> OccupancyGrid:
    """Any map file by suffix (.yaml/.yml/.pgm = ROS pair, .npz, .png)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if not p.exists():
        raise ConfigError(f"no such map file: {p}")
    if suffix in (".yaml", ".yml"):
        return load_ros(p)
    side = next((s for s in (p.with_suffix(".yaml"), p.with_suffix(".yml")) if s.is_file()), None)
    if suffix == ".pgm":
        if side is not None:
            return load_ros(side)
        raise ConfigError(f"{p}: no {p.stem}.yaml next to it (resolution and origin)")
    if suffix == ".npz":
        return load_npz(p)[0]
    if suffix == ".png":
        try:
            return load_png(p)
        except _NoPngMeta:
            if side is None:
                raise
        return load_ros(side)
    raise ConfigError(f"{p}: unknown map format {suffix!r} (use {', '.join(MAP_SUFFIXES)})")


def save_map(
    grid: OccupancyGrid,
    path: str | os.PathLike[str],
    params: SensorModelParams | None = None,
    path_xy: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    pose: Sequence[float] | None = None,
    palette: str = "paper",
) -> list[Path]:
    """Save by suffix; returns the files written (``palette``: the PNG's colours)."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml", ".pgm"):
        return list(save_ros(grid, p))
    if suffix == ".npz":
        return [save_npz(grid, p, params)]
    if suffix == ".png":
        return [save_png(grid, p, path_xy, pose, palette=palette)]
    raise ConfigError(f"{p}: unknown map format {suffix!r} (use {', '.join(MAP_SUFFIXES)})")
