"""The half-block grid renderer: colours, orientation, run merging, overlays, viewport maths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from dani_hil.tui import grid_render as gr
from dani_hil.tui.model import Beam, MapView, Overlays, PoseView


def decode(strips, renderer: gr.RowRenderer) -> np.ndarray:
    """Back from Strips to pixel colour indices, one terminal cell at a time."""
    index = {c.get_truecolor(): i for i, c in enumerate(renderer.palette)}
    rows = []
    for strip in strips:
        upper, lower = [], []
        for seg in strip:
            bg = index[seg.style.bgcolor.get_truecolor()]
            fg = index[seg.style.color.get_truecolor()] if seg.style.color else bg
            for ch in seg.text:
                assert ch in (" ", gr.UPPER_HALF)
                upper.append(fg if ch == gr.UPPER_HALF else bg)
                lower.append(bg)
        rows += [upper, lower]
    return np.array(rows, dtype=np.uint8)


def naive_runs(pairs_row: list[int]) -> int:
    runs = 0
    for i, p in enumerate(pairs_row):
        if i == 0 or p != pairs_row[i - 1]:
            runs += 1
    return runs


def test_classify_uses_the_papers_three_classes_and_nan_is_unknown() -> None:
    p = np.array([[0.1, 0.5, 0.9, np.nan, 0.495, 0.52]], dtype=np.float32)
    out = gr.classify(p, gr.ColourMode.CLASSES)
    assert out.tolist() == [[gr.FREE, gr.UNKNOWN, gr.OCCUPIED, gr.UNKNOWN, gr.UNKNOWN, gr.OCCUPIED]]


def test_paper_colours_blue_free_red_occupied_green_unknown() -> None:
    def dominant(i: int) -> int:
        return int(np.argmax(gr.PALETTE[i].get_truecolor()))

    assert (dominant(gr.FREE), dominant(gr.OCCUPIED), dominant(gr.UNKNOWN)) == (2, 0, 1)


def test_shading_is_monotonic_in_probability() -> None:
    p = np.linspace(0, 1, 33, dtype=np.float32)[None, :]
    idx = gr.classify(p, gr.ColourMode.SHADE)[0]
    grey = [gr.PALETTE[i].get_truecolor()[0] for i in idx]
    assert grey == sorted(grey, reverse=True) and grey[0] > grey[-1]


@settings(max_examples=60, deadline=None)
@given(
    hnp.arrays(
        np.uint8, st.tuples(st.integers(1, 9), st.integers(1, 17)), elements=st.integers(0, 4)
    )
)
def test_render_round_trips_and_merges_every_run(pixels: np.ndarray) -> None:
    renderer = gr.RowRenderer()
    strips = renderer.render(pixels)
    padded = pixels if len(pixels) % 2 == 0 else np.vstack([pixels, np.zeros_like(pixels[:1])])
    assert np.array_equal(decode(strips, renderer), padded)
    pairs = (padded[0::2].astype(int) * gr.PALETTE_SIZE + padded[1::2]).tolist()
    for strip, row in zip(strips, pairs, strict=True):
        assert len(list(strip)) == naive_runs(row)
        assert strip.cell_length == pixels.shape[1]


def small_map() -> MapView:
    p = np.full((4, 6), 0.5, dtype=np.float32)
    p[0, 0] = 0.9  # bottom-left cell occupied
    p[3, 5] = 0.1  # top-right cell free
    return MapView(p, 0.1, (1.0, 2.0), version=1)


def test_sampling_flips_rows_so_the_map_origin_is_lower_left() -> None:
    grid = small_map()
    view = gr.Viewport((1.3, 2.2), 1.0, 6, 2)  # exactly the map: 6 columns, 4 pixel rows
    px = gr.sample_classes(gr.classify(grid.probability, gr.ColourMode.CLASSES), grid, view)
    assert px.shape == (4, 6)
    assert px[3, 0] == gr.OCCUPIED and px[0, 5] == gr.FREE
    assert (px == gr.UNKNOWN).sum() == 22


def test_outside_the_map_is_outside_and_zoom_repeats_cells() -> None:
    grid = small_map()
    view = gr.Viewport((1.3, 2.2), 2.0, 16, 6)  # 2 pixels per cell, wider than the map
    px = gr.sample_classes(gr.classify(grid.probability, gr.ColourMode.CLASSES), grid, view)
    assert px[:, 0].tolist() == [gr.OUTSIDE] * 12 and px[0].tolist() == [gr.OUTSIDE] * 16
    occupied = np.argwhere(px == gr.OCCUPIED)
    assert len(occupied) == 4 and np.ptp(occupied[:, 0]) == 1 and np.ptp(occupied[:, 1]) == 1


def test_viewport_cell_to_world_inverts_world_to_pixel() -> None:
    view = gr.Viewport((3.0, -1.0), 2.0, 40, 10)
    for col, row in ((0, 0), (39, 9), (17, 4)):
        x, y = view.cell_to_world(col, row, 0.1)
        px, py = view.world_to_pixel(x, y, 0.1)
        assert math.floor(px) == col and math.floor(py / 2) == row


def test_overlays_robot_heading_goal_beam_and_direction() -> None:
    view = gr.Viewport((0.0, 0.0), 1.0, 41, 21)  # pixel (20.5, 21) is the world origin
    px = np.full((42, 41), gr.FREE, dtype=np.uint8)
    pose = PoseView(0.0, 0.0, 0.0)
    overlays = Overlays(
        trajectory_xy_m=np.array([[-1.5, -1.0], [-1.5, 1.0]]),
        beam=Beam((0.0, 0.0), (0.0, 1.5)),
        goal_xy_m=(1.5, 0.0),
        direction_rad=math.pi,
    )
    gr.paint_overlays(px, view, 0.1, pose, overlays)
    assert px[21, 20] == gr.HEADING  # centre: the heading line starts there
    assert px[21, 23] == gr.HEADING and px[21, 17] == gr.DIRECTION  # nose east, plan west
    assert gr.ROBOT in px[19:24, 18:23]
    assert px[21, 35] == gr.GOAL and px[20, 35] == gr.GOAL  # a cross at x = +1.5 m
    assert px[8, 20] == gr.BEAM  # north of the robot, 1.3 m up
    assert (px[11:32, 5] == gr.TRAJECTORY).all()  # x = -1.5 m, y from -1 to 1


def test_no_pose_no_robot_and_no_map_renders_outside() -> None:
    renderer = gr.RowRenderer()
    view = gr.Viewport((0.0, 0.0), 1.0, 10, 3)
    strips = gr.render_grid(renderer, None, None, view, PoseView(), Overlays())
    assert np.array_equal(decode(strips, renderer), np.full((6, 10), gr.OUTSIDE))
    assert all(len(list(s)) == 1 for s in strips)


@pytest.mark.parametrize("mode", list(gr.ColourMode))
def test_noisy_map_gives_far_fewer_segments_than_cells(mode: gr.ColourMode) -> None:
    from dani_hil.tui.synthetic import room_probability_grid

    p = room_probability_grid(120, 200, seed=0)
    grid = MapView(p, 0.1, (0.0, 0.0))
    view = gr.Viewport((10.0, 6.0), 1.0, 200, 60)
    strips = gr.render_grid(
        gr.RowRenderer(), gr.classify(p, mode), grid, view, PoseView(), Overlays()
    )
    segments = sum(len(list(s)) for s in strips)
    assert len(strips) == 60 and segments < 200 * 60 * (
        0.1 if mode is gr.ColourMode.CLASSES else 0.8
    )
