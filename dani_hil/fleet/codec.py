"""Payloads of the fleet's keys: JSON for small things, a JSON header line + raw arrays for maps.

A map payload is ``<JSON header>\\n<body>``. A snapshot's body is the float32 little-endian
log-odds, row 0 at the bottom (``OccupancyGrid``'s layout); a delta's body is the changed
cells' flat indices (uint32 LE) then their new log-odds (float32 LE). Every map payload
carries ``seq`` (one more per map put) and a delta its ``base_seq``: a receiver applies a delta
only onto the map of seq ``base_seq`` with the same lattice, otherwise it asks for a snapshot.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from dani_hil.mapping.grid import OccupancyGrid

F32 = np.dtype("<f4")
U32 = np.dtype("<u4")


@dataclass(frozen=True)
class MapSnapshot:
    seq: int
    t_s: float  # device seconds since the mission began
    grid: OccupancyGrid
    changed_wall_s: float = 0.0  # Unix time of the oldest change in it not put before


@dataclass(frozen=True)
class MapDelta:
    seq: int
    base_seq: int
    t_s: float
    resolution_m: float
    origin_xy_m: tuple[float, float]
    shape: tuple[int, int]
    index: npt.NDArray[np.uint32]
    log_odds: npt.NDArray[np.float32]
    changed_wall_s: float = 0.0


def encode_json(value: dict[str, Any]) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode()


def decode_json(data: bytes) -> dict[str, Any]:
    """A JSON object; ValueError for anything else."""
    value = json.loads(data)
    if not isinstance(value, dict):
        raise ValueError("expected a JSON object")
    return value


def _header(
    grid_resolution: float, origin: tuple[float, float], shape: tuple[int, int]
) -> dict[str, Any]:
    return {
        "resolution_m": grid_resolution,
        "origin_xy_m": list(origin),
        "rows": shape[0],
        "cols": shape[1],
    }


def encode_snapshot(snapshot: MapSnapshot) -> bytes:
    g = snapshot.grid
    head = {"kind": "snapshot", "seq": snapshot.seq, "t_s": snapshot.t_s,
            "changed_wall_s": snapshot.changed_wall_s,
            **_header(g.resolution_m, g.origin_xy_m, g.shape)}  # fmt: skip
    return encode_json(head) + b"\n" + np.ascontiguousarray(g.log_odds, F32).tobytes()


def encode_delta(delta: MapDelta) -> bytes:
    head = {"kind": "delta", "seq": delta.seq, "base_seq": delta.base_seq, "t_s": delta.t_s,
            "cells": int(delta.index.size), "changed_wall_s": delta.changed_wall_s,
            **_header(delta.resolution_m, delta.origin_xy_m, delta.shape)}  # fmt: skip
    body = delta.index.astype(U32).tobytes() + delta.log_odds.astype(F32).tobytes()
    return encode_json(head) + b"\n" + body


def decode_map(data: bytes) -> MapSnapshot | MapDelta:
    """A snapshot or a delta; ValueError when the payload is not one."""
    head_bytes, sep, body = data.partition(b"\n")
    if not sep:
        raise ValueError("map payload without a header line")
    head = decode_json(head_bytes)
    try:
        rows, cols = int(head["rows"]), int(head["cols"])
        resolution = float(head["resolution_m"])
        ox, oy = (float(v) for v in head["origin_xy_m"])
        seq, t_s = int(head["seq"]), float(head["t_s"])
        changed = float(head.get("changed_wall_s", 0.0))
        kind = head["kind"]
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"bad map header: {exc}") from None
    if rows <= 0 or cols <= 0:
        raise ValueError("bad map shape")
    if kind == "snapshot":
        if len(body) != rows * cols * F32.itemsize:
            raise ValueError("snapshot body does not match its shape")
        log_odds = np.frombuffer(body, F32).reshape(rows, cols).astype(np.float32)
        return MapSnapshot(seq, t_s, OccupancyGrid(log_odds, resolution, (ox, oy)), changed)
    if kind == "delta":
        cells = int(head.get("cells", -1))
        if cells < 0 or len(body) != cells * (U32.itemsize + F32.itemsize):
            raise ValueError("delta body does not match its cell count")
        index = np.frombuffer(body[: cells * 4], U32).copy()
        values = np.frombuffer(body[cells * 4 :], F32).copy()
        if cells and int(index.max()) >= rows * cols:
            raise ValueError("delta cell index outside its map")
        return MapDelta(seq, int(head["base_seq"]), t_s, resolution, (ox, oy), (rows, cols),
                        index, values, changed)  # fmt: skip
    raise ValueError(f"unknown map payload kind {kind!r}")


def changed_cells(
    before: npt.NDArray[np.float32], after: npt.NDArray[np.float32]
) -> tuple[npt.NDArray[np.uint32], npt.NDArray[np.float32]]:
    """Flat indices and new values of the cells that differ (same shape)."""
    flat_after = after.ravel()
    index = np.flatnonzero(before.ravel() != flat_after).astype(np.uint32)
    return index, flat_after[index]


def apply_delta(grid: OccupancyGrid, delta: MapDelta) -> OccupancyGrid:
    """A new grid: ``grid`` with the delta's cells set (the caller checked the lattice)."""
    log_odds = grid.log_odds.copy()
    log_odds.ravel()[delta.index] = delta.log_odds
    return OccupancyGrid(log_odds, grid.resolution_m, grid.origin_xy_m)


def fits(grid: OccupancyGrid, delta: MapDelta) -> bool:
    """The delta was taken on this grid's lattice."""
    return (
        grid.shape == delta.shape
        and grid.origin_xy_m == delta.origin_xy_m
        and grid.resolution_m == delta.resolution_m
    )
