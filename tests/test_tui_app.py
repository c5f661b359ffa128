"""The app over a scripted feed of real protocol messages: keys become intents, state shows."""

from __future__ import annotations

import asyncio

import pytest
from textual import events

from dani_hil.tui.app import create_app
from dani_hil.tui.controller import Arm, Drive, EStop, IntentQueue, Quit, SaveMap, SetGoal
from dani_hil.tui.feed import ScriptedFeed
from dani_hil.tui.grid_view import GridView
from dani_hil.tui.screens import ConnectionBanner, HelpScreen
from tests.tui_script import disconnect_step, fixed_script

SIZE = (140, 42)


async def settle(feed: ScriptedFeed, pilot) -> None:
    assert await asyncio.to_thread(feed.finished_script.wait, 10)
    await pilot.pause(0.05)


async def wait_for(predicate, pilot, timeout_s: float = 5.0) -> None:
    for _ in range(int(timeout_s / 0.02)):
        if predicate():
            return
        await pilot.pause(0.02)
    raise AssertionError("condition not reached")


def banner_text(app) -> str:
    return str(app.main_screen.query_one(ConnectionBanner).render())


async def test_keys_become_intents_and_q_quits() -> None:
    feed = ScriptedFeed(fixed_script(), time_scale=0)
    app = create_app(feed, stale_after_s=None)
    async with app.run_test(size=SIZE) as pilot:
        await settle(feed, pilot)
        await pilot.press("space")
        assert "E-STOP" in banner_text(app)  # at once, before any STATUS confirms it
        await pilot.press("a", "3", "up", "left", "D", "s")
        await wait_for(lambda: len(feed.intents) >= 6, pilot)
        assert feed.intents == [
            EStop(),
            Arm(),
            Drive(0.6, 0.0),
            Drive(0.0, 0.6),
            Drive(0.0, -0.6),
            SaveMap(),
        ]
        assert "E-STOP" not in banner_text(app)
        await pilot.press("q")
        await wait_for(lambda: app.return_code is not None, pilot)
    assert app.return_code == 0
    assert feed.intents[-1] == Quit()


async def test_mission_mode_ignores_teleop_and_monitor_greys_go() -> None:
    feed = ScriptedFeed(fixed_script(), time_scale=0, mode="mission")
    app = create_app(feed, mode="mission", stale_after_s=None)
    async with app.run_test(size=SIZE) as pilot:
        await settle(feed, pilot)
        await pilot.press("up", "g")
        await wait_for(lambda: len(feed.intents) >= 1, pilot)
        assert [type(i).__name__ for i in feed.intents] == ["GoPause"]


async def test_disconnect_shows_and_the_screen_keeps_working() -> None:
    feed = ScriptedFeed([*fixed_script(), disconnect_step(2.0)], time_scale=0)
    app = create_app(feed, stale_after_s=None)
    async with app.run_test(size=SIZE) as pilot:
        await settle(feed, pilot)
        banner = app.main_screen.query_one(ConnectionBanner)
        assert "DISCONNECTED" in banner_text(app) and "retry 2" in banner_text(app)
        assert banner.has_class("-alert")
        await pilot.press("question_mark")
        assert isinstance(app.screen, HelpScreen)
        await pilot.press("escape")
        assert not isinstance(app.screen, HelpScreen)
        await pilot.press("space")
        await wait_for(lambda: EStop() in feed.intents, pilot)


async def test_a_silent_controller_is_flagged_not_frozen() -> None:
    class Silent:
        def __init__(self) -> None:
            self.queue = IntentQueue()

        def submit(self, intent) -> None:
            self.queue.put(intent)

        def run(self, sink) -> None:
            while not isinstance(self.queue.get(5.0), Quit):
                pass

    app = create_app(Silent(), stale_after_s=0.3)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(lambda: "controller silent" in banner_text(app), pilot)
        await pilot.press("q")
    assert app.return_code == 0


async def test_click_sets_the_goal_in_world_coordinates() -> None:
    feed = ScriptedFeed(fixed_script(), time_scale=0)
    app = create_app(feed, stale_after_s=None)
    async with app.run_test(size=SIZE) as pilot:
        await settle(feed, pilot)
        grid = app.main_screen.query_one(GridView)
        view = grid.viewport()
        col, row = 10, 5
        await pilot.click(GridView, offset=(col + 1, row + 1))  # +1: the border
        await wait_for(lambda: any(isinstance(i, SetGoal) for i in feed.intents), pilot)
        goal = next(i for i in feed.intents if isinstance(i, SetGoal))
        assert (goal.x_m, goal.y_m) == pytest.approx(view.cell_to_world(col, row, 0.1))


async def test_zoom_pan_follow_and_mode_keys() -> None:
    feed = ScriptedFeed(fixed_script(), time_scale=0)
    app = create_app(feed, stale_after_s=None)
    async with app.run_test(size=SIZE) as pilot:
        await settle(feed, pilot)
        grid = app.main_screen.query_one(GridView)
        scale, centre, frames = grid.scale, grid.centre_xy_m, grid.frames_rendered
        await pilot.press("plus")
        assert grid.scale > scale
        await pilot.press("minus", "minus")
        assert grid.scale < scale
        zoomed = grid.scale
        grid.post_message(events.MouseScrollUp(grid, 5, 5, 0, -1, 0, False, False, False))
        await pilot.pause(0.05)
        assert grid.scale > zoomed
        grid.post_message(events.MouseScrollDown(grid, 5, 5, 0, 1, 0, False, False, False))
        await pilot.pause(0.05)
        assert grid.scale == zoomed
        await pilot.press("l")
        assert grid.centre_xy_m[0] > centre[0]
        await pilot.press("c")
        assert grid.centre_xy_m == (grid.pose.x_m, grid.pose.y_m)
        await pilot.press("m")
        assert grid.mode.value == "shade"
        await pilot.pause(0.05)
        assert grid.frames_rendered > frames
        before = grid.frames_rendered
        await pilot.pause(0.2)  # nothing changed: no re-render
        assert grid.frames_rendered == before
