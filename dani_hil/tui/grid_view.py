"""The occupancy grid widget: half-block rendering, overlays, zoom, pan, follow, click-for-goal.

Rows are rendered in bulk by grid_render and cached; they are rebuilt only when the map
version, the pose, the overlays, the viewport or the widget size change.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from textual import events
from textual.binding import Binding, BindingType
from textual.message import Message
from textual.strip import Strip
from textual.widget import Widget

from dani_hil.tui.grid_render import (
    UNKNOWN_BAND,
    ClassArray,
    ColourMode,
    RowRenderer,
    Viewport,
    classify,
    render_grid,
)
from dani_hil.tui.model import MapView, Overlays, PoseView

ZOOM_LEVELS = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0)  # pixels per grid cell
FIT_MARGIN_CELLS = 5


class GridView(Widget, can_focus=True):
    """Shows a MapView with the robot and overlays; posts GoalSelected when a cell is clicked."""

    DEFAULT_CSS = """
    GridView {
        width: 1fr;
        height: 1fr;
        min-height: 4;
        background: #161616;
    }
    """

    BINDINGS: ClassVar[list[BindingType]] = [
        Binding("plus,equals_sign", "zoom(1)", "Zoom in", show=False),
        Binding("minus", "zoom(-1)", "Zoom out", show=False),
        Binding("h,shift+left", "pan(-1, 0)", "Pan left", show=False),
        Binding("l,shift+right", "pan(1, 0)", "Pan right", show=False),
        Binding("k,shift+up", "pan(0, 1)", "Pan up", show=False),
        Binding("j,shift+down", "pan(0, -1)", "Pan down", show=False),
        Binding("f", "toggle_follow", "Follow", show=False),
        Binding("m", "toggle_mode", "Colours", show=False),
    ]

    class GoalSelected(Message):
        """The user clicked a point of the map: set it as the goal."""

        def __init__(self, x_m: float, y_m: float) -> None:
            super().__init__()
            self.x_m = x_m
            self.y_m = y_m

    def __init__(self, *, name: str | None = None, id: str | None = None) -> None:
        super().__init__(name=name, id=id)
        self.renderer = RowRenderer()
        self.map: MapView | None = None
        self.pose = PoseView()
        self.overlays = Overlays()
        self.mode = ColourMode.CLASSES
        self.zoom_index = ZOOM_LEVELS.index(1.0)
        self.centre_xy_m: tuple[float, float] = (0.0, 0.0)
        self.follow = False
        self._placed = False  # centred and zoomed on the first map yet?
        self._cell_classes_cache: ClassArray | None = None
        self._cell_classes_key: tuple[int, int, ColourMode] | None = None
        self._strips: list[Strip] = []
        self._shown_key: tuple[object, ...] | None = None
        self._dirty = True
        self.frames_rendered = 0

    # -- inputs -------------------------------------------------------------------------------

    def show(self, grid: MapView | None, pose: PoseView, overlays: Overlays) -> None:
        """Take a new snapshot; repaints only if something visible changed."""
        self.map, self.pose, self.overlays = grid, pose, overlays
        if grid is not None and not self._placed and self.size.width > 0:
            self.fit_map()
        if self.follow and pose.known:
            self.centre_xy_m = (pose.x_m, pose.y_m)
        key = self._key()
        if key != self._shown_key:
            self._shown_key = key
            self.invalidate()

    @property
    def scale(self) -> float:
        return ZOOM_LEVELS[self.zoom_index]

    def viewport(self) -> Viewport:
        return Viewport(self.centre_xy_m, self.scale, self.size.width, self.size.height)

    def fit_map(self) -> None:
        """Centre on the known part of the map (all of it if nothing is known yet) and pick the
        largest zoom at which it fits: a live map is padded far beyond what was seen."""
        if self.map is None:
            return
        rows, cols = self.map.shape
        known = np.abs(np.nan_to_num(self.map.probability, nan=0.5) - 0.5) > UNKNOWN_BAND
        r_any, c_any = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
        if len(r_any):
            margin = FIT_MARGIN_CELLS
            r0, r1 = max(int(r_any[0]) - margin, 0), min(int(r_any[-1]) + 1 + margin, rows)
            c0, c1 = max(int(c_any[0]) - margin, 0), min(int(c_any[-1]) + 1 + margin, cols)
        else:
            r0, r1, c0, c1 = 0, rows, 0, cols
        ox, oy = self.map.origin_xy_m
        res = self.map.resolution_m
        self.centre_xy_m = (ox + (c0 + c1) * res / 2, oy + (r0 + r1) * res / 2)
        width, height = max(self.size.width, 1), max(self.size.height, 1)
        fits = [
            i
            for i, s in enumerate(ZOOM_LEVELS)
            if (c1 - c0) * s <= width and (r1 - r0) * s <= 2 * height
        ]
        self.zoom_index = fits[-1] if fits else 0
        self._placed = True
        self.invalidate()

    def centre_on_robot(self) -> None:
        if self.pose.known:
            self.centre_xy_m = (self.pose.x_m, self.pose.y_m)
            self.invalidate()

    # -- actions ------------------------------------------------------------------------------

    def action_zoom(self, step: int) -> None:
        self.zoom_index = min(max(self.zoom_index + step, 0), len(ZOOM_LEVELS) - 1)
        self.invalidate()

    def action_pan(self, dx: int, dy: int) -> None:
        """Move the view by a quarter of its size; panning ends follow mode."""
        res = self.map.resolution_m if self.map is not None else 0.1
        pixel_m = res / self.scale
        step_x = max(self.size.width, 4) / 4 * pixel_m
        step_y = max(2 * self.size.height, 4) / 4 * pixel_m
        x, y = self.centre_xy_m
        self.centre_xy_m = (x + dx * step_x, y + dy * step_y)
        self.follow = False
        self.invalidate()

    def action_toggle_follow(self) -> None:
        self.follow = not self.follow
        if self.follow:
            self.centre_on_robot()
        self.notify(f"follow robot {'on' if self.follow else 'off'}", timeout=2)

    def action_toggle_mode(self) -> None:
        self.mode = ColourMode.SHADE if self.mode is ColourMode.CLASSES else ColourMode.CLASSES
        self.invalidate()

    # -- mouse --------------------------------------------------------------------------------

    def on_mouse_scroll_up(self, event: events.MouseScrollUp) -> None:
        event.stop()
        self.action_zoom(1)

    def on_mouse_scroll_down(self, event: events.MouseScrollDown) -> None:
        event.stop()
        self.action_zoom(-1)

    def on_click(self, event: events.Click) -> None:
        offset = event.get_content_offset(self)
        if offset is None:
            return
        event.stop()
        res = self.map.resolution_m if self.map is not None else 0.1
        x_m, y_m = self.viewport().cell_to_world(offset.x, offset.y, res)
        self.post_message(self.GoalSelected(x_m, y_m))

    # -- rendering ----------------------------------------------------------------------------

    def on_resize(self, event: events.Resize) -> None:
        if self.map is not None and not self._placed:
            self.fit_map()
        self.invalidate()

    def _key(self) -> tuple[object, ...]:
        m = self.map
        map_key = None if m is None else (id(m.probability), m.version)
        return (map_key, self.pose, id(self.overlays), self.mode, self.viewport())

    def _cell_classes(self) -> ClassArray | None:
        if self.map is None:
            return None
        key = (id(self.map.probability), self.map.version, self.mode)
        if key != self._cell_classes_key:
            self._cell_classes_cache = classify(self.map.probability, self.mode)
            self._cell_classes_key = key
        return self._cell_classes_cache

    def invalidate(self) -> None:
        """Something visible changed: rebuild the rows at the next paint."""
        self._dirty = True
        self.refresh()

    def rendered_strips(self) -> list[Strip]:
        """All rows for the current state, rebuilt only if the state or the size changed."""
        if self._dirty:  # (reading self.size per line would cost more than the rendering)
            self._strips = render_grid(
                self.renderer,
                self._cell_classes(),
                self.map,
                self.viewport(),
                self.pose,
                self.overlays,
            )
            self._dirty = False
            self.frames_rendered += 1
        return self._strips

    def render_line(self, y: int) -> Strip:
        strips = self.rendered_strips()
        if 0 <= y < len(strips):
            return strips[y]
        return Strip.blank(self.size.width)

    @property
    def zoom_label(self) -> str:
        s = self.scale
        return f"x{s:g}" if s >= 1 else f"1/{math.floor(1 / s)}"
