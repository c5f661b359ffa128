"""Time to render one frame of a 200 x 120-cell grid view (the TUI's hot path).

Each frame the map changes (a new version, as while mapping) and the robot moves, so nothing
is served from a cache: classify cells, sample the viewport, paint overlays, merge runs, build
Strips. Measured two ways: the pure row renderer, and the GridView widget inside a headless
textual app (show() then render_line for every line). Also reported: the cost of turning the
strips into terminal escape sequences.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import statistics
import time
from typing import Any

import numpy as np
from rich.console import Console
from textual.app import App, ComposeResult

from dani_hil.tui.grid_render import ColourMode, RowRenderer, Viewport, classify, render_grid
from dani_hil.tui.grid_view import GridView
from dani_hil.tui.model import Beam, MapView, Overlays, PoseView
from dani_hil.tui.synthetic import room_probability_grid

from . import BenchError

COLS, ROWS = 200, 120  # grid cells in view: 200 terminal columns x 60 terminal rows
RES_M = 0.1


def frame_inputs(k: int, base: np.ndarray) -> tuple[MapView, PoseView, Overlays]:
    """Frame k: the map with a few cells changed, the robot moved along a loop."""
    p = base.copy()
    p[(k * 7) % ROWS, (k * 13) % COLS] = 0.9
    a = 2 * math.pi * k / 100
    pose = PoseView(10 + 6 * math.cos(a), 6 + 3 * math.sin(a), a + math.pi / 2)
    trail = np.column_stack(
        (10 + 6 * np.cos(np.linspace(0, a, 200)), 6 + 3 * np.sin(np.linspace(0, a, 200)))
    )
    beam = Beam((pose.x_m, pose.y_m), (pose.x_m + 2 * math.cos(a), pose.y_m + 2 * math.sin(a)))
    overlays = Overlays(trail, beam, goal_xy_m=(18.0, 10.0), direction_rad=a)
    return MapView(p, RES_M, (0.0, 0.0), version=k), pose, overlays


def bench_pure(frames: int, mode: ColourMode, base: np.ndarray) -> dict[str, float]:
    renderer = RowRenderer()
    view = Viewport((COLS * RES_M / 2, ROWS * RES_M / 2), 1.0, COLS, ROWS // 2)
    console = Console(color_system="truecolor", force_terminal=True, width=COLS)
    times, ansi, segments = [], [], []
    for k in range(frames):
        grid, pose, overlays = frame_inputs(k, base)
        t0 = time.perf_counter()
        strips = render_grid(renderer, classify(grid.probability, mode), grid, view, pose, overlays)
        t1 = time.perf_counter()
        "".join(strip.render(console) for strip in strips)
        t2 = time.perf_counter()
        times.append(t1 - t0)
        ansi.append(t2 - t1)
        segments.append(sum(len(list(strip)) for strip in strips))
    return {
        "render_ms_median": statistics.median(times) * 1e3,
        "render_ms_p90": sorted(times)[int(0.9 * len(times))] * 1e3,
        "ansi_ms_median": statistics.median(ansi) * 1e3,
        "segments_per_frame": statistics.median(segments),
    }


class BenchApp(App[None]):
    CSS = "GridView { width: 200; height: 60; border: none; }"

    def compose(self) -> ComposeResult:
        yield GridView()


async def bench_widget(frames: int, base: np.ndarray) -> float:
    app = BenchApp()
    times = []
    async with app.run_test(size=(COLS, ROWS // 2)) as pilot:
        grid = app.query_one(GridView)
        await pilot.pause()
        assert grid.size.width == COLS and grid.size.height == ROWS // 2, grid.size
        for k in range(frames):
            grid_map, pose, overlays = frame_inputs(k, base)
            t0 = time.perf_counter()
            grid.show(grid_map, pose, overlays)
            lines = [grid.render_line(y) for y in range(grid.size.height)]
            times.append(time.perf_counter() - t0)
            assert len(lines) == ROWS // 2
        assert grid.frames_rendered >= frames
    return statistics.median(times) * 1e3


QUICK = {"frames": 30}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=200, help="frames to render")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.frames < 1:
        raise BenchError("--frames must be at least 1")
    base = room_probability_grid(ROWS, COLS, seed=0)
    classes = bench_pure(args.frames, ColourMode.CLASSES, base)
    shade = bench_pure(args.frames, ColourMode.SHADE, base)
    widget_ms = asyncio.run(bench_widget(args.frames, base))
    result = {
        "view_cells": [COLS, ROWS],
        "frames": args.frames,
        "render_ms_median": round(classes["render_ms_median"], 3),
        "render_ms_p90": round(classes["render_ms_p90"], 3),
        "segments_per_frame": classes["segments_per_frame"],
        "widget_render_lines_ms_median": round(widget_ms, 3),
        "shade_render_ms_median": round(shade["render_ms_median"], 3),
        "shade_segments_per_frame": shade["segments_per_frame"],
        "ansi_ms_median": round(classes["ansi_ms_median"], 3),
        "shade_ansi_ms_median": round(shade["ansi_ms_median"], 3),
    }
    return result
