"""The fleet merge from recordings: each robot's last recorded map, merged as live.

A run records its log-odds grid on ``/map`` every 2 s of device time and, last, the map it
reports (rebuilt, ``Mission._reported_grid``); that is the map its host put on the fleet last
(``FleetPublisher.finish``), so merging the recordings gives the live merge's map exactly. A
robot is named by its recording's folder for ``DIR/<robot>/session.mcap`` (what ``fleet up
--out`` writes), by the file's stem otherwise.
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from dani_hil.errors import ConfigError
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.recording import channels as ch
from dani_hil.recording.reader import read_recording


def robot_name(path: Path) -> str:
    return path.parent.name if path.name == "session.mcap" and path.parent.name else path.stem


def last_map(path: Path) -> OccupancyGrid:
    """The last ``/map`` grid of a recording (ConfigError when it has none)."""
    recording = read_recording(path, topics={ch.MAP})
    maps = recording.topic(ch.MAP)
    if not maps:
        raise ConfigError(f"{path}: no /map message (not a mission recording?)")
    data = maps[-1].json()
    try:
        raw = base64.b64decode(data["log_odds"])
        log_odds = np.frombuffer(raw, "<f4").reshape(int(data["rows"]), int(data["cols"]))
        ox, oy = (float(v) for v in data["origin_xy_m"])
        return OccupancyGrid(log_odds.astype(np.float32), float(data["resolution_m"]), (ox, oy))
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{path}: bad /map message: {exc}") from None


def recorded_grids(paths: Sequence[Path]) -> dict[str, OccupancyGrid]:
    grids: dict[str, OccupancyGrid] = {}
    for path in paths:
        name = robot_name(path)
        if name in grids:
            raise ConfigError(f"{path}: robot {name!r} given twice")
        grids[name] = last_map(path)
    return grids
