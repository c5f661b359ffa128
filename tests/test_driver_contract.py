"""The Robot API against the real mock device: over a pty, and over the same pty behind socat
(pty <-> TCP) through socket://. Same tests, both transports; over the pty against both
firmwares (the C core in the loop and its Python specification)."""

from __future__ import annotations

import itertools
import math
import statistics
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from dani_hil.driver import (
    CommandRefused,
    Connected,
    ConnectionState,
    DeviceHeartbeat,
    EncoderReading,
    FrameReceived,
    ListenerError,
    RawBytes,
    Robot,
    SonarReading,
    StatusReport,
    TruthPoseReport,
    open_robot,
)
from dani_hil.errors import DeviceNack, LinkError, LocalError
from dani_hil.protocol import Decoder, Frame
from dani_hil.protocol.messages import ErrorCode, ParamId, StatusFlag
from dani_hil.transport.mock import MockEndpoint
from tests.net_bridges import socat_bridge

# rtf 5: quick, yet the 250 ms device failsafe is still 50 ms of real time.
MOCK_URL = "mock:paper-1?seed=1&rtf=5"


def wait_for(predicate: Callable[[], Any], timeout_s: float = 5.0, what: str = "") -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.005)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what or predicate}")


@pytest.fixture(
    scope="module",
    params=[("pty", "c"), ("pty", "python"), ("socat", "c")],
    ids=["pty-c", "pty-python", "socat-c"],
)
def robot(request: pytest.FixtureRequest) -> Iterator[Robot]:
    transport, firmware = request.param
    url = f"{MOCK_URL}&firmware={firmware}"
    if transport == "pty":
        with open_robot(url) as r:
            yield r
        return
    mock = MockEndpoint(url)
    try:
        with socat_bridge(mock.link_path) as url, open_bridged(url) as r:
            yield r
    finally:
        mock.close()


def open_bridged(url: str) -> Robot:
    """``open_robot`` through the bridge, tried three times: on a fresh machine CI once saw
    the first connection to a just-listening socat refused (the tests are about the driver
    over a TCP bridge, not about socat's start-up)."""
    for attempt in range(3):
        try:
            return open_robot(url)
        except LinkError:
            if attempt == 2:
                raise
            time.sleep(0.5)
    raise AssertionError("unreachable")


class Collector:
    """A listener that keeps every event (thread-safe enough: list.append)."""

    def __init__(self) -> None:
        self.events: list[Any] = []

    def __call__(self, event: Any) -> None:
        self.events.append(event)

    def of(self, kind: type) -> list[Any]:
        return [e for e in self.events if isinstance(e, kind)]


@pytest.fixture(scope="module")
def rtf() -> float:
    """The rtf the robot fixture's mock runs at (a module with another fixture overrides it)."""
    return 5.0


@pytest.fixture
def events(robot: Robot) -> Iterator[Collector]:
    collector = Collector()
    unsubscribe = robot.subscribe(collector)
    yield collector
    unsubscribe()


def test_handshake_gives_device_info_and_geometry(robot: Robot, rtf: float) -> None:
    info = robot.info
    assert info is not None
    assert info.device_name.startswith("DaNI")
    assert info.rtf == pytest.approx(rtf)
    assert info.wheel_radius_left_m == pytest.approx(0.116)
    assert info.half_wheelbase_m == pytest.approx(0.1778)
    assert robot.geometry.wheel_radius_right_m == pytest.approx(0.116)
    # The default speed limit is the device's MAX_WHEEL_SPEED_MRAD_S parameter.
    assert robot.geometry.max_wheel_speed_rad_s == pytest.approx(
        robot.get_param(ParamId.MAX_WHEEL_SPEED_MRAD_S) / 1000
    )
    assert robot.connection is ConnectionState.LINKED


def test_telemetry_carries_host_time_of_the_reading(
    robot: Robot, events: Collector, rtf: float
) -> None:
    wait_for(lambda: events.of(SonarReading) and events.of(StatusReport), 5, "sonar and status")
    wait_for(lambda: len(events.of(EncoderReading)) >= 3, 5, "three encoder readings")
    best_rtt_s = robot.health().link.sync_rtt_best_s
    assert best_rtt_s is not None
    for kind in (EncoderReading, SonarReading, StatusReport, TruthPoseReport):
        event = events.of(kind)[-1]
        # Stamped through the time sync: in the recent past, not in the future by more than
        # the sync's own uncertainty (half the best round trip; large on a loaded machine).
        assert -(best_rtt_s / 2 + 0.002) < time.monotonic() - event.t_s < 1.0, kind
    encoders = events.of(EncoderReading)
    times = [e.t_s for e in encoders]
    assert times == sorted(times)
    # ENCODERS at 50 Hz device time = 250 Hz real at rtf 5: spacing ~4 ms. (The median: the
    # mock pauses its clock when starved, and the sync then corrects the mapping by a step.)
    # On a starved machine the mock's real rate falls below its nominal rtf, so the spacing is
    # checked against the clock rate the sync fitted, and that rate against the nominal one;
    # the fit is over a window while the starved mock's rate keeps changing: 10 % (at load 3
    # on 2 cores the median spacing came 6.5 % off). Stamping on arrival instead would bunch
    # the readings a read delivers at once (a median spacing near 0).
    spacing = statistics.median(b - a for a, b in itertools.pairwise(times))
    rate = robot.health().link.clock_rate
    assert rate is not None and rate == pytest.approx(rtf, rel=0.2)
    assert spacing == pytest.approx(0.020 / rate, rel=0.1)
    state = robot.state
    assert state.encoders is not None and state.sonar is not None and state.status is not None
    assert 0 <= state.sonar.range_m <= 3.0
    assert math.radians(-91) <= state.sonar.angle_rad <= math.radians(91)


def _encoders_after(robot: Robot, reading: EncoderReading, device_s: float) -> EncoderReading:
    """The first encoder reading ``device_s`` of DEVICE time after ``reading``: a wait that
    follows the robot's clock, so a host stalled by a loaded machine cannot make it short."""
    wanted_us = reading.device_time_us + round(device_s * 1e6)

    def newer() -> EncoderReading | None:
        e = robot.state.encoders
        return e if e is not None and e.device_time_us >= wanted_us else None

    found: EncoderReading = wait_for(newer, 10.0, f"encoders {device_s:g} device-s later")
    return found


def test_arm_drive_stop_and_encoders_move(robot: Robot, events: Collector) -> None:
    # A 2.5 s failsafe (0.5 s real at rtf 5): the heartbeat thread of a host stalled by a
    # loaded 2-core machine still makes it; the test waits two of them to see it feed it.
    robot.set_param(ParamId.FAILSAFE_TIMEOUT_MS, 2500)
    robot.arm()
    start = wait_for(lambda: robot.state.encoders, what="encoders")
    try:
        with robot.controlling():
            robot.drive(0.2, 0.0)
            # 0.2 m/s: ~400 ticks per device second (1440 ticks per 0.73 m of wheel).
            turning = wait_for(
                lambda: (
                    (e := robot.state.encoders)
                    and e.left_ticks - start.left_ticks > 100
                    and e.right_ticks - start.right_ticks > 100
                    and e
                ),
                3.0,
                "both wheels to turn",
            )
            # two failsafe periods with no command but the heartbeat
            later = _encoders_after(robot, turning, 5.0)

            def status_as_new() -> StatusReport | None:
                s = robot.state.status
                return s if s is not None and s.device_time_us >= later.device_time_us else None

            status = wait_for(status_as_new, what="a status as new")
            assert not status.flags & StatusFlag.FAILSAFE  # the heartbeat kept it alive
            assert status.flags & StatusFlag.MOVING
            assert later.left_ticks - turning.left_ticks > 1000  # still driving
        assert robot.state.encoders is not None  # STOP was acknowledged by now
        stopped = _encoders_after(robot, robot.state.encoders, 0.3)  # braked within 0.3 s
        still = _encoders_after(robot, stopped, 0.5)
        assert abs(still.left_ticks - stopped.left_ticks) <= 2
        assert abs(still.right_ticks - stopped.right_ticks) <= 2
    finally:
        robot.set_param(ParamId.FAILSAFE_TIMEOUT_MS, 250)


def test_estop_latches_and_motion_is_refused(robot: Robot, events: Collector) -> None:
    robot.estop()
    robot.set_wheel_speeds(1.0, 1.0)
    refused = wait_for(lambda: events.of(CommandRefused), what="a NACK for MOTOR_CMD")[0]
    assert refused.command == "MOTOR_CMD"
    assert refused.error.code == ErrorCode.ESTOP_LATCHED
    robot.arm()  # clears the latch
    wait_for(
        lambda: (s := robot.state.status) and s.flags & StatusFlag.ARMED, what="ARMED in STATUS"
    )
    robot.stop()


def test_params_get_set_and_unknown(robot: Robot) -> None:
    assert robot.set_param(ParamId.STATUS_RATE_HZ, 20) == 20
    assert robot.get_param(ParamId.STATUS_RATE_HZ) == 20
    assert robot.set_param(ParamId.STATUS_RATE_HZ, 10) == 10
    with pytest.raises(DeviceNack) as info:
        robot.get_param(999)
    assert info.value.code == ErrorCode.UNKNOWN_PARAM


def test_servo_hold_then_sweep_again(robot: Robot, events: Collector) -> None:
    robot.hold_servo(math.radians(30))
    time.sleep(0.3)
    events.events.clear()
    wait_for(lambda: len(events.of(SonarReading)) >= 3, what="sonar while holding")
    assert all(
        e.angle_rad == pytest.approx(math.radians(30), abs=1e-3) for e in events.of(SonarReading)
    )
    robot.configure_sweep(math.radians(-45), math.radians(45), math.radians(5), 0.08)
    time.sleep(0.3)
    events.events.clear()
    wait_for(lambda: len(events.of(SonarReading)) >= 4, what="sonar while sweeping")
    angles = {round(math.degrees(e.angle_rad)) for e in events.of(SonarReading)}
    assert len(angles) >= 3
    assert all(-46 <= a <= 46 for a in angles)


def test_speeds_beyond_the_limit_are_refused_locally(robot: Robot, events: Collector) -> None:
    limit = robot.geometry.max_wheel_speed_rad_s
    sent_before = robot.health().link.tx_frames
    with pytest.raises(LocalError, match="beyond the limit"):
        robot.set_wheel_speeds(limit * 1.01, 0.0)
    with pytest.raises(LocalError, match="beyond the limit"):
        robot.drive(0.0, 1000.0)
    with pytest.raises(LocalError):
        robot.set_wheel_speeds(math.nan, 0.0)
    assert robot.health().link.tx_frames - sent_before < 5  # only timers (sync) ran


def test_listener_exceptions_become_events(robot: Robot, events: Collector) -> None:
    def broken(event: Any) -> None:
        raise RuntimeError("listener bug")

    unsubscribe = robot.subscribe(broken, [EncoderReading])
    try:
        error = wait_for(lambda: events.of(ListenerError), what="ListenerError")[0]
    finally:
        unsubscribe()
    assert isinstance(error.error, RuntimeError)
    assert isinstance(error.event, EncoderReading)
    assert "broken" in error.listener
    assert robot.health().listener_errors >= 1


def test_health_counts_traffic_and_device_counters(robot: Robot, events: Collector) -> None:
    wait_for(lambda: events.of(DeviceHeartbeat), 3, "a device heartbeat")
    time.sleep(0.3)
    health = robot.health()
    link = health.link
    assert link.rx_frames > 100 and link.tx_frames > 0
    assert link.rx_frames_per_s > 100  # ~125 frames/s of device time x rtf (3 or 5)
    # A clean link corrupts nothing. A host starved of CPU may lose a frame now and then: the
    # device drops what nobody reads, as a UART does (two of 1714 behind socat in a parallel
    # run); counting losses is test_driver_faults' job.
    assert link.bad_frames == {} and link.frames_lost <= link.rx_frames // 100
    # Plausible, not fast: the link benchmark measures speed; this machine is shared.
    assert link.command_rtt_median_s is not None and 0 < link.command_rtt_median_s < 0.5
    assert link.timesync_offset_s is not None
    assert link.last_heard_age_s is not None and link.last_heard_age_s < 0.5
    assert link.device_heartbeat is not None and link.device_heartbeat.tx_frames > 0
    assert health.connection is ConnectionState.LINKED


def test_events_queue_for_another_thread(robot: Robot) -> None:
    q = robot.events([SonarReading])
    got = q.get(timeout=3)
    assert isinstance(got, SonarReading)


def test_a_recorder_is_a_listener_and_its_bytes_replay(robot: Robot) -> None:
    raw: list[RawBytes] = []
    frames: list[FrameReceived] = []
    everything: list[Any] = []
    unsubscribe_raw = robot.subscribe(raw.append, [RawBytes])
    unsubscribe_frames = robot.subscribe(frames.append, [FrameReceived])
    unsubscribe_all = robot.subscribe(everything.append)
    time.sleep(0.4)
    unsubscribe_raw()
    unsubscribe_frames()
    unsubscribe_all()
    assert not any(isinstance(e, RawBytes | FrameReceived) for e in everything)  # opt-in only
    rx = b"".join(e.data for e in raw if e.direction == "rx")
    tx = b"".join(e.data for e in raw if e.direction == "tx")
    plumbing = {"HELLO_ACK", "ACK", "NACK", "PARAM_VALUE", "TIME_SYNC_RESPONSE"}
    replayed = [
        (item.seq, item.message)
        for item in Decoder().feed(rx)
        if isinstance(item, Frame) and item.message.NAME not in plumbing
    ]
    seen = [(f.seq, f.message) for f in frames]
    assert len(replayed) > 50
    # The first read may start mid-frame; from the second frame on, the replay decodes to
    # exactly what the driver delivered (same seq, equal messages, same order).
    start = seen.index(replayed[1])
    overlap = min(len(replayed) - 1, len(seen) - start)
    assert overlap > 50
    assert replayed[1 : 1 + overlap] == seen[start : start + overlap]
    sent = [item for item in Decoder().feed(tx) if isinstance(item, Frame)]
    assert any(f.message.NAME == "TIME_SYNC_REQUEST" for f in sent)


def test_close_stops_the_mock() -> None:
    robot = open_robot(MOCK_URL)
    endpoint = robot.endpoint
    assert isinstance(endpoint, MockEndpoint)
    process = endpoint.process
    seen: list[Any] = []
    robot.subscribe(seen.append)
    robot.close()
    assert process.poll() is not None
    assert robot.connection is ConnectionState.CLOSED
    assert any(getattr(e, "state", None) is ConnectionState.CLOSED for e in seen)
    assert not any(isinstance(e, Connected) for e in seen)  # subscribed after linking
    assert not any(t.is_alive() for t in robot._threads)
