"""Snapshot of the main screen at a fixed size over a fixed scripted state (stable by design:
the feed applies all steps at once, the staleness check is off, no clock is on screen)."""

from __future__ import annotations

import asyncio

from dani_hil.tui.app import create_app
from dani_hil.tui.feed import ScriptedFeed
from tests.tui_script import fixed_script


def test_main_screen_snapshot(snap_compare) -> None:
    feed = ScriptedFeed(fixed_script(), time_scale=0)
    app = create_app(feed, stale_after_s=None)

    async def until_fed(pilot) -> None:
        assert await asyncio.to_thread(feed.finished_script.wait, 10)
        await pilot.pause(0.1)

    assert snap_compare(app, terminal_size=(140, 42), run_before=until_fed)
