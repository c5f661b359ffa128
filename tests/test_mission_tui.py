"""The mission inside the TUI: the real app (textual's run_test) over a Mission on the mock, and
`dani-hil run` in a real terminal (a pty), ended by q or by SIGTERM."""

from __future__ import annotations

import asyncio
import json
import signal
from pathlib import Path

import pytest

from dani_hil.cli.run_tui import MissionController
from dani_hil.mission import ExitReason, Mission, MissionSettings, MissionState
from dani_hil.robot.odometry import Pose2D
from dani_hil.tui.app import create_app
from tests.terminal import Terminal

SIZE = (140, 42)


async def test_the_tui_shows_the_mission_and_q_stops_the_motors() -> None:
    settings = MissionSettings.build(
        goal_xy_m=(5.5, 2.0), start_pose=Pose2D(0.5, 2.0, 0.0), max_time_s=60.0,
        wait_on_estop=True,
    )  # fmt: skip
    mission = Mission("mock:paper-1?rtf=10", settings)
    controller = MissionController(mission)
    app = create_app(controller, mode="mission", stale_after_s=None)
    async with app.run_test(size=SIZE) as pilot:
        for _ in range(1500):  # until it drives (connect + static sweep: a few seconds)
            progress = mission.progress()
            if progress is not None and progress.state is MissionState.NAVIGATING:
                break
            await pilot.pause(0.02)
        else:
            raise AssertionError("the mission never started driving")
        for _ in range(500):
            if app.model.map is not None and app.model.mission.mode == "mission":
                break
            await pilot.pause(0.02)
        assert app.model.map is not None and app.model.pose.known
        assert app.model.mission.state in ("navigating", "paused")
        await pilot.press("q")
        for _ in range(500):
            if app.return_code is not None:
                break
            await pilot.pause(0.02)
    assert app.return_code == 0
    result = await asyncio.to_thread(lambda: controller.result)
    assert result is not None
    assert result.exit_reason == ExitReason.INTERRUPTED and result.motors_stopped


@pytest.mark.parametrize(("how", "code"), [("q", 1), ("SIGTERM", 130)])
def test_run_in_a_terminal_stops_the_motors_writes_the_files_and_prints_the_summary(
    tmp_path: Path, how: str, code: int
) -> None:
    """q is the user leaving (the goal not reached: 1); SIGTERM is an interruption (130). Either
    way the motors stop, the files are written and the summary is printed when the TUI closes."""
    with Terminal("run", "--port", "mock:paper-1?seed=1&rtf=5", "--out", tmp_path) as term:
        assert term.read_until(b"navigating", 60.0), term.seen[-2000:]
        if how == "q":
            term.type(b"q")
        else:
            term.proc.send_signal(signal.SIGTERM)
        assert term.wait(30.0) == code, term.seen[-2000:]
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["exit_reason"] == "interrupted" and summary["reached_goal"] is False
    assert json.dumps(summary).encode() in term.seen  # printed once the screen is gone
    assert (tmp_path / "map.pgm").exists() and (tmp_path / "trajectory.csv").exists()
