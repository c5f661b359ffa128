"""The monitor screen against the mock device over a real pty: keys reach the device."""

from __future__ import annotations

import asyncio
import time

import pytest

from dani_hil.driver import open_robot
from dani_hil.protocol.messages import ParamId, StatusFlag
from dani_hil.tui.app import create_app
from dani_hil.tui.model import LinkViewState
from dani_hil.tui.monitor import MonitorController
from dani_hil.tui.screens import ConnectionBanner, HelpScreen

MOCK_URL = "mock:paper-1?seed=1&rtf=1"
SIZE = (140, 42)


async def wait_for(predicate, pilot, timeout_s: float = 8.0, what: str = "condition") -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        await pilot.pause(0.02)
    raise AssertionError(f"{what} not reached in {timeout_s} s; log:\n{log_text(pilot.app)}")


def log_text(app) -> str:
    return "\n".join(line.text for line in app.log_lines)


def flags(robot) -> StatusFlag:
    status = robot.state.status
    return StatusFlag(0) if status is None else status.flags


def ticks(robot) -> tuple[int, int]:
    enc = robot.state.encoders
    return (enc.left_ticks, enc.right_ticks) if enc is not None else (0, 0)


async def hold(pilot, key: str, predicate, timeout_s: float = 8.0, what: str = "") -> None:
    """Press ``key`` every 0.1 s, as a terminal repeats a held key, until ``predicate``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        await pilot.press(key)
        await pilot.pause(0.1)
        if predicate():
            return
    raise AssertionError(f"{what} not reached holding {key}; log:\n{log_text(pilot.app)}")


async def stands_still(robot, timeout_s: float = 4.0) -> bool:
    """True once two encoder samples 0.25 s apart agree."""
    deadline = time.monotonic() + timeout_s
    before = ticks(robot)
    while time.monotonic() < deadline:
        await asyncio.sleep(0.25)
        now = ticks(robot)
        if now == before:
            return True
        before = now
    return False


@pytest.fixture
def robot():
    r = open_robot(MOCK_URL, connect_timeout_s=20.0)
    try:
        # This machine is shared by many processes: a 250 ms scheduling stall of the host's
        # heartbeat thread would trip the failsafe mid-test. The failsafe itself is the mock's
        # and the driver's tests' subject; here it only needs to stay out of the way.
        r.set_param(ParamId.FAILSAFE_TIMEOUT_MS, 2000)
        yield r
    finally:
        r.close()


async def test_keys_reach_the_device_and_q_stops_the_robot(robot, tmp_path) -> None:
    controller = MonitorController(robot, out_dir=tmp_path, port_label=MOCK_URL)
    app = create_app(controller)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(lambda: app.model.device.have_status, pilot, what="first STATUS")
        assert app.model.link.state is LinkViewState.CONNECTED

        await pilot.press("space")
        await wait_for(lambda: StatusFlag.ESTOP in flags(robot), pilot, what="device e-stop")
        await wait_for(lambda: app.model.device.estop, pilot, what="E-STOP on screen")
        assert "E-STOP" in str(app.main_screen.query_one(ConnectionBanner).render())

        await pilot.press("a")
        await wait_for(
            lambda: StatusFlag.ARMED in flags(robot) and StatusFlag.ESTOP not in flags(robot),
            pilot,
            what="re-armed",
        )

        start = ticks(robot)
        await hold(
            pilot,
            "up",
            lambda: all(b > a + 20 for a, b in zip(start, ticks(robot), strict=True)),
            what="wheels turning forward",
        )
        assert any(
            left > 0 and left == pytest.approx(right) for left, right in controller.commands_sent
        )

        start = ticks(robot)
        await hold(
            pilot,
            "right",
            lambda: ticks(robot)[0] > start[0] + 20 and ticks(robot)[1] < start[1] - 20,
            what="wheels turning right on the spot",
        )
        assert any(left > 0 > right for left, right in controller.commands_sent)

        await pilot.press("s")
        await wait_for(lambda: (tmp_path / "map.png").exists(), pilot, what="map saved")
        assert {p.name for p in tmp_path.iterdir()} >= {"map.yaml", "map.pgm", "map.npz"}

        await pilot.press("up")
        await pilot.press("q")
        await wait_for(lambda: app.return_code is not None, pilot, what="exit")
    assert app.return_code == 0
    assert app.model.map is not None  # the live map was built
    # Stopped: zero wheel speeds and STOP went out without error, and the encoders come to
    # rest (the mock's wheels decelerate). (The mock's MOVING flag can stay set after the
    # failsafe latches once the heartbeat ends, so it is not used here.)
    assert (controller.state.device.left_cmd_rad_s, controller.state.device.right_cmd_rad_s) == (
        0.0,
        0.0,
    )
    assert "stopping:" not in log_text(app)
    assert await stands_still(robot), "the wheels kept turning after q"


async def test_teleop_stops_by_itself_when_the_key_is_released(robot) -> None:
    controller = MonitorController(robot, live_map=False)
    app = create_app(controller)
    async with app.run_test(size=SIZE) as pilot:
        await wait_for(lambda: app.model.device.have_status, pilot, what="first STATUS")
        assert "telemetry only" in app.model.mission.note
        await pilot.press("a")
        await wait_for(lambda: StatusFlag.ARMED in flags(robot), pilot, what="armed")
        await pilot.press("up")  # one press, no repeat: the command lapses by itself
        await wait_for(
            lambda: len(controller.commands_sent) >= 2,
            pilot,
            timeout_s=5.0,
            what="drive then deadman stop",
        )
        (left, right), last = controller.commands_sent[0], controller.commands_sent[-1]
        assert left > 0 and right > 0 and last == (0.0, 0.0)
        assert await stands_still(robot), "the wheels kept turning after the deadman stop"
        await pilot.press("q")
    assert app.return_code == 0


async def test_unplug_shows_disconnected_keeps_working_and_recovers() -> None:
    url = "mock:paper-1?seed=1&rtf=1&disconnect_after=3&reconnect_delay=1.5"
    robot = open_robot(url, connect_timeout_s=20.0)
    try:
        controller = MonitorController(robot, live_map=False, port_label=url)
        app = create_app(controller)
        async with app.run_test(size=SIZE) as pilot:
            banner = app.main_screen.query_one(ConnectionBanner)
            await wait_for(
                lambda: app.model.link.state is LinkViewState.DISCONNECTED,
                pilot,
                timeout_s=10.0,
                what="DISCONNECTED",
            )
            text = str(banner.render())
            assert "DISCONNECTED" in text and "reconnecting" in text and banner.has_class("-alert")
            await pilot.press("space")  # refused locally (no link), logged, never blocks
            await pilot.press("question_mark")
            assert isinstance(app.screen, HelpScreen)
            await pilot.press("escape")
            await wait_for(
                lambda: app.model.link.state is LinkViewState.CONNECTED,
                pilot,
                timeout_s=10.0,
                what="reconnected",
            )
            assert "reconnect" in app.model.link.detail
            assert any("EStop" in line.text for line in app.log_lines), log_text(app)
            # The e-stop pressed while unplugged is delivered once the link is back.
            await wait_for(lambda: StatusFlag.ESTOP in flags(robot), pilot, what="owed e-stop")
            await pilot.press("q")
        assert app.return_code == 0
    finally:
        robot.close()
