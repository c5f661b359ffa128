"""Map files: every format round-trips; the ROS pair reloads under nav2's rules cell for cell."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from dani_hil.errors import ConfigError
from dani_hil.mapping.files import (
    FREE,
    OCCUPIED,
    PNG_COLOURS,
    UNKNOWN,
    atomic_write_bytes,
    classify,
    load_map,
    load_npz,
    load_png,
    load_ros,
    save_map,
    save_npz,
    save_png,
    save_ros,
)
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.images import read_png
from dani_hil.mapping.picture import GOAL_COLOUR, START_COLOUR, STRIP_HEIGHT_PX, nice_length_m
from dani_hil.mapping.sensor_model import SensorModelParams


def sample_grid() -> OccupancyGrid:
    """7 x 5 cells with every class, values near the thresholds, a non-lattice origin."""
    rng = np.random.default_rng(1)
    log_odds = rng.normal(0.0, 2.0, (5, 7)).astype(np.float32)
    log_odds[0, :3] = [0.0, 0.6190392, -1.4106]  # unknown, just under 0.65, just under 0.196
    log_odds[4, 6] = 3.4760986  # the top-right cell occupied (row 0 of the image, last column)
    return OccupancyGrid(log_odds, 0.05, (-1.275, 2.5))


def nav2_load(yaml_path: Path) -> tuple[np.ndarray, float, list[float]]:
    """Written from nav2_map_server's map_io.cpp (loadMapFromFile), independently of ours:
    shade = pixel/255; occ = negate ? shade : 1 - shade; trinary: occ > occupied_thresh ->
    100, occ < free_thresh -> 0, else -1; image row 0 is the map's top row."""
    meta: dict[str, str] = {}
    for line in yaml_path.read_text().splitlines():
        key, _, value = line.partition(":")
        meta[key.strip()] = value.strip()
    raw = (yaml_path.parent / meta["image"]).read_bytes()
    magic, cols, rows, maxval, body = raw.split(maxsplit=4)
    assert magic == b"P5" and maxval == b"255"
    pixels = np.frombuffer(body, np.uint8).reshape(int(rows), int(cols))
    assert meta["mode"] == "trinary"
    negate = int(meta["negate"])
    occ_t, free_t = float(meta["occupied_thresh"]), float(meta["free_thresh"])
    out = np.empty(pixels.shape, np.int16)
    for r in range(pixels.shape[0]):
        for c in range(pixels.shape[1]):
            shade = pixels[r, c] / 255.0
            occ = shade if negate else 1.0 - shade
            out[pixels.shape[0] - 1 - r, c] = 100 if occ_t < occ else (0 if occ < free_t else -1)
    origin = [float(v) for v in meta["origin"].strip("[]").split(",")]
    return out, float(meta["resolution"]), origin


def test_ros_pair_reloads_identically_under_nav2_rules(tmp_path: Path) -> None:
    grid = sample_grid()
    yaml_path, pgm_path = save_ros(grid, tmp_path / "room")
    assert (yaml_path.name, pgm_path.name) == ("room.yaml", "room.pgm")
    text = yaml_path.read_text()
    for line in ("mode: trinary", "negate: 0", "occupied_thresh: 0.65", "free_thresh: 0.196"):
        assert line in text
    classes = classify(grid)
    assert {UNKNOWN, FREE, OCCUPIED} <= set(np.unique(classes).tolist())
    nav2, res, origin = nav2_load(yaml_path)
    assert np.array_equal(nav2, classes.astype(np.int16))  # unknown included
    assert res == 0.05 and origin == [-1.275, 2.5, 0.0]
    # Pixel values and orientation: top-right pixel is the occupied top-right cell.
    pixels = pgm_path.read_bytes().split(maxsplit=4)[4]
    assert pixels[6] == 0 and set(pixels) <= {0, 205, 254}
    # nav2's saver default free_thresh 0.25 would turn our 205 unknown into free:
    yaml_path.write_text(text.replace("free_thresh: 0.196", "free_thresh: 0.25"))
    trap, _, _ = nav2_load(yaml_path)
    assert not np.any(trap == -1)


def test_ros_round_trip_through_our_loader(tmp_path: Path) -> None:
    grid = sample_grid()
    save_ros(grid, tmp_path / "m.yaml")
    back = load_ros(tmp_path / "m.yaml")
    assert back.resolution_m == grid.resolution_m and back.origin_xy_m == grid.origin_xy_m
    assert np.array_equal(classify(back), classify(grid))
    assert np.array_equal(classify(load_map(tmp_path / "m.pgm")), classify(grid))
    # Saving the reloaded grid writes the same bytes.
    save_ros(back, tmp_path / "again")
    assert (tmp_path / "again.pgm").read_bytes() == (tmp_path / "m.pgm").read_bytes()


def test_npz_is_lossless_and_keeps_the_parameters(tmp_path: Path) -> None:
    grid = sample_grid()
    params = SensorModelParams(cone_half_width_rad=math.radians(12), outside_window="downweight")
    save_npz(grid, tmp_path / "m.npz", params)
    back, back_params = load_npz(tmp_path / "m.npz")
    assert back.log_odds.dtype == np.float32
    assert np.array_equal(back.log_odds, grid.log_odds)
    assert back.origin_xy_m == grid.origin_xy_m and back.resolution_m == grid.resolution_m
    assert back_params == params
    save_npz(grid, tmp_path / "n.npz")
    assert load_npz(tmp_path / "n.npz")[1] is None


def test_png_has_paper_colours_and_reads_back(tmp_path: Path) -> None:
    grid = sample_grid()
    save_png(grid, tmp_path / "m.png", scale=3)
    img, text = read_png(tmp_path / "m.png")
    meta = json.loads(text["dani-hil"])
    assert meta["scale"] == 3 and meta["cells"] == [7, 5] and meta["palette"] == "paper"
    assert img.shape[0] == 15 + STRIP_HEIGHT_PX and img.shape[1] >= 21
    assert tuple(img[1, 19]) == (220, 30, 30)  # top-right cell occupied: red
    back = load_png(tmp_path / "m.png")
    assert np.array_equal(classify(back), classify(grid))
    assert back.origin_xy_m == grid.origin_xy_m
    # With a path and a pose drawn it still decodes; the drawing is on top.
    save_png(grid, tmp_path / "p.png", path_xy=[[-1.2, 2.55], [-0.95, 2.7]], pose=(-0.95, 2.7, 0.5))
    img2, _ = read_png(tmp_path / "p.png")
    assert np.any(np.all(img2 == (255, 255, 255), axis=2))
    assert np.any(np.all(img2 == (255, 220, 0), axis=2))


def colour_pixels(img: np.ndarray, colour: tuple[int, int, int]) -> np.ndarray:
    return np.argwhere(np.all(img == np.array(colour, np.uint8), axis=2))


def test_png_has_a_legend_a_scale_bar_and_start_and_goal_markers(tmp_path: Path) -> None:
    log_odds = np.full((40, 60), -3.0, np.float32)
    log_odds[0, :] = log_odds[-1, :] = 3.0
    grid = OccupancyGrid(log_odds, 0.05, (0.0, 0.0))
    save_png(grid, tmp_path / "m.png", start_xy=(0.5, 0.5), goal_xy=(2.5, 1.5), scale=4)
    img, _ = read_png(tmp_path / "m.png")
    map_rows = 40 * 4
    strip = img[map_rows:]
    # every class colour has its swatch in the strip below the map, and the markers too
    for colour in (*PNG_COLOURS.values(), START_COLOUR, GOAL_COLOUR):
        assert len(colour_pixels(strip, colour)) >= 100, colour  # a 12 x 12 swatch
    # the start ring is centred on (0.5, 0.5) m: column 40, row 160 - 40 = 120 of the map
    rows, cols = colour_pixels(img[:map_rows], START_COLOUR).T
    assert abs(rows.mean() - 119.5) < 1.5 and abs(cols.mean() - 39.5) < 1.5
    rows, cols = colour_pixels(img[:map_rows], GOAL_COLOUR).T
    assert abs(rows.mean() - 39.5) < 1.5 and abs(cols.mean() - 199.5) < 1.5  # (2.5, 1.5) m
    # the scale bar: a black run 4 px tall whose length is a round number of metres
    # (a third of the 240 px map is 1.0 m at 0.0125 m per pixel: 80 px)
    bar = np.all(strip == 0, axis=2)
    longest = max(
        len(run) for row in bar for run in "".join("#" if v else " " for v in row).split()
    )
    assert longest == 80
    assert [nice_length_m(v) for v in (0.9, 1.0, 3.3, 7.0, 0.012)] == [0.5, 1.0, 2.0, 5.0, 0.01]


def test_png_ros_palette_reads_back_and_says_so(tmp_path: Path) -> None:
    grid = sample_grid()
    save_map(grid, tmp_path / "r.png", palette="ros")
    img, text = read_png(tmp_path / "r.png")
    assert json.loads(text["dani-hil"])["palette"] == "ros"
    assert tuple(img[1, 19]) == (0, 0, 0)  # occupied: black
    assert np.array_equal(classify(load_png(tmp_path / "r.png")), classify(grid))
    with pytest.raises(ConfigError, match="unknown palette"):
        save_map(grid, tmp_path / "x.png", palette="neon")


def test_save_map_by_suffix_and_errors(tmp_path: Path) -> None:
    grid = sample_grid()
    assert [p.name for p in save_map(grid, tmp_path / "a.yaml")] == ["a.yaml", "a.pgm"]
    assert [p.name for p in save_map(grid, tmp_path / "a.npz")] == ["a.npz"]
    with pytest.raises(ConfigError, match="unknown map format"):
        save_map(grid, tmp_path / "a.bmp")
    with pytest.raises(ConfigError, match="no such map"):
        load_map(tmp_path / "missing.npz")
    (tmp_path / "bad.yaml").write_text("image: x.pgm\nresolution: 0.1\n")
    with pytest.raises(ConfigError, match="origin"):
        load_map(tmp_path / "bad.yaml")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ConfigError):
        load_map(tmp_path / "junk.npz")


def test_atomic_write_leaves_no_temp_files(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "f.bin"
    atomic_write_bytes(target, b"one")
    atomic_write_bytes(target, b"two")
    assert target.read_bytes() == b"two"
    assert os.listdir(target.parent) == ["f.bin"]
