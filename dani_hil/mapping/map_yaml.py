"""The map_server / nav2 map YAML: read with a real YAML parser (block or flow lists, quoting,
comments, anchors) and checked field by field, each bad field one line naming it and its value.

Fields as nav2's ``map_io`` reads them: ``image`` (relative to the YAML's folder), ``resolution``
(m per cell), ``origin`` ``[x, y, yaw]`` (yaw must be 0 here), ``negate`` (0/1), ``mode``
(``trinary`` or ``scale``), ``occupied_thresh`` and ``free_thresh`` (0..1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dani_hil.errors import MapFileError

#: A map YAML is a few lines; anything larger is not one (and is not parsed).
MAX_YAML_BYTES = 1 << 20
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196
MODES = ("trinary", "scale")


@dataclass(frozen=True)
class MapYaml:
    image: Path  # resolved against the YAML's folder
    resolution_m: float
    origin_xy_m: tuple[float, float]
    negate: bool
    mode: str
    occupied_thresh: float
    free_thresh: float


def read_text_file(path: Path, what: str, max_bytes: int) -> str:
    """A small UTF-8 text file, or one MapFileError line (missing, a folder, too big, not
    UTF-8)."""
    if path.is_dir():
        raise MapFileError(f"{what} {path} is a directory, not a file")
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise MapFileError(f"{what} {path} is {size} bytes: over the {max_bytes} bytes limit")
        data = path.read_bytes()
    except OSError as exc:
        raise MapFileError(f"cannot read {what} {path}: {exc.strerror}") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise MapFileError(
            f"{what} {path} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})"
        ) from None


def _number(meta: dict[str, Any], key: str, source: Path, default: float | None = None) -> float:
    if key not in meta:
        if default is None:
            raise MapFileError(f"{source}: missing '{key}'")
        return default
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise MapFileError(f"{source}: {key} must be a finite number, got {value!r}")
    return float(value)


def parse_map_yaml(text: str, source: Path) -> MapYaml:
    """Check every field of a map YAML's text; ``source`` names the file in the messages."""
    import yaml  # only when a map YAML is read: quick CLI start-up

    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MapFileError(f"{source}: not valid YAML ({where}{problem})") from None
    if not isinstance(meta, dict):
        raise MapFileError(f"{source}: expected 'key: value' lines, got {type(meta).__name__}")
    image = meta.get("image")
    if not isinstance(image, str) or not image.strip():
        raise MapFileError(f"{source}: image must name the map's image file, got {image!r}")
    resolution = _number(meta, "resolution", source)
    if not resolution > 0:
        raise MapFileError(f"{source}: resolution must be > 0, got {meta['resolution']!r}")
    origin = meta.get("origin")
    if "origin" not in meta:
        raise MapFileError(f"{source}: missing 'origin'")
    if not (isinstance(origin, list) and len(origin) in (2, 3)):
        raise MapFileError(f"{source}: origin must be [x, y, yaw], got {origin!r}")
    coords = [_number({"origin": v}, "origin", source) for v in origin]
    if len(coords) == 3 and abs(coords[2]) > 1e-9:
        raise MapFileError(f"{source}: rotated map origins (yaw != 0) are not supported")
    negate = meta.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):  # True/False are 1/0
        raise MapFileError(f"{source}: negate must be 0 or 1, got {negate!r}")
    mode = meta.get("mode", "trinary")
    if mode not in MODES:
        raise MapFileError(f"{source}: mode {mode!r} is not supported (trinary or scale)")
    occupied = _number(meta, "occupied_thresh", source, OCCUPIED_THRESH)
    free = _number(meta, "free_thresh", source, FREE_THRESH)
    if not 0.0 <= free <= occupied <= 1.0:
        raise MapFileError(
            f"{source}: need 0 <= free_thresh <= occupied_thresh <= 1, "
            f"got free_thresh {free!r}, occupied_thresh {occupied!r}"
        )
    return MapYaml(
        image=source.parent / image,
        resolution_m=resolution,
        origin_xy_m=(coords[0], coords[1]),
        negate=bool(negate),
        mode=str(mode),
        occupied_thresh=occupied,
        free_thresh=free,
    )


def read_map_yaml(path: Path) -> MapYaml:
    return parse_map_yaml(read_text_file(path, "map YAML", MAX_YAML_BYTES), path)
