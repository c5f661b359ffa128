"""`dani-hil fleet monitor`: the app over a merger fed with real payloads."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from textual.widgets import DataTable

from dani_hil.fleet import keys
from dani_hil.fleet.codec import MapSnapshot, encode_json, encode_snapshot
from dani_hil.fleet.merger import FleetMerger
from dani_hil.fleet.monitor import FleetMonitor, robot_rows
from dani_hil.fleet.zsession import open_session
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.tui.grid_view import GridView

pytest.importorskip("zenoh")


def test_monitor_shows_the_merged_map_and_every_robot() -> None:
    session = open_session(["tcp/127.0.0.1:0"], [])
    merger = FleetMerger(session, "f")
    try:
        for i, name in enumerate(("r1", "r2")):
            grid = OccupancyGrid(np.full((10, 10), 1.5, np.float32), 0.1, (i * 1.0, 0.0))
            merger.handle(name, keys.MAP_DELTA, encode_snapshot(MapSnapshot(0, 1.0, grid)))
            pose = {"t_s": 1.0, "x_m": 0.5 + i, "y_m": 0.5, "yaw_rad": 0.0}
            merger.handle(name, keys.POSE, encode_json(pose))
            merger.handle(name, keys.STATE, encode_json({"state": "navigating"}))
        merger.flush()
        merger.robots["r2"].stale = True
        rows = robot_rows(merger.robots)
        assert rows == [("r1", "navigating", "0.50, 0.50, 0 deg", "0", "ok"),
                        ("r2", "navigating", "1.50, 0.50, 0 deg", "0", "STALE")]  # fmt: skip
        merged, _ = merger.snapshot()
        assert merged is not None and merged.shape == (10, 20)

        async def drive() -> None:
            app = FleetMonitor(merger)
            async with app.run_test(size=(120, 30)) as pilot:
                await pilot.pause()
                assert app.query_one(DataTable).row_count == 2
                view = app.query_one(GridView)
                assert view.map is not None and view.map.shape == (10, 20)
                assert view.pose.x_m == pytest.approx(0.5)
                await pilot.press("n")
                assert app.query_one(GridView).pose.x_m == pytest.approx(1.5)

        asyncio.run(drive())
    finally:
        merger.close()
        session.close()
