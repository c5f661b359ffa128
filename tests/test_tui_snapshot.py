"""Snapshot of the main screen at a fixed size over a fixed scripted state (stable by design:
the feed applies all steps at once, the staleness check is off, no clock is on screen)."""

from __future__ import annotations

import asyncio
import contextlib
import math
import queue
import time

from dani_hil.driver import EncoderReading, FrameReceived, SonarReading, open_robot
from dani_hil.protocol.messages import ParamId, Sonar, SonarStatus, Status, StatusFlag
from dani_hil.robot.config import RobotConfig
from dani_hil.tui.app import create_app
from dani_hil.tui.feed import FeedStep, ScriptedFeed
from dani_hil.tui.live_map import LiveMap
from dani_hil.tui.model import LinkView, LinkViewState, LogLine, PoseView
from dani_hil.tui.monitor import config_for
from tests.tui_script import fixed_script

MOCK_URL = "mock:paper-1?seed=1&rtf=10"


def test_main_screen_snapshot(snap_compare) -> None:
    feed = ScriptedFeed(fixed_script(), time_scale=0)
    app = create_app(feed, stale_after_s=None)

    async def until_fed(pilot) -> None:
        assert await asyncio.to_thread(feed.finished_script.wait, 10)
        await pilot.pause(0.1)

    assert snap_compare(app, terminal_size=(140, 42), run_before=until_fed)


def one_sweep_from_the_seeded_mock() -> tuple[list[Sonar], RobotConfig]:
    """One reading per servo angle from the seeded mock standing still, sonar noise off: the
    same every run (the sweep is pure geometry then), unlike anything timed by the host."""
    with open_robot(MOCK_URL, connect_timeout_s=20.0) as robot:
        robot.set_param(ParamId.SONAR_NOISE_ENABLED, 0)
        frames = robot.events(types=[FrameReceived])
        seen: dict[int, list[Sonar]] = {}
        deadline = time.monotonic() + 20.0
        # Three readings per angle: the last of each was surely taken after the param change.
        while time.monotonic() < deadline and (len(seen) < 61 or min(map(len, seen.values())) < 3):
            with contextlib.suppress(queue.Empty):
                message = frames.get(timeout=0.5).message
                if isinstance(message, Sonar):
                    seen.setdefault(message.servo_angle_cdeg, []).append(message)
        config = config_for(robot)
    assert len(seen) == 61, sorted(seen)
    return [readings[-1] for _, readings in sorted(seen.items())], config


def test_main_screen_snapshot_on_the_seeded_mock(snap_compare) -> None:
    sweep, config = one_sweep_from_the_seeded_mock()
    live = LiveMap(config)
    live.add(EncoderReading(0.0, 0, 0, 0, 0))
    live.add(EncoderReading(1.0, 1_000_000, 0, 0, 0))
    for k, reading in enumerate(sweep):
        angle_rad = math.radians(reading.servo_angle_cdeg / 100)
        status = SonarStatus(reading.status)
        live.add(SonarReading(0.5, 500_000 + k, angle_rad, reading.range_mm / 1000, status, k))
    fused = live.flush()
    assert fused == len(sweep) - 1  # the last echo waits for the ping that confirms it
    beam = next(r for r in sweep if r.servo_angle_cdeg == 3000)
    # Timed figures (link rates, RTT, battery) are fixed: only the sweep comes from the mock.
    script = [
        FeedStep(0.0, PoseView(0.0, 0.0, 0.0)),
        FeedStep(0.0, live.view()),
        FeedStep(0.0, Status(device_time_us=0, battery_mv=12_600, flags=int(StatusFlag.ARMED))),
        FeedStep(0.0, beam),
        FeedStep(
            0.0,
            LinkView(
                LinkViewState.CONNECTED,
                port=MOCK_URL,
                frames_per_s=128.0,
                rtt_s=0.0005,
                time_offset_s=0.0,
                last_heard_s=0.0,
            ),
        ),
        FeedStep(0.0, LogLine(0.0, "info", f"{fused} readings of one sweep fused")),
    ]
    feed = ScriptedFeed(script, time_scale=0)
    app = create_app(feed, stale_after_s=None)

    async def until_fed(pilot) -> None:
        assert await asyncio.to_thread(feed.finished_script.wait, 10)
        await pilot.pause(0.1)

    assert snap_compare(app, terminal_size=(120, 36), run_before=until_fed)
