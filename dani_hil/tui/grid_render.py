"""Pure rendering of an occupancy grid into terminal rows of half blocks.

Each terminal cell shows two square "pixels": the upper one as the foreground of '▀', the lower
one as its background. The work is done in numpy: classify cells into colour indices, sample
them for the viewport, paint the overlays, pair the upper and lower pixels, and find the runs of
equal pairs in every row at once. Only the last step, one Segment per run, is a Python loop: the
segment count is what textual's cost depends on (DEPENDENCY-NOTES.md), so runs are merged.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from rich.color import Color
from rich.segment import Segment
from rich.style import Style
from textual.strip import Strip

from dani_hil.tui.model import MapView, Overlays, PoseView

IndexArray = npt.NDArray[np.intp]
ClassArray = npt.NDArray[np.uint8]

UPPER_HALF = "▀"
ROBOT_RADIUS_M = 0.2  # about the DaNI's footprint; drawn at least one pixel wide
UNKNOWN_BAND = 0.01  # |p - 0.5| below this counts as unknown (Eq. 7 of the paper says == 0.5)
SHADES = 16


class ColourMode(enum.Enum):
    """How cells are coloured: the paper's three classes, or shading by probability."""

    CLASSES = "classes"
    SHADE = "shade"


# Colour indices. Cells take the first ones, overlays the last ones.
OUTSIDE, FREE, UNKNOWN, OCCUPIED = 0, 1, 2, 3
SHADE_0 = 4
TRAJECTORY = SHADE_0 + SHADES
BEAM, BEAM_NO_ECHO, DIRECTION, GOAL, ROBOT, HEADING = range(TRAJECTORY + 1, TRAJECTORY + 7)
PALETTE_SIZE = HEADING + 1


def _palette() -> list[Color]:
    colours = [Color.parse(c) for c in ("#161616", "#2050d0", "#20a040", "#d02828")]
    for level in range(SHADES):  # white = surely free ... black = surely occupied
        v = round(235 - 215 * level / (SHADES - 1))
        colours.append(Color.from_rgb(v, v, v))
    overlay = ("#a8a8a8", "#00e8e8", "#007878", "#ff9000", "#ff30ff", "#ffff00", "#ffffff")
    colours.extend(Color.parse(c) for c in overlay)
    assert len(colours) == PALETTE_SIZE
    return colours


PALETTE = _palette()


def classify(probability: npt.NDArray[np.floating], mode: ColourMode) -> ClassArray:
    """Colour index of every cell (NaN cells count as unknown)."""
    p = np.asarray(probability, dtype=np.float32)
    if mode is ColourMode.CLASSES:
        out = np.full(p.shape, UNKNOWN, dtype=np.uint8)
        out[p < 0.5 - UNKNOWN_BAND] = FREE
        out[p > 0.5 + UNKNOWN_BAND] = OCCUPIED
        return out
    levels = np.nan_to_num(p, nan=0.5) * SHADES
    return (SHADE_0 + np.clip(levels.astype(np.int16), 0, SHADES - 1)).astype(np.uint8)


@dataclass(frozen=True)
class Viewport:
    """What part of the world a widget of ``width`` x ``height`` terminal cells shows.

    ``scale`` is pixels per grid cell (a pixel is half a terminal cell: 1 column x 1/2 row,
    about square); below 1 the view is zoomed out and samples every 1/scale-th cell.
    """

    centre_xy_m: tuple[float, float]
    scale: float
    width: int
    height: int

    @property
    def pixel_rows(self) -> int:
        return 2 * self.height

    def pixel_m(self, resolution_m: float) -> float:
        return resolution_m / self.scale

    def world_to_pixel(self, x_m: float, y_m: float, resolution_m: float) -> tuple[float, float]:
        """(column, pixel row from the top) of a world point, as floats."""
        size = self.pixel_m(resolution_m)
        cx, cy = self.centre_xy_m
        return (x_m - cx) / size + self.width / 2, (cy - y_m) / size + self.pixel_rows / 2

    def cell_to_world(self, column: int, row: int, resolution_m: float) -> tuple[float, float]:
        """World point at the centre of terminal cell (column, row); rows count from the top."""
        size = self.pixel_m(resolution_m)
        cx, cy = self.centre_xy_m
        x = cx + (column + 0.5 - self.width / 2) * size
        y = cy - (2 * row + 1 - self.pixel_rows / 2) * size
        return x, y


def sample_classes(classes: ClassArray, grid: MapView, view: Viewport) -> ClassArray:
    """Pixels of the viewport (pixel rows x columns, top row first) from classified cells."""
    rows, cols = classes.shape
    ox, oy = grid.origin_xy_m
    cx, cy = view.centre_xy_m
    c0 = (cx - ox) / grid.resolution_m
    r0 = (cy - oy) / grid.resolution_m
    col_f = c0 + (np.arange(view.width) + 0.5 - view.width / 2) / view.scale
    row_f = r0 - (np.arange(view.pixel_rows) + 0.5 - view.pixel_rows / 2) / view.scale
    col_i = np.floor(col_f).astype(np.intp)
    row_i = np.floor(row_f).astype(np.intp)
    # Out-of-map pixels index the padding row/column, which holds OUTSIDE.
    col_i[(col_i < 0) | (col_i >= cols)] = cols
    row_i[(row_i < 0) | (row_i >= rows)] = rows
    padded = np.full((rows + 1, cols + 1), OUTSIDE, dtype=np.uint8)
    padded[:rows, :cols] = classes
    return padded[np.ix_(row_i, col_i)]


def _paint_points(
    pixels: ClassArray, px: npt.NDArray[np.floating], py: npt.NDArray[np.floating], colour: int
) -> None:
    i = np.floor(px).astype(np.intp)
    j = np.floor(py).astype(np.intp)
    inside = (i >= 0) & (i < pixels.shape[1]) & (j >= 0) & (j < pixels.shape[0])
    pixels[j[inside], i[inside]] = colour


def paint_line(
    pixels: ClassArray, start: tuple[float, float], end: tuple[float, float], colour: int
) -> None:
    """Paint a straight segment between two pixel positions."""
    steps = int(max(abs(end[0] - start[0]), abs(end[1] - start[1])) * 2) + 2
    t = np.linspace(0.0, 1.0, steps)
    _paint_points(
        pixels, start[0] + t * (end[0] - start[0]), start[1] + t * (end[1] - start[1]), colour
    )


def paint_polyline(pixels: ClassArray, points: npt.NDArray[np.floating], colour: int) -> None:
    """Paint a polyline of pixel positions ((N, 2): column, row) in one vectorised pass."""
    if len(points) == 0:
        return
    if len(points) == 1:
        _paint_points(pixels, points[:, 0], points[:, 1], colour)
        return
    a, b = points[:-1], points[1:]
    lengths = np.max(np.abs(b - a), axis=1)
    samples = int(min(np.ceil(lengths.max()) * 2 + 2, 4096))
    t = np.linspace(0.0, 1.0, samples)[None, :, None]
    pts = (a[:, None, :] + t * (b - a)[:, None, :]).reshape(-1, 2)
    _paint_points(pixels, pts[:, 0], pts[:, 1], colour)


def paint_disc(
    pixels: ClassArray, centre: tuple[float, float], radius_px: float, colour: int
) -> None:
    r = max(radius_px, 0.75)
    x0, x1 = math.floor(centre[0] - r), math.ceil(centre[0] + r)
    y0, y1 = math.floor(centre[1] - r), math.ceil(centre[1] + r)
    jj, ii = np.mgrid[y0 : y1 + 1, x0 : x1 + 1]
    near = (ii + 0.5 - centre[0]) ** 2 + (jj + 0.5 - centre[1]) ** 2 <= r * r
    if not near.any():  # a tiny disc between pixel centres: take the pixel it sits in
        near = (ii == math.floor(centre[0])) & (jj == math.floor(centre[1]))
    _paint_points(pixels, ii[near].astype(float), jj[near].astype(float), colour)


def paint_overlays(
    pixels: ClassArray, view: Viewport, resolution_m: float, pose: PoseView, overlays: Overlays
) -> None:
    """Trajectory, beam, goal, planner direction and robot, in that order (last on top)."""
    size = view.pixel_m(resolution_m)

    def px(x: float, y: float) -> tuple[float, float]:
        return view.world_to_pixel(x, y, resolution_m)

    traj = np.asarray(overlays.trajectory_xy_m, dtype=float).reshape(-1, 2)
    if len(traj):
        cx, cy = view.centre_xy_m
        points = np.column_stack(
            (
                (traj[:, 0] - cx) / size + view.width / 2,
                (cy - traj[:, 1]) / size + view.pixel_rows / 2,
            )
        )
        paint_polyline(pixels, points, TRAJECTORY)
    if overlays.beam is not None:
        colour = BEAM if overlays.beam.echo else BEAM_NO_ECHO
        paint_line(pixels, px(*overlays.beam.start_xy_m), px(*overlays.beam.end_xy_m), colour)
    if overlays.goal_xy_m is not None:
        gx, gy = px(*overlays.goal_xy_m)
        arm = max(1.0, 0.15 / size)
        paint_line(pixels, (gx - arm, gy), (gx + arm, gy), GOAL)
        paint_line(pixels, (gx, gy - arm), (gx, gy + arm), GOAL)
    if not pose.known:
        return
    radius_px = ROBOT_RADIUS_M / size
    centre = px(pose.x_m, pose.y_m)
    if overlays.direction_rad is not None:
        reach = radius_px + max(3.0, 0.5 / size)
        tip = (
            centre[0] + reach * math.cos(overlays.direction_rad),
            centre[1] - reach * math.sin(overlays.direction_rad),
        )
        paint_line(pixels, centre, tip, DIRECTION)
    paint_disc(pixels, centre, radius_px, ROBOT)
    reach = radius_px + 1.5
    nose = (centre[0] + reach * math.cos(pose.yaw_rad), centre[1] - reach * math.sin(pose.yaw_rad))
    paint_line(pixels, centre, nose, HEADING)


class RowRenderer:
    """Turns pixel colour indices into Strips, caching one Style and text per run shape."""

    def __init__(self, palette: list[Color] | None = None) -> None:
        self.palette = palette if palette is not None else PALETTE
        self._styles: dict[int, Style] = {}
        self._texts: dict[tuple[bool, int], str] = {}
        self._segments: dict[int, Segment] = {}  # key: pair * (width + 1) + run length
        self._width = -1

    def _style(self, pair: int) -> Style:
        style = self._styles.get(pair)
        if style is None:
            upper, lower = divmod(pair, PALETTE_SIZE)
            if upper == lower:  # a plain space: fewer escape codes than '▀' in two colours
                style = Style(bgcolor=self.palette[lower])
            else:
                style = Style(color=self.palette[upper], bgcolor=self.palette[lower])
            self._styles[pair] = style
        return style

    def _text(self, same: bool, length: int) -> str:
        key = (same, length)
        text = self._texts.get(key)
        if text is None:
            text = (" " if same else UPPER_HALF) * length
            self._texts[key] = text
        return text

    def render(self, pixels: ClassArray) -> list[Strip]:
        """One Strip per pair of pixel rows (an odd last row is paired with OUTSIDE)."""
        if pixels.shape[0] % 2:
            pixels = np.vstack([pixels, np.full((1, pixels.shape[1]), OUTSIDE, np.uint8)])
        height, width = pixels.shape[0] // 2, pixels.shape[1]
        if width != self._width or len(self._segments) > 50_000:
            self._segments.clear()  # keys depend on the width; bound the cache
            self._width = width
        if width == 0 or height == 0:
            return [Strip([], 0) for _ in range(height)]
        upper = pixels[0::2].astype(np.int32)
        lower = pixels[1::2].astype(np.int32)
        pairs = upper * PALETTE_SIZE + lower
        starts = np.ones(pairs.shape, dtype=bool)
        starts[:, 1:] = pairs[:, 1:] != pairs[:, :-1]
        flat_starts = np.flatnonzero(starts)
        # Every row begins with a run, so the next run's start is this run's end, row ends too.
        lengths = np.diff(np.append(flat_starts, pairs.size))
        run_pairs = pairs.ravel()[flat_starts]
        row_first = np.searchsorted(flat_starts, np.arange(height + 1) * width)
        # One cached Segment per (pair, length): the loop below is then dictionary look-ups.
        keys = (run_pairs.astype(np.int64) * (width + 1) + lengths).tolist()
        cache = self._segments
        missing = set(keys).difference(cache)
        for key in missing:
            pair, length = divmod(key, width + 1)
            upper_i, lower_i = divmod(pair, PALETTE_SIZE)
            cache[key] = Segment(self._text(upper_i == lower_i, length), self._style(pair))
        segments = list(map(cache.__getitem__, keys))
        bounds = row_first.tolist()
        strips = [Strip(segments[bounds[row] : bounds[row + 1]], width) for row in range(height)]
        return strips


def render_grid(
    renderer: RowRenderer,
    classes: ClassArray | None,
    grid: MapView | None,
    view: Viewport,
    pose: PoseView,
    overlays: Overlays,
) -> list[Strip]:
    """All rows of a viewport: cells, then overlays, then runs."""
    if grid is None or classes is None:
        pixels = np.full((view.pixel_rows, view.width), OUTSIDE, dtype=np.uint8)
        resolution_m = 0.1
    else:
        pixels = sample_classes(classes, grid, view)
        resolution_m = grid.resolution_m
    paint_overlays(pixels, view, resolution_m, pose, overlays)
    return renderer.render(pixels)
