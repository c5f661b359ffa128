"""Which sonar readings claim free space through a wall that a map knows.

A reading's free cone says "nothing here up to the echo". When a map (built from the whole run)
holds a confident wall inside that cone, well before the cone's free part ends, the reading
cannot have been a direct echo along the whole cone: a mirror bounce that came back longer than
the wall (paper Fig. 3a), a convex corner further on that echoed while the face in front met
the beam at a specular angle, or a cone whose edge grazed a wall that never echoes. Such a
reading is what erases walls and leaves free cells behind them, so the mission's reported map is
rebuilt without it (``dani_hil.mapping.reported.ReportedMap``).

The test is geometric: rays at a few bearings across the beam, sampled every quarter cell, each
looked up in the reference grid.

A wall is often seen head-on along part of its length only; further along, the robot meets it
at a shallow incidence, where a smooth face never echoes, and the beams that cross it there
clear it (and the space behind it) although it is there. ``wall_extensions`` continues every
straight piece of known wall along its own line, and ``grazes_extensions`` picks the readings
with a ray (the axis, or an edge of the beam) that crosses such a continuation at an incidence
too shallow to have echoed from it: their free cone is no evidence that the wall ends. A reading
that crosses the continuation head-on would have echoed from a wall there, so it stays (that is
how a wall's real end is mapped). A continuation ends where the robot drove (no wall stands
there), and may reach on to a wall across its line: beside a concave corner the near wall is
often never echoed for metres while the cones that sweep it echo from the corner's far wall.
``wall_end_caps`` adds, at each end of a straight piece, a line across it on the side the robot
did not see: a box's side face, which turns away from the sensor at the box's corner.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage

from dani_hil.mapping.grid import OccupancyGrid

BoolArray = NDArray[np.bool_]
FloatArray = NDArray[np.float64]


def first_wall_m(
    reference: OccupancyGrid,
    x_m: ArrayLike,
    y_m: ArrayLike,
    yaw_rad: ArrayLike,
    max_range_m: float,
    min_log_odds: float,
) -> FloatArray:
    """Per ray from ``(x, y)`` along ``yaw``: the distance to the first cell of ``reference``
    with log-odds >= ``min_log_odds``, sampled every quarter cell up to ``max_range_m`` (inf
    when there is none). Cells outside the reference are unknown; the sensor's own half cell is
    not looked at (a robot beside a wall stands in its bump)."""
    x = np.asarray(x_m, np.float64).reshape(-1)
    out = np.full(x.shape, np.inf)
    steps, rows, cols, inside = _ray_cells(reference, x, y_m, yaw_rad, max_range_m)
    if steps.size == 0 or x.size == 0:
        return out
    wall = np.zeros(inside.shape, np.bool_)
    wall[inside] = reference.log_odds[rows[inside], cols[inside]] >= min_log_odds
    hit = wall.any(axis=1)
    out[hit] = steps[np.argmax(wall[hit], axis=1)]
    return out


def _ray_cells(
    reference: OccupancyGrid, x_m: ArrayLike, y_m: ArrayLike, yaw_rad: ArrayLike, max_range_m: float
) -> tuple[FloatArray, NDArray[np.int64], NDArray[np.int64], BoolArray]:
    """The cells of rays from ``(x, y)`` along ``yaw`` sampled every quarter cell from half a
    cell out to ``max_range_m``: ``(steps, rows, cols, inside)``, the last three (rays, steps)."""
    x = np.asarray(x_m, np.float64).reshape(-1)
    y = np.asarray(y_m, np.float64).reshape(-1)
    yaw = np.broadcast_to(np.asarray(yaw_rad, np.float64), x.shape)
    res = reference.resolution_m
    steps = np.arange(0.5 * res, max_range_m, 0.25 * res)
    px = x[:, None] + steps[None, :] * np.cos(yaw)[:, None]
    py = y[:, None] + steps[None, :] * np.sin(yaw)[:, None]
    rows, cols = reference.world_to_grid(px, py)
    return steps, rows, cols, reference.contains(rows, cols)


def looks_through_walls(
    reference: OccupancyGrid,
    x_m: ArrayLike,
    y_m: ArrayLike,
    yaw_rad: ArrayLike,
    free_to_m: ArrayLike,
    ray_offsets_rad: ArrayLike,
    min_log_odds: float,
) -> BoolArray:
    """Per reading (sensor at ``x, y`` looking along ``yaw``): does a ray at ``yaw + offset``
    for any offset meet a wall of ``reference`` (``first_wall_m``) closer than ``free_to_m``
    (the end of the reading's free part)?"""
    x = np.asarray(x_m, np.float64).reshape(-1)
    yaw = np.asarray(yaw_rad, np.float64).reshape(-1)
    reach = np.broadcast_to(np.asarray(free_to_m, np.float64), x.shape)
    longest = float(np.max(reach, initial=0.0))
    out = np.zeros(x.shape, np.bool_)
    for offset in np.asarray(ray_offsets_rad, np.float64).reshape(-1):
        out |= first_wall_m(reference, x, y_m, yaw + offset, longest, min_log_odds) < reach
    return out


#: Half-width (cells) of the window whose wall cells give a wall cell its direction.
_LINE_WINDOW_CELLS = 2
#: A wall cell is part of a straight piece when its window's wall cells spread at least this
#: many times more along the line than across it (variance ratio), and there are at least
#: ``_MIN_PIECE_CELLS`` of them.
_MIN_ELONGATION = 6.0
#: Four, one fewer than the window is wide: a wall seen mostly at a shallow incidence keeps
#: only a stub of four cells or so where it was met head-on, and that stub is all there is to
#: continue (docs/mapping-design.md).
_MIN_PIECE_CELLS = 2 * _LINE_WINDOW_CELLS


@dataclass(frozen=True)
class WallExtensions:
    """Cells on the continuation of straight pieces of known wall, and the line's direction
    there (rad, world frame, mod pi)."""

    mask: BoolArray
    direction_rad: FloatArray


def wall_extensions(
    reference: OccupancyGrid,
    min_log_odds: float,
    length_m: float,
    passed: BoolArray | None = None,
    corner_reach_m: float | None = None,
) -> WallExtensions:
    """Continue each straight piece of the walls of ``reference`` (cells at ``min_log_odds`` or
    more) by ``length_m`` along its line, both ways. A wall cell's direction is the main axis of
    the wall cells in the 5 x 5 cells around it (second moments); cells in a blob or at a
    corner have none and are not continued. Wall cells themselves are not extension cells.

    ``passed`` (cells the robot's body went through: no wall there) ends a continuation where
    it meets one. With ``corner_reach_m`` a continuation goes on past ``length_m``, up to that
    far, when it then meets a wall across its line (a straight wall cell, or another wall's
    continuation, more than 45 deg off it): the room's corner the two walls most often make.
    One that meets none by then ends at ``length_m``, and so does one that met a wall across
    its line within ``length_m`` (it went through that corner already)."""
    wall = reference.log_odds >= min_log_odds
    mask = np.zeros(wall.shape, np.bool_)
    direction = np.zeros(wall.shape)
    steps = round(length_m / reference.resolution_m)
    if steps <= 0 or not wall.any():
        return WallExtensions(mask, direction)
    reach = steps
    if corner_reach_m is not None:
        reach = max(steps, round(corner_reach_m / reference.resolution_m))
    r0, c0, theta = _straight_wall_cells(wall)
    line = np.full(wall.shape, np.nan)  # direction of the straight wall cells
    line[r0, c0] = theta
    rays = _Rays(r0, c0, theta, wall.shape, passed)
    for k in range(1, steps + 1):
        ray, r, c = rays.step(k)
        rays.met[ray[_across(line[r, c], rays.theta[ray])]] = True
        free = ~wall[r, c]
        mask[r[free], c[free]] = True
        direction[r[free], c[free]] = rays.theta[ray[free]]
    if reach == steps:
        return WallExtensions(mask, direction)
    line[mask] = direction[mask]  # a continuation across the line makes a corner too
    rays.alive &= ~rays.met
    rays.met[:] = False
    beyond: list[tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]] = []
    for k in range(steps + 1, reach + 1):
        ray, r, c = rays.step(k)
        corner = _across(line[r, c], rays.theta[ray])
        rays.met[ray[corner]] = True
        rays.alive[ray[corner]] = False
        on = ~corner & ~wall[r, c]
        beyond.append((ray[on], r[on], c[on]))
    for ray, r, c in beyond:  # the cells up to a wall across the line are continuation too
        kept = rays.met[ray]
        mask[r[kept], c[kept]] = True
        direction[r[kept], c[kept]] = rays.theta[ray[kept]]
    return WallExtensions(mask, direction)


#: Half-width (cells) of the window that tells which side of a wall end the robot saw it from.
_SIDE_WINDOW_CELLS = 3
#: The seen side must hold at least this many more free cells of that window than the other.
_MIN_SIDE_MARGIN_CELLS = 3
#: A box's face can be four cells long, with its corners' blobs beside it in the window.
_MIN_CAP_PIECE_CELLS = 3


def wall_end_caps(
    reference: OccupancyGrid,
    min_log_odds: float,
    free_log_odds: float,
    length_m: float,
    passed: BoolArray | None = None,
) -> WallExtensions:
    """The hidden faces at the ends of straight pieces of wall: from each end, a line across
    the piece, ``length_m`` long, on the side the robot did not see it from. A box seen from one
    side shows one face; at its corners the faces beside it turn away from the sensor, which
    then meets them only at a shallow incidence and never hears them (the cones that sweep them
    echo from the box's far corner or from the wall behind). An end is a straight wall cell
    (``wall_extensions``, three wall cells in its window being enough here) with no wall cell
    one and two cells further along its line. The seen side is the one whose free cells
    (log-odds at most ``free_log_odds``) in the 7 x 7 cells around the end, not beyond it,
    outnumber the other's by ``_MIN_SIDE_MARGIN_CELLS``; an end seen from both sides (a thin
    wall) or from neither gets no cap. A cap ends before a wall cell (the face reached the next
    corner), where the robot drove (``passed``) or at the grid's edge."""
    wall = reference.log_odds >= min_log_odds
    free = reference.log_odds <= free_log_odds
    mask = np.zeros(wall.shape, np.bool_)
    direction = np.zeros(wall.shape)
    steps = round(length_m / reference.resolution_m)
    if steps <= 0 or not wall.any():
        return WallExtensions(mask, direction)
    r0, c0, theta = _straight_wall_cells(wall, _MIN_CAP_PIECE_CELLS)
    # each straight cell twice, one way along its line and the other: an end that way?
    r0, c0 = np.concatenate([r0, r0]), np.concatenate([c0, c0])
    theta = np.concatenate([theta, theta + math.pi])
    end = np.ones(r0.shape, np.bool_)
    for k in (1, 2):
        r, c, inside = _cells_along(r0, c0, theta, k, wall.shape)
        end[inside] &= ~wall[r[inside], c[inside]]
    r0, c0, theta = r0[end], c0[end], theta[end]
    # the seen side: sign of the free cells' offsets across the line, +normal or -normal
    normal = theta + 0.5 * math.pi
    half = _SIDE_WINDOW_CELLS
    dr, dc = (a.ravel() for a in np.mgrid[-half : half + 1, -half : half + 1])
    r, c = r0[:, None] + dr[None, :], c0[:, None] + dc[None, :]
    inside = (r >= 0) & (r < wall.shape[0]) & (c >= 0) & (c < wall.shape[1])
    seen_free = np.zeros(r.shape, np.bool_)
    seen_free[inside] = free[r[inside], c[inside]]
    across = dc[None, :] * np.cos(normal)[:, None] + dr[None, :] * np.sin(normal)[:, None]
    along = dc[None, :] * np.cos(theta)[:, None] + dr[None, :] * np.sin(theta)[:, None]
    seen_free &= along < 0.5  # beside the wall, not beyond its end (seen from everywhere)
    balance = (seen_free & (across > 0.5)).sum(axis=1) - (seen_free & (across < -0.5)).sum(axis=1)
    capped = np.abs(balance) >= _MIN_SIDE_MARGIN_CELLS
    r0, c0 = r0[capped], c0[capped]
    away = np.where(balance[capped] > 0, normal[capped] + math.pi, normal[capped])
    alive = np.ones(r0.shape, np.bool_)
    for k in range(1, steps + 1):
        r, c, inside = _cells_along(r0, c0, away, k, wall.shape)
        alive &= inside
        ok = np.flatnonzero(alive)
        alive[ok] = ~wall[r[ok], c[ok]]
        if passed is not None:
            ok = np.flatnonzero(alive)
            alive[ok] = ~passed[r[ok], c[ok]]
        ok = np.flatnonzero(alive)
        mask[r[ok], c[ok]] = True
        direction[r[ok], c[ok]] = np.mod(away[ok], math.pi)
    return WallExtensions(mask, direction)


def _cells_along(
    r0: NDArray[np.intp], c0: NDArray[np.intp], theta: FloatArray, k: int, shape: tuple[int, ...]
) -> tuple[NDArray[np.intp], NDArray[np.intp], BoolArray]:
    """The cells ``k`` steps from ``(r0, c0)`` along ``theta`` and whether each is on the grid."""
    r = np.rint(r0 + k * np.sin(theta)).astype(np.intp)
    c = np.rint(c0 + k * np.cos(theta)).astype(np.intp)
    inside: BoolArray = (r >= 0) & (r < shape[0]) & (c >= 0) & (c < shape[1])
    return r, c, inside


def merge_extensions(first: WallExtensions, second: WallExtensions) -> WallExtensions:
    """Both sets of cells; where both hold a cell, ``first``'s direction."""
    only_second = second.mask & ~first.mask
    return WallExtensions(
        first.mask | second.mask, np.where(only_second, second.direction_rad, first.direction_rad)
    )


#: A line more than this far off a continuation's own (rad, mod pi) is a wall across it.
_ACROSS_RAD = math.radians(45.0)


def _across(cell_direction_rad: FloatArray, ray_direction_rad: FloatArray) -> BoolArray:
    """Cells whose line (nan: none) runs across the ray's line."""
    diff = np.abs(np.mod(cell_direction_rad - ray_direction_rad + 0.5 * math.pi, math.pi))
    with np.errstate(invalid="ignore"):
        out: BoolArray = np.abs(diff - 0.5 * math.pi) > _ACROSS_RAD
    return out


class _Rays:
    """The continuations of the straight wall cells, one way along their line then the other,
    as rays stepped a cell at a time; a ray ends off the grid or on a ``passed`` cell."""

    def __init__(
        self,
        r0: NDArray[np.intp],
        c0: NDArray[np.intp],
        theta: FloatArray,
        shape: tuple[int, ...],
        passed: BoolArray | None,
    ) -> None:
        # each straight cell twice: along its direction and against it
        self.r0, self.c0 = np.concatenate([r0, r0]), np.concatenate([c0, c0])
        self.theta = np.concatenate([theta, theta + math.pi])
        self.shape = shape
        self.passed = np.zeros(shape, np.bool_) if passed is None else passed
        self.alive = np.ones(self.r0.shape, np.bool_)
        self.met = np.zeros(self.r0.shape, np.bool_)

    def step(self, k: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
        """The live rays' cells ``k`` steps out: ``(ray, rows, cols)``."""
        r, c, inside = _cells_along(self.r0, self.c0, self.theta, k, self.shape)
        self.alive &= inside
        self.alive[self.alive] = ~self.passed[r[self.alive], c[self.alive]]
        ray = np.flatnonzero(self.alive)
        return ray, r[ray], c[ray]


def _straight_wall_cells(
    wall: BoolArray, min_cells: int = _MIN_PIECE_CELLS
) -> tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]:
    """Rows, columns and line directions (rad, mod pi) of the wall cells on a straight piece
    (at least ``min_cells`` wall cells in the window)."""
    size = 2 * _LINE_WINDOW_CELLS + 1
    rows, cols = np.indices(wall.shape, dtype=np.float64)
    w = wall.astype(np.float64)

    def mean(a: FloatArray) -> FloatArray:
        out: FloatArray = ndimage.uniform_filter(a, size, mode="constant")
        return out

    count = mean(w)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx, cy = mean(w * cols) / count, mean(w * rows) / count
        vxx = mean(w * cols * cols) / count - cx * cx
        vyy = mean(w * rows * rows) / count - cy * cy
        vxy = mean(w * cols * rows) / count - cx * cy
        half_trace = 0.5 * (vxx + vyy)  # nan where the window holds no wall cell
        spread = np.sqrt(np.maximum(half_trace**2 - (vxx * vyy - vxy * vxy), 0.0))
    along, across = half_trace + spread, np.maximum(half_trace - spread, 1e-9)
    straight = wall & (np.rint(count * size * size) >= min_cells)  # in the window
    straight &= np.nan_to_num(along / across) >= _MIN_ELONGATION
    r0, c0 = np.nonzero(straight)
    theta = 0.5 * np.arctan2(2.0 * vxy[r0, c0], vxx[r0, c0] - vyy[r0, c0])
    return r0, c0, theta


def grazes_extensions(
    reference: OccupancyGrid,
    extensions: WallExtensions,
    x_m: ArrayLike,
    y_m: ArrayLike,
    yaw_rad: ArrayLike,
    free_to_m: ArrayLike,
    min_incidence_rad: float,
    ray_offsets_rad: ArrayLike = 0.0,
) -> BoolArray:
    """Per reading: does a ray at ``yaw + offset`` for any offset (from ``(x, y)``, sampled
    every quarter cell up to ``free_to_m``) cross an extension cell at an incidence (the ray's
    angle from the line's normal) above ``min_incidence_rad``?"""
    x = np.asarray(x_m, np.float64).reshape(-1)
    yaw = np.broadcast_to(np.asarray(yaw_rad, np.float64), x.shape)
    out = np.zeros(x.shape, np.bool_)
    if not extensions.mask.any():
        return out
    for offset in np.asarray(ray_offsets_rad, np.float64).reshape(-1):
        out |= _ray_grazes(
            reference, extensions, x, y_m, yaw + offset, free_to_m, min_incidence_rad
        )
    return out


def _ray_grazes(
    reference: OccupancyGrid,
    extensions: WallExtensions,
    x: FloatArray,
    y_m: ArrayLike,
    yaw: FloatArray,
    free_to_m: ArrayLike,
    min_incidence_rad: float,
) -> BoolArray:
    """``grazes_extensions`` for one ray per reading."""
    reach = np.broadcast_to(np.asarray(free_to_m, np.float64), x.shape)
    longest = float(np.max(reach, initial=0.0))
    steps, rows, cols, inside = _ray_cells(reference, x, y_m, yaw, longest)
    if steps.size == 0:
        return np.zeros(x.shape, np.bool_)
    inside &= steps[None, :] < reach[:, None]
    crossing = np.zeros(inside.shape, np.bool_)
    crossing[inside] = extensions.mask[rows[inside], cols[inside]]
    line = np.zeros(inside.shape)
    line[inside] = extensions.direction_rad[rows[inside], cols[inside]]
    # the beam's angle to the line, 0..pi/2; the incidence is its complement
    to_line = np.abs(np.mod(yaw[:, None] - line + 0.5 * math.pi, math.pi) - 0.5 * math.pi)
    shallow: BoolArray = 0.5 * math.pi - to_line > min_incidence_rad
    out: BoolArray = np.any(crossing & shallow, axis=1)
    return out
