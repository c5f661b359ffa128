"""The monitor's live map: sonar + pose history fused in a background thread, saved on request."""

from __future__ import annotations

import math
import threading

import numpy as np

from dani_hil.robot.config import RobotConfig
from dani_hil.tui.live_map import LiveMap, MapThread


def feed_wall_sweep(target) -> None:
    """The robot still at the origin facing +x, a wall 1.5 m ahead: one sweep -20..40 deg."""
    target.add_pose(0.0, 0.0, 0.0, 0.0)
    target.add_pose(2.0, 0.0, 0.0, 0.0)
    for k, deg in enumerate(range(-20, 41, 3)):
        a = math.radians(deg)
        target.add_sonar(0.05 * k, a, 1.5 / math.cos(a), False)


def test_fusion_marks_the_wall_occupied_and_the_way_free() -> None:
    live = LiveMap(RobotConfig())
    feed_wall_sweep(live)
    assert live.flush() == 21
    view = live.view()
    p = view.probability
    res, (ox, oy) = view.resolution_m, view.origin_xy_m

    def at(x: float, y: float) -> float:
        return float(p[math.floor((y - oy) / res), math.floor((x - ox) / res)])

    assert at(1.5, 0.0) > 0.6 and at(0.8, 0.0) < 0.4 and at(-1.0, 0.0) == 0.5
    assert live.view() is view  # unchanged grid: the same snapshot (the widget skips a repaint)


def test_readings_newer_than_the_pose_history_wait() -> None:
    live = LiveMap(RobotConfig())
    live.add_pose(0.0, 0.0, 0.0, 0.0)
    live.add_pose(1.0, 0.0, 0.0, 0.0)
    live.add_sonar(0.5, 0.0, 1.0, False)
    live.add_sonar(1.5, 0.0, 1.0, False)  # no pose yet at 1.5 s
    assert live.flush() == 1
    live.add_pose(2.0, 0.0, 0.0, 0.0)
    assert live.flush() == 1


def test_map_thread_fuses_in_the_background_and_saves(tmp_path) -> None:
    mapper = MapThread(LiveMap(RobotConfig()), period_s=0.02)
    mapper.start()
    try:
        feed_wall_sweep(mapper)
        done = threading.Event()
        reports: list[str] = []

        def on_done(text: str) -> None:
            reports.append(text)
            done.set()

        mapper.request_save(tmp_path, np.array([[0.0, 0.0], [0.5, 0.0]]), on_done)
        assert done.wait(20.0)
        assert reports[0].startswith("saved") and (tmp_path / "map.png").exists()
        assert {"map.yaml", "map.pgm", "map.npz"} <= {p.name for p in tmp_path.iterdir()}
        view = mapper.view()
        assert view is not None and (view.probability > 0.6).any()
        assert mapper.errors == 0
    finally:
        mapper.stop()
