"""The map picture: cells as colour blocks, the robot's path, start, goal and final pose drawn
on top, and a strip below with a legend of the colours and a scale bar in metres.

Pure drawing on numpy arrays (Pillow only for the legend's text); ``files.save_png`` writes
the result with the map's geometry in the PNG's metadata.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

RGB = tuple[int, int, int]
PATH_COLOUR: RGB = (255, 255, 255)
PATH_COLOUR_ON_GREY: RGB = (0, 90, 255)  # white would vanish on the ROS palette's free cells
POSE_COLOUR: RGB = (255, 220, 0)
START_COLOUR: RGB = (0, 200, 220)
GOAL_COLOUR: RGB = (230, 0, 200)
STRIP_BACKGROUND: RGB = (255, 255, 255)
TEXT_COLOUR: RGB = (0, 0, 0)
STRIP_HEIGHT_PX = 44


def draw_disc(img: NDArray[np.uint8], r: float, c: float, radius: float, colour: Any) -> None:
    rows, cols, _ = img.shape
    rr, cc = np.ogrid[:rows, :cols]
    img[(rr - r) ** 2 + (cc - c) ** 2 <= radius * radius] = colour


def draw_ring(img: NDArray[np.uint8], r: float, c: float, radius: float, colour: Any) -> None:
    rows, cols, _ = img.shape
    rr, cc = np.ogrid[:rows, :cols]
    d2 = (rr - r) ** 2 + (cc - c) ** 2
    img[(d2 <= radius * radius) & (d2 >= (radius - 1.5) ** 2)] = colour


def draw_polyline(img: NDArray[np.uint8], pts_rc: NDArray[np.float64], colour: Any) -> None:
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


def draw_cross(img: NDArray[np.uint8], r: float, c: float, half: float, colour: Any) -> None:
    for dr in (-1.0, 1.0):
        draw_polyline(img, np.array([[r - half, c - dr * half], [r + half, c + dr * half]]), colour)


def nice_length_m(max_m: float) -> float:
    """The longest 1, 2 or 5 x 10^k metres not over ``max_m``."""
    if not max_m > 0:
        return 0.0
    power = 10.0 ** math.floor(math.log10(max_m))
    return max(step * power for step in (1.0, 2.0, 5.0) if step * power <= max_m)


def _metres_label(length_m: float) -> str:
    return f"{length_m * 100:g} cm" if length_m < 1 else f"{length_m:g} m"


def add_strip(
    img: NDArray[np.uint8],
    entries: Sequence[tuple[str, RGB]],
    metres_per_px: float,
) -> NDArray[np.uint8]:
    """The map image with a strip below: a swatch and a label per entry, then a scale bar about
    a third of the map's width (at least 40 px), labelled in metres."""
    from PIL import Image, ImageDraw, ImageFont  # only when a picture is drawn

    font = ImageFont.load_default()
    rows, cols, _ = img.shape
    measure = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    widths = [12 + 4 + int(measure.textlength(label, font=font)) + 12 for label, _ in entries]
    bar_m = nice_length_m(max(cols / 3, 40) * metres_per_px)
    bar_px = round(bar_m / metres_per_px) if bar_m > 0 else 0
    label = _metres_label(bar_m)
    bar_width = bar_px + 6 + int(measure.textlength(label, font=font))
    width = max(cols, sum(widths) + 8, bar_width + 8)
    canvas = Image.new("RGB", (width, rows + STRIP_HEIGHT_PX), STRIP_BACKGROUND)
    canvas.paste(Image.fromarray(img, "RGB"), (0, 0))
    draw = ImageDraw.Draw(canvas)
    x, y = 4, rows + 4
    for (text, colour), w in zip(entries, widths, strict=True):
        draw.rectangle([x, y, x + 11, y + 11], fill=colour, outline=TEXT_COLOUR)
        draw.text((x + 16, y), text, fill=TEXT_COLOUR, font=font)
        x += w
    y = rows + 26
    if bar_px > 0:
        draw.rectangle([4, y + 4, 4 + bar_px - 1, y + 7], fill=TEXT_COLOUR)
        for tick in (4, 4 + bar_px - 1):
            draw.line([tick, y, tick, y + 10], fill=TEXT_COLOUR)
        draw.text((10 + bar_px, y), label, fill=TEXT_COLOUR, font=font)
    return np.asarray(canvas, np.uint8).copy()
