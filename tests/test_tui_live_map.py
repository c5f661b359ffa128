"""The monitor's live map: the mission's map update on the monitor's telemetry, fused in a
background thread, saved on request."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from dani_hil.driver import EncoderReading, SonarReading
from dani_hil.mission import Mission, MissionSettings
from dani_hil.protocol.messages import SonarStatus
from dani_hil.robot.config import RobotConfig
from dani_hil.robot.odometry import ORIGIN
from dani_hil.tui.live_map import LiveMap, MapThread

Event = EncoderReading | SonarReading


def encoders(t_s: float, left: int = 0, right: int = 0) -> EncoderReading:
    return EncoderReading(t_s, round(t_s * 1e6), left, right, 0)


def sonar(t_s: float, angle_rad: float, range_m: float, status: SonarStatus) -> SonarReading:
    return SonarReading(t_s, round(t_s * 1e6), angle_rad, range_m, status, 0)


def wall_sweep() -> list[Event]:
    """The robot still at the origin facing +x, a wall 1.5 m ahead: one sweep -20..40 deg."""
    events: list[Event] = [encoders(0.0), encoders(2.0)]
    for k, deg in enumerate(range(-20, 41, 3)):
        a = math.radians(deg)
        events.append(sonar(0.05 * k, a, 1.5 / math.cos(a), SonarStatus.OK))
    return events


def a_drive_past_walls(seed: int = 7) -> list[Event]:
    """Six seconds of a gentle left arc in a 5 x 4 m room: 50 Hz encoder samples, a ping every
    80 ms sweeping -60..60 deg, with range noise, lone outliers, silences and far echoes."""
    rng = np.random.default_rng(seed)
    config = RobotConfig()
    per_tick_m = config.geometry.metres_per_tick_left
    half_b = config.geometry.half_wheelbase_m
    x = y = yaw = 0.0
    left = right = 0
    events: list[Event] = []
    next_ping_s, k = 0.0, 0
    for i in range(301):
        t = 0.02 * i
        if i:
            dl, dr = 6, 7  # ticks per sample: ~0.13 m/s, turning left
            left, right = left + dl, right + dr
            ds = 0.5 * (dl + dr) * per_tick_m
            yaw += (dr - dl) * per_tick_m / (2 * half_b)
            x, y = x + ds * math.cos(yaw), y + ds * math.sin(yaw)
        events.append(encoders(t, left, right))
        while next_ping_s < t:
            angle = math.radians(-60 + 10 * (k % 13))
            heading = yaw + angle
            c, s = math.cos(heading), math.sin(heading)
            walls = [(4.0 - x) / c if c > 1e-9 else math.inf, (-1.0 - x) / c if c < -1e-9
                     else math.inf, (2.0 - y) / s if s > 1e-9 else math.inf,
                     (-2.0 - y) / s if s < -1e-9 else math.inf]  # fmt: skip
            range_m = min(walls) + rng.normal(0.0, 0.02)
            status = SonarStatus.OK
            if range_m > 3.0:
                status = SonarStatus.OUT_OF_RANGE
            roll = rng.random()
            if roll < 0.08:
                range_m = rng.uniform(0.3, 2.5)  # a lone outlier: no neighbour confirms it
            elif roll < 0.14:
                status, range_m = SonarStatus.NO_ECHO, 3.0
            events.append(sonar(next_ping_s, angle, range_m, status))
            next_ping_s += 0.08
            k += 1
    events.sort(key=lambda e: e.device_time_us)
    return events


def fused_both_ways(settings: MissionSettings) -> tuple[Mission, LiveMap]:
    """The same readings through a mission (offline, as its replay feeds it) and a LiveMap,
    fused at the same points (every fifth encoder sample, as control steps would)."""
    config = RobotConfig()
    mission = Mission("mock:empty", settings)
    mission.prepare_offline(config)
    assert mission.grid is not None
    live = LiveMap(config, settings, mission.grid.copy())
    samples = 0
    for event in a_drive_past_walls():
        mission.handle_telemetry(event)
        live.add(event)
        if isinstance(event, EncoderReading):
            samples += 1
            if samples % 5 == 0:
                mission.fuse_covered()
                live.flush()
    return mission, live


def test_the_live_map_is_the_missions_map_for_the_same_readings() -> None:
    settings = MissionSettings.build(goal_xy_m=(3.0, 1.0))
    mission, live = fused_both_ways(settings)
    assert mission.grid is not None
    assert live.grid.origin_xy_m == mission.grid.origin_xy_m
    assert live.grid.log_odds.dtype == mission.grid.log_odds.dtype
    assert np.array_equal(live.grid.log_odds, mission.grid.log_odds)
    assert live.params == mission.sensor_model
    # the readings exercise the echo confirmation: without it the map is another one
    no_confirmation: dict[str, object] = {"echo.confirm_sigmas": None}
    unconfirmed = MissionSettings.build((3.0, 1.0), ORIGIN, **no_confirmation)
    _, other = fused_both_ways(unconfirmed)
    assert not np.array_equal(other.grid.log_odds, live.grid.log_odds)


def test_fusion_marks_the_wall_occupied_and_the_way_free() -> None:
    live = LiveMap(RobotConfig())
    for event in wall_sweep():
        live.add(event)
    assert live.flush() == 20  # the last echo waits for the ping that confirms it
    view = live.view()
    p = view.probability
    res, (ox, oy) = view.resolution_m, view.origin_xy_m

    def at(x: float, y: float) -> float:
        return float(p[math.floor((y - oy) / res), math.floor((x - ox) / res)])

    assert at(1.5, 0.0) > 0.6 and at(0.8, 0.0) < 0.4 and at(-1.0, 0.0) == 0.5
    assert live.view() is view  # unchanged grid: the same snapshot (the widget skips a repaint)


def test_readings_newer_than_the_pose_history_wait() -> None:
    live = LiveMap(RobotConfig())
    for event in (encoders(0.0), encoders(1.0), sonar(0.5, 0.0, 1.0, SonarStatus.OK),
                  sonar(1.5, 0.0, 1.0, SonarStatus.OK)):  # fmt: skip
        live.add(event)
    assert live.flush() == 1  # the second waits for a pose
    live.add(encoders(2.0))
    assert live.flush() == 0  # now covered, but the last echo waits for the ping after it
    live.add(sonar(2.5, 0.0, 1.0, SonarStatus.OK))
    assert live.flush() == 1
    assert live.readings_fused == 2


def test_a_device_clock_that_goes_back_restarts_the_time_base_and_keeps_the_pose() -> None:
    live = LiveMap(RobotConfig())
    for t in (0.0, 0.5, 1.0):
        live.add(encoders(t, round(400 * t), round(400 * t)))
    pose = live.filter.pose
    assert pose.x_m > 0.0
    live.add(encoders(0.1, 0, 0))  # the device restarted: its clock and counters from zero
    live.add(encoders(0.2, 50, 50))
    assert live.filter.pose.x_m > pose.x_m and live.filter.t_s == pytest.approx(0.1)


def test_map_thread_fuses_in_the_background_and_saves(tmp_path) -> None:
    mapper = MapThread(LiveMap(RobotConfig()), period_s=0.02)
    mapper.start()
    try:
        for event in wall_sweep():
            mapper.add(event)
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
