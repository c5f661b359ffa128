"""Map files: ROS map_server / nav2 ``NAME.pgm`` + ``NAME.yaml``, lossless ``NAME.npz``, and a
``NAME.png`` picture in the paper's colours. Every write is atomic (temp file + ``os.replace``).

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
import struct
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dani_hil.atomic_file import atomic_write_bytes as atomic_write_bytes  # re-exported
from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.sensor_model import SensorModelParams

OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
#: ROS class values (nav_msgs/OccupancyGrid): -1 unknown, 0 free, 100 occupied.
UNKNOWN, FREE, OCCUPIED = -1, 0, 100
PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN = 254, 0, 205
#: The paper's colours (Fig. 10-12): blue free, red occupied, green unknown.
PNG_COLOURS = {FREE: (40, 90, 230), OCCUPIED: (220, 30, 30), UNKNOWN: (60, 170, 70)}
PNG_PATH_COLOUR = (255, 255, 255)
PNG_POSE_COLOUR = (255, 220, 0)
NPZ_FORMAT = "dani-hil-map/1"
PNG_TEXT_KEY = b"dani-hil"

ClassArray = NDArray[np.int8]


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


def parse_simple_yaml(text: str, source: str = "yaml") -> dict[str, Any]:
    """The flat ``key: value`` YAML of map files (numbers, strings, ``[a, b, c]`` lists)."""
    out: dict[str, Any] = {}
    for number, raw in enumerate(text.splitlines(), 1):
        line = raw.split(" #")[0].strip() if not raw.lstrip().startswith("#") else ""
        if not line or line == "---":
            continue
        key, sep, value = line.partition(":")
        if not sep or not key.strip():
            raise ConfigError(f"{source}:{number}: expected 'key: value', got {raw!r}")
        out[key.strip().strip("'\"")] = _yaml_scalar(value.strip(), source, number)
    return out


def _yaml_scalar(value: str, source: str, number: int) -> Any:
    if value.startswith("[") and value.endswith("]"):
        inner = value[1:-1].strip()
        return [_yaml_scalar(v.strip(), source, number) for v in inner.split(",")] if inner else []
    if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
        return value[1:-1]
    for cast in (int, float):
        try:
            return cast(value)
        except ValueError:
            pass
    if value.lower() in ("true", "false"):
        return value.lower() == "true"
    return value


def read_pgm(path: Path) -> NDArray[np.uint8]:
    """8-bit binary (P5) or ASCII (P2) PGM, rows as stored (row 0 = top)."""
    data = Path(path).read_bytes()
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            while pos < len(data) and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise ConfigError(f"{path}: truncated PGM header")
        tokens.append(data[start:pos])
    magic = tokens[0]
    try:
        cols, rows, maxval = (int(t) for t in tokens[1:4])
    except ValueError:
        raise ConfigError(f"{path}: bad PGM header") from None
    if magic not in (b"P5", b"P2") or maxval != 255:
        raise ConfigError(f"{path}: only 8-bit PGM (P5/P2, maxval 255) is supported")
    if magic == b"P5":
        body = data[pos + 1 : pos + 1 + rows * cols]
        if len(body) != rows * cols:
            raise ConfigError(f"{path}: PGM has {len(body)} pixels, header says {rows * cols}")
        return np.frombuffer(body, np.uint8).reshape(rows, cols).copy()
    values = np.array(data[pos:].split(), dtype=np.int64)
    if values.size != rows * cols:
        raise ConfigError(f"{path}: PGM has {values.size} pixels, header says {rows * cols}")
    return values.reshape(rows, cols).astype(np.uint8)


def load_ros_classes(path: str | os.PathLike[str]) -> tuple[ClassArray, float, tuple[float, float]]:
    """Classes (rows bottom-up), resolution and origin of a map_server YAML + image, by nav2's
    rules: occupancy = (255 - v)/255 (v/255 when negate), trinary/scale thresholds."""
    yaml_path = Path(path)
    try:
        meta = parse_simple_yaml(yaml_path.read_text(), str(yaml_path))
    except OSError as exc:
        raise ConfigError(f"cannot read {yaml_path}: {exc.strerror}") from None
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise ConfigError(f"{yaml_path}: missing '{key}'")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) in (2, 3)):
        raise ConfigError(f"{yaml_path}: origin must be [x, y, yaw]")
    if len(origin) == 3 and abs(float(origin[2])) > 1e-9:
        raise ConfigError(f"{yaml_path}: rotated map origins (yaw != 0) are not supported")
    mode = str(meta.get("mode", "trinary"))
    if mode not in ("trinary", "scale"):
        raise ConfigError(f"{yaml_path}: mode {mode!r} is not supported (trinary or scale)")
    image = yaml_path.parent / str(meta["image"])
    if image.suffix.lower() != ".pgm":
        raise ConfigError(f"{yaml_path}: only PGM images are supported, got {image.name}")
    try:
        pixels = read_pgm(image)
    except OSError as exc:
        raise ConfigError(f"cannot read {image}: {exc.strerror}") from None
    negate = int(meta.get("negate", 0))
    occ_t = float(meta.get("occupied_thresh", OCCUPIED_THRESH))
    free_t = float(meta.get("free_thresh", FREE_THRESH))
    shade = pixels.astype(np.float64) / 255.0
    occupancy = shade if negate else 1.0 - shade
    classes = np.full(pixels.shape, UNKNOWN, np.int8)
    classes[occupancy < free_t] = FREE
    classes[occupancy > occ_t] = OCCUPIED
    resolution = float(meta["resolution"])
    if not resolution > 0:
        raise ConfigError(f"{yaml_path}: resolution must be > 0")
    return np.flipud(classes).copy(), resolution, (float(origin[0]), float(origin[1]))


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


def load_npz(path: str | os.PathLike[str]) -> tuple[OccupancyGrid, SensorModelParams | None]:
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            if str(data["format"]) != NPZ_FORMAT:
                raise ConfigError(f"{path}: not a {NPZ_FORMAT} file")
            grid = OccupancyGrid(
                data["log_odds"].astype(np.float32),
                float(data["resolution_m"]),
                (float(data["origin_xy_m"][0]), float(data["origin_xy_m"][1])),
            )
            params_raw = json.loads(str(data["params_json"]))
    except (OSError, KeyError, ValueError, zlib.error) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"cannot read map {path}: {exc}") from None
    params = SensorModelParams.from_dict(params_raw) if params_raw else None
    return grid, params


# -- png ------------------------------------------------------------------------------------------
def _png_chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def encode_png(rgb: NDArray[np.uint8], text: dict[bytes, bytes] | None = None) -> bytes:
    """An 8-bit RGB PNG (filter 0 on every row), written with zlib + struct only."""
    rows, cols, _ = rgb.shape
    raw = np.zeros((rows, cols * 3 + 1), np.uint8)
    raw[:, 1:] = rgb.reshape(rows, cols * 3)
    chunks = [_png_chunk(b"IHDR", struct.pack(">IIBBBBB", cols, rows, 8, 2, 0, 0, 0))]
    for key, value in (text or {}).items():
        chunks.append(_png_chunk(b"tEXt", key + b"\0" + value))
    chunks.append(_png_chunk(b"IDAT", zlib.compress(raw.tobytes(), 6)))
    chunks.append(_png_chunk(b"IEND", b""))
    return b"\x89PNG\r\n\x1a\n" + b"".join(chunks)


def decode_png(data: bytes) -> tuple[NDArray[np.uint8], dict[bytes, bytes]]:
    """Decode an 8-bit RGB, non-interlaced PNG whose rows use filter 0 (what ``encode_png``
    writes); returns the pixels and the tEXt entries."""
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        raise ConfigError("not a PNG file")
    pos, idat, text = 8, b"", {}
    header = None
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind, body = data[pos + 4 : pos + 8], data[pos + 8 : pos + 8 + length]
        if (
            zlib.crc32(kind + body)
            != struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])[0]
        ):
            raise ConfigError(f"PNG chunk {kind!r} has a bad CRC")
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        elif kind == b"tEXt":
            key, _, value = body.partition(b"\0")
            text[key] = value
        elif kind == b"IEND":
            break
        pos += 12 + length
    if header is None or header[2:] != (8, 2, 0, 0, 0):
        raise ConfigError("only 8-bit RGB non-interlaced PNG files are supported")
    cols, rows = header[0], header[1]
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(rows, cols * 3 + 1)
    if np.any(raw[:, 0] != 0):
        raise ConfigError("PNG rows use filters other than 0 (not written by dani-hil)")
    return raw[:, 1:].reshape(rows, cols, 3).copy(), text


def _draw_disc(img: NDArray[np.uint8], r: float, c: float, radius: float, colour: Any) -> None:
    rows, cols, _ = img.shape
    rr, cc = np.ogrid[:rows, :cols]
    img[(rr - r) ** 2 + (cc - c) ** 2 <= radius * radius] = colour


def _draw_polyline(img: NDArray[np.uint8], pts_rc: NDArray[np.float64], colour: Any) -> None:
    if pts_rc.shape[0] == 0:
        return
    if pts_rc.shape[0] == 1:
        pts_rc = np.vstack([pts_rc, pts_rc])
    seg = np.diff(pts_rc, axis=0)
    steps = np.maximum(np.ceil(np.abs(seg).max(axis=1) * 2), 1).astype(np.int64)
    idx = np.repeat(np.arange(seg.shape[0]), steps)
    frac = (np.arange(int(steps.sum())) - np.repeat(np.cumsum(steps) - steps, steps)) / steps[idx]
    pts = np.vstack([pts_rc[idx] + seg[idx] * frac[:, None], pts_rc[-1:]])
    r = np.rint(pts[:, 0]).astype(np.int64)
    c = np.rint(pts[:, 1]).astype(np.int64)
    ok = (r >= 0) & (r < img.shape[0]) & (c >= 0) & (c < img.shape[1])
    img[r[ok], c[ok]] = colour


def render_rgb(
    grid: OccupancyGrid,
    scale: int = 1,
    path_xy: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    pose: Sequence[float] | None = None,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
) -> NDArray[np.uint8]:
    """The map as an RGB image (row 0 = top), ``scale`` pixels per cell, with the robot's path
    (white polyline) and final pose ``(x, y, yaw)`` (yellow disc with a heading tick)."""
    classes = np.flipud(classify(grid, occupied_thresh, free_thresh))
    img = np.zeros((*classes.shape, 3), np.uint8)
    for value, colour in PNG_COLOURS.items():
        img[classes == value] = colour
    img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    ox, oy = grid.origin_xy_m
    height = classes.shape[0] * scale

    def to_rc(xy: NDArray[np.float64]) -> NDArray[np.float64]:
        col = (xy[:, 0] - ox) / grid.resolution_m * scale
        row = height - (xy[:, 1] - oy) / grid.resolution_m * scale
        return np.stack([row, col], axis=1) - 0.5

    if path_xy is not None and len(path_xy):
        _draw_polyline(img, to_rc(np.asarray(path_xy, np.float64).reshape(-1, 2)), PNG_PATH_COLOUR)
    if pose is not None:
        x, y, yaw = (float(v) for v in pose)
        centre = to_rc(np.array([[x, y]]))[0]
        radius = max(2.0, 1.5 * scale)
        _draw_disc(img, centre[0], centre[1], radius, PNG_POSE_COLOUR)
        tip = to_rc(
            np.array(
                [
                    [
                        x + 3 * radius / scale * grid.resolution_m * math.cos(yaw),
                        y + 3 * radius / scale * grid.resolution_m * math.sin(yaw),
                    ]
                ]
            )
        )[0]
        _draw_polyline(img, np.vstack([centre, tip]), PNG_POSE_COLOUR)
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
) -> Path:
    """The picture (paper colours), with resolution/origin/scale in a tEXt chunk so that
    ``load_png`` can read the classes back (exactly, when no path or pose is drawn)."""
    target = Path(path)
    k = default_png_scale(grid) if scale is None else int(scale)
    if k < 1:
        raise ConfigError(f"png scale must be >= 1, got {k}")
    meta = {
        "resolution_m": grid.resolution_m,
        "origin_xy_m": list(grid.origin_xy_m),
        "scale": k,
        "occupied_thresh": OCCUPIED_THRESH,
        "free_thresh": FREE_THRESH,
    }
    img = render_rgb(grid, k, path_xy, pose)
    atomic_write_bytes(target, encode_png(img, {PNG_TEXT_KEY: json.dumps(meta).encode()}))
    return target


def load_png(path: str | os.PathLike[str]) -> OccupancyGrid:
    """Classes back from a PNG written by ``save_png`` (the centre pixel of each cell's block;
    path/pose pixels and other colours read as unknown)."""
    try:
        img, text = decode_png(Path(path).read_bytes())
    except OSError as exc:
        raise ConfigError(f"cannot read {path}: {exc.strerror}") from None
    except (zlib.error, ValueError, struct.error) as exc:
        raise ConfigError(f"{path}: broken PNG ({exc})") from None
    if PNG_TEXT_KEY not in text:
        raise ConfigError(f"{path}: no dani-hil metadata (resolution, origin) in this PNG")
    meta = json.loads(text[PNG_TEXT_KEY])
    k = int(meta["scale"])
    centre = img[k // 2 :: k, k // 2 :: k]
    classes = np.full(centre.shape[:2], UNKNOWN, np.int8)
    for value, colour in PNG_COLOURS.items():
        classes[np.all(centre == np.array(colour, np.uint8), axis=2)] = value
    origin = (float(meta["origin_xy_m"][0]), float(meta["origin_xy_m"][1]))
    return grid_from_classes(np.flipud(classes).copy(), float(meta["resolution_m"]), origin)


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
    if suffix == ".pgm":
        for side in (p.with_suffix(".yaml"), p.with_suffix(".yml")):
            if side.exists():
                return load_ros(side)
        raise ConfigError(f"{p}: no {p.stem}.yaml next to it (resolution and origin)")
    if suffix == ".npz":
        return load_npz(p)[0]
    if suffix == ".png":
        return load_png(p)
    raise ConfigError(f"{p}: unknown map format {suffix!r} (use {', '.join(MAP_SUFFIXES)})")


def save_map(
    grid: OccupancyGrid,
    path: str | os.PathLike[str],
    params: SensorModelParams | None = None,
    path_xy: Sequence[Sequence[float]] | NDArray[np.float64] | None = None,
    pose: Sequence[float] | None = None,
) -> list[Path]:
    """Save by suffix; returns the files written."""
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".yaml", ".yml", ".pgm"):
        return list(save_ros(grid, p))
    if suffix == ".npz":
        return [save_npz(grid, p, params)]
    if suffix == ".png":
        return [save_png(grid, p, path_xy, pose)]
    raise ConfigError(f"{p}: unknown map format {suffix!r} (use {', '.join(MAP_SUFFIXES)})")
