"""`dani-hil fleet monitor`: the merged map and every robot of a fleet in the TUI.

A :class:`FleetMerger` runs in this process (its own Zenoh subscriber and thread); the app
polls its snapshot twice a second, shows the merged map in the project's GridView with the
selected robot's pose and trail (n: next robot) and a table of all robots (state, pose,
map sequence, stale).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from textual.app import App, ComposeResult
from textual.binding import Binding, BindingType
from textual.containers import Horizontal
from textual.css.query import NoMatches
from textual.widgets import DataTable, Footer, Header

from dani_hil.fleet.merger import FleetMerger, RobotView
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.tui.grid_view import GridView
from dani_hil.tui.model import MapView, Overlays, PoseView

REFRESH_S = 0.5


def robot_rows(robots: dict[str, RobotView]) -> list[tuple[str, str, str, str, str]]:
    """One table row per robot, in name order: name, state, pose, map seq, health."""
    rows = []
    for name in sorted(robots):
        v = robots[name]
        pose = "-"
        if v.pose is not None:
            p = v.pose
            pose = f"{p['x_m']:.2f}, {p['y_m']:.2f}, {math.degrees(p['yaw_rad']):.0f} deg"
        state = str(v.state.get("state", "?"))
        if v.state.get("exit_reason"):
            state += f" ({v.state['exit_reason']})"
        rows.append((name, state, pose, str(v.map_seq), "STALE" if v.stale else "ok"))
    return rows


class FleetMonitor(App[None]):
    TITLE = "dani-hil fleet monitor"
    CSS = """
    DataTable { width: 60; }
    """
    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("n", "next_robot", "next robot"),
        Binding("q", "quit", "quit"),
    ]

    def __init__(self, merger: FleetMerger) -> None:
        super().__init__()
        self.merger = merger
        self.selected = 0
        self._shown_grid: OccupancyGrid | None = None
        self._map_view: MapView | None = None
        self._merges = 0

    def compose(self) -> ComposeResult:
        yield Header()
        with Horizontal():
            yield GridView(id="map")
            yield DataTable(id="robots", cursor_type="row")
        yield Footer()

    def on_mount(self) -> None:
        self.sub_title = f"fleet {self.merger.fleet}"
        table = self.query_one(DataTable)
        table.add_columns("robot", "state", "pose (x, y, yaw)", "map", "")
        self.refresh_view()
        self.set_interval(REFRESH_S, self.refresh_view)

    def action_next_robot(self) -> None:
        self.selected += 1
        self.refresh_view()

    def refresh_view(self) -> None:
        grid, robots = self.merger.snapshot()
        try:
            table = self.query_one(DataTable)
        except NoMatches:  # the timer fired while the app is closing: the screen is gone
            return
        table.clear()
        for row in robot_rows(robots):
            table.add_row(*row)
        names = sorted(robots)
        pose = PoseView()
        overlays = Overlays()
        if names:
            view = robots[names[self.selected % len(names)]]
            if view.pose is not None:
                p = view.pose
                pose = PoseView(float(p["x_m"]), float(p["y_m"]), float(p["yaw_rad"]))
            if view.trail:
                overlays = Overlays(trajectory_xy_m=np.array(view.trail, float).reshape(-1, 2))
            goal = view.state.get("goal_xy_m")
            if isinstance(goal, list) and len(goal) == 2:
                overlays = Overlays(overlays.trajectory_xy_m, goal_xy_m=(goal[0], goal[1]))
        if grid is not None and grid is not self._shown_grid:  # a new merge: a new version
            self._shown_grid = grid
            self._merges += 1
            self._map_view = MapView(grid.probability(), grid.resolution_m, grid.origin_xy_m,
                                     self._merges)  # fmt: skip
        self.query_one(GridView).show(self._map_view, pose, overlays)
