"""The driver contract tests of tests/test_driver_contract.py, run again over Modbus: RTU on the
mock's pty and Modbus TCP on 127.0.0.1 (real mock subprocesses, real pymodbus on both ends);
plus what only Modbus has: errors, the failsafe over registers, reconnect, and a third-party
master (mbpoll) reading the identity registers."""

from __future__ import annotations

import itertools
import json
import logging
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

import tests.test_driver_contract as contract
from dani_hil.driver import (
    CommandRefused,
    Connected,
    EncoderReading,
    Robot,
    StatusReport,
    open_robot,
)
from dani_hil.errors import ConfigError, LinkTimeout, ModbusExceptionResponse
from dani_hil.protocol import modbus_map as mm
from dani_hil.protocol.messages import PROTOCOL_VERSION, SCHEMA_HASH, ErrorCode, StatusFlag
from dani_hil.transport import open_endpoint
from dani_hil.transport.mock import MockEndpoint
from dani_hil.transport.modbus import ModbusTransport, parse_modbus_url

# rtf 2, not 5: the telemetry rings hold 1.28 s of device time, 0.64 s of a host stalled by a
# loaded machine at rtf 2 (0.26 s at rtf 5 lost records in CI: frames_lost 173; 0.43 s at
# rtf 3 beside another test on both cores at load 5-8: frames_lost 400 over RTU, 58 over TCP).
MOCK = "mock:paper-1?seed=1&rtf=2"
CALIBRATED = Path(__file__).parent / "scenes" / "mock-true-geometry.toml"
Collector = contract.Collector
wait_for = contract.wait_for

logging.getLogger("pymodbus").setLevel(logging.CRITICAL)


def modbus_mock(kind: str, extra: str = "", mock_url: str = MOCK) -> tuple[MockEndpoint, str]:
    """A mock serving Modbus (``kind`` rtu or tcp) and the URL that reaches it."""
    if kind == "rtu":
        mock = MockEndpoint(f"{mock_url}&modbus{extra}")
        return mock, f"modbus-rtu:{mock.link_path}?unit=1"
    mock = MockEndpoint(f"{mock_url}&modbus_tcp=127.0.0.1:0{extra}")
    return mock, f"modbus-tcp://{mock.port_path}?unit=1"


@pytest.fixture(scope="module", params=["rtu", "tcp"])
def robot(request: pytest.FixtureRequest) -> Iterator[Robot]:
    mock, url = modbus_mock(request.param)
    try:
        with open_robot(url) as r:
            yield r
    finally:
        mock.close()


@pytest.fixture(scope="module")
def rtf() -> float:
    return 2.0  # MOCK's


@pytest.fixture
def events(robot: Robot) -> Iterator[Collector]:
    collector = Collector()
    unsubscribe = robot.subscribe(collector)
    yield collector
    unsubscribe()


# The same tests, collected here with this module's fixtures (test_close_stops_the_mock is
# about the mock: transport only).
test_handshake_gives_device_info_and_geometry = (
    contract.test_handshake_gives_device_info_and_geometry
)
test_telemetry_carries_host_time_of_the_reading = (
    contract.test_telemetry_carries_host_time_of_the_reading
)
test_arm_drive_stop_and_encoders_move = contract.test_arm_drive_stop_and_encoders_move
test_estop_latches_and_motion_is_refused = contract.test_estop_latches_and_motion_is_refused
test_params_get_set_and_unknown = contract.test_params_get_set_and_unknown
test_servo_hold_then_sweep_again = contract.test_servo_hold_then_sweep_again
test_speeds_beyond_the_limit_are_refused_locally = (
    contract.test_speeds_beyond_the_limit_are_refused_locally
)
test_listener_exceptions_become_events = contract.test_listener_exceptions_become_events
test_health_counts_traffic_and_device_counters = (
    contract.test_health_counts_traffic_and_device_counters
)
test_events_queue_for_another_thread = contract.test_events_queue_for_another_thread
test_a_recorder_is_a_listener_and_its_bytes_replay = (
    contract.test_a_recorder_is_a_listener_and_its_bytes_replay
)


@pytest.fixture
def robot_rtf1() -> Iterator[Robot]:
    # Real time: the 250 ms failsafe window is then 250 ms of real time, so a loaded test
    # machine does not starve the heartbeat (at rtf 5 a 50 ms stall of the host trips it).
    mock, url = modbus_mock("rtu", mock_url="mock:paper-1?seed=1&rtf=1")
    try:
        with open_robot(url) as r:
            yield r
    finally:
        mock.close()


def test_the_failsafe_applies_over_modbus(robot_rtf1: Robot) -> None:
    robot = robot_rtf1
    events = Collector()
    robot.subscribe(events)

    def status_with(flag: StatusFlag) -> StatusReport | None:
        return next((e for e in events.of(StatusReport) if e.flags & flag), None)

    robot.arm()
    events.events.clear()
    wait_for(lambda: status_with(StatusFlag.ARMED), 3, "ARMED in STATUS")
    events.events.clear()  # a STATUS from before ARM may still have FAILSAFE latched
    robot.set_wheel_speeds(1.0, 1.0)  # then silence: no heartbeat register writes
    status = wait_for(lambda: status_with(StatusFlag.FAILSAFE), 3, "FAILSAFE in STATUS")
    assert not status.flags & StatusFlag.ARMED
    robot.set_wheel_speeds(1.0, 1.0)
    refused = wait_for(lambda: events.of(CommandRefused), what="MOTOR_CMD refused")[-1]
    assert refused.error.code == ErrorCode.FAILSAFE_LATCHED
    robot.arm()
    with robot.controlling():  # heartbeat register writes keep it alive
        robot.set_wheel_speeds(1.0, 1.0)
        time.sleep(1.0)  # four failsafe timeouts
        events.events.clear()
        wait_for(lambda: len(events.of(StatusReport)) >= 2, what="STATUS")
        assert not any(e.flags & StatusFlag.FAILSAFE for e in events.of(StatusReport))


def test_modbus_errors_are_the_packages_own(robot: Robot) -> None:
    transport = robot._transport
    assert isinstance(transport, ModbusTransport) and transport.regs is not None
    with pytest.raises(ModbusExceptionResponse) as info:
        transport._run(transport.regs.read_input(50, 1), 3.0)  # a gap in the map
    assert info.value.code == mm.ILLEGAL_ADDRESS
    with pytest.raises(ModbusExceptionResponse) as info:
        transport._run(transport.regs.write(mm.ARM.address, [2]), 3.0)
    assert info.value.code == mm.ILLEGAL_VALUE


def test_no_answer_from_another_unit_is_a_timeout() -> None:
    mock, url = modbus_mock("tcp")
    try:
        start = time.monotonic()
        with pytest.raises(LinkTimeout, match="received nothing"):
            open_robot(url.replace("unit=1", "unit=7&timeout=0.1"), connect_timeout_s=3.5)
        assert time.monotonic() - start < 6
    finally:
        mock.close()


def test_port_vanishes_and_the_driver_reconnects() -> None:
    # The pty closes every 2 s real and stays away 1 s. A port back within the poll's timeout
    # (0.5 s) is reopened by the transport in place: one failed poll, no reconnect event (with
    # 0.3 s away, one run of six here saw no reconnect event in 9 s: the test timed out).
    # 2 s connected: a reconnect (backoff, handshake over registers) fits in one window.
    mock, url = modbus_mock("rtu", "&disconnect_after=2.0&reconnect_delay=1.0")
    try:
        with open_robot(url) as r:
            seen: list[Connected] = []
            r.subscribe(seen.append, [Connected])
            # the dispatcher delivers Connected after the counter moves: wait for the event
            wait_for(lambda: any(c.reconnect for c in seen), 8, "a reconnect event")
            assert r.reconnects >= 1
            before = r.state.encoders
            wait_for(lambda: r.state.encoders is not before, 3, "telemetry after reconnect")
    finally:
        mock.close()


def test_urls_parse_and_bad_ones_fail_in_one_line() -> None:
    t = parse_modbus_url("modbus-rtu:/dev/ttyUSB0?baud=9600&unit=3&poll_hz=10")
    assert (t.kind, t.where, t.baudrate, t.unit, t.poll_hz) == ("rtu", "/dev/ttyUSB0", 9600, 3, 10)
    t = parse_modbus_url("modbus-tcp://10.0.0.2:1502?unit=2")
    assert (t.kind, t.where, t.port, t.unit) == ("tcp", "10.0.0.2", 1502, 2)
    assert parse_modbus_url("modbus-tcp://plc").port == 502
    for bad in (
        "modbus-rtu:?unit=1",
        "modbus-rtu:/dev/x?baud=fast",
        "modbus-tcp://h:1?colour=red",
        "modbus-tcp://h:1?unit=300",
        "modbus-rtu:/dev/x?unit=0",
        "modbus-tcp://h:1?poll_hz=0",
    ):
        with pytest.raises(ConfigError):
            open_endpoint(bad)


# ---- a third-party master: mbpoll ---------------------------------------------------------


def mbpoll(*args: str) -> dict[int, int]:
    exe = shutil.which("mbpoll")
    if exe is None:
        pytest.fail("mbpoll is missing: scripts/ensure_tools installs it")
    out = subprocess.run(
        [exe, "-0", "-1", "-o", "2", *args], capture_output=True, text=True, timeout=15
    ).stdout
    values = {int(a): int(v) for a, v in re.findall(r"^\[(\d+)\]:\s+(-?\d+)", out, re.M)}
    assert values, out
    return values


def check_identity(regs: dict[int, int], ints: dict[int, int]) -> None:
    ident = mm.IDENTITY
    assert regs[ident.register("map_version").address] == mm.MAP_VERSION
    assert regs[ident.register("protocol_version").address] == PROTOCOL_VERSION
    assert regs[ident.register("ticks_per_rev").address] == 1440
    name = ident.register("device_name")
    words = [regs[a] & 0xFFFF for a in range(name.address, name.address + name.width)]
    assert mm.decode_value(name.type, words) == b"DaNI-2.0 mock"
    # 32-bit values, high word first (mbpoll -B): mbpoll prints them as signed int32
    assert ints[ident.register("schema_hash").address] & 0xFFFFFFFF == SCHEMA_HASH
    assert ints[ident.register("wheel_radius_left_um").address] == 116000
    assert ints[ident.register("wheel_radius_right_um").address] == 116000
    assert ints[ident.register("half_wheelbase_um").address] == 177800


@pytest.mark.parametrize("kind", ["rtu", "tcp"])
def test_mbpoll_reads_the_documented_identity(kind: str) -> None:
    mock, _ = modbus_mock(kind)
    try:
        if kind == "rtu":
            where = ["-m", "rtu", "-b", "115200", "-P", "none", "-a", "1"]
            target = mock.link_path
        else:
            host, port = mock.port_path.rsplit(":", 1)
            where, target = ["-m", "tcp", "-p", port, "-a", "1"], host
        regs = mbpoll(*where, "-t", "3", "-r", "0", "-c", str(mm.IDENTITY.size), target)
        ints = mbpoll(*where, "-t", "3:int", "-B", "-r", "2", "-c", "1", target)
        ints |= mbpoll(*where, "-t", "3:int", "-B", "-r", "18", "-c", "3", target)
        check_identity(regs, ints)
    finally:
        mock.close()


def test_dani_hil_run_completes_the_paper2_mission_over_modbus_rtu(tmp_path: Path) -> None:
    # rtf 2: the 100 ms control step is 50 ms of real time. Modbus adds a poll period to every
    # reading's way in: at rtf 3 a step took 24 ms (median) of its 33 on a quiet machine, and a
    # host sharing a loaded 2-core machine with another test braked 913 steps and ran out of
    # time (at rtf 4 with its CPU stolen, st 20-45 %: 1410 steps).
    mock = MockEndpoint("mock:paper-2?seed=1&rtf=2&modbus")
    try:
        done = subprocess.run(
            [sys.executable, "-m", "dani_hil.cli.main", "run",
             "--port", f"modbus-rtu:{mock.link_path}", "--headless", "--out", str(tmp_path),
             "--goal", "5.5,2.0", "--start-pose", "0.5,2.0,0",
             "--config", str(CALIBRATED), "--max-time", "200"],
            capture_output=True, text=True, timeout=240, stdin=subprocess.DEVNULL, check=False,
        )  # fmt: skip
    finally:
        mock.close()
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout.strip().splitlines()[-1])
    assert summary["reached_goal"] is True and summary["collisions"] == 0
    # the sonar readings arrive through the ring: 12.5 per device second, less while the
    # servo settles after the mission re-aims it
    assert summary["readings"] >= 10 * float(summary["sim_time_s"])
    assert (tmp_path / "map.pgm").exists() and (tmp_path / "trajectory.csv").exists()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--modbus", "--modbus-tcp", "127.0.0.1:0"], "exclude each other"),
        (["--modbus-tcp", "localhost:http"], "HOST:PORT"),
        (["--modbus", "--unit", "0"], "--unit"),
        (["--modbus", "--ber", "0.01"], "framed-link faults"),
        (["--modbus-tcp", "127.0.0.1:0", "--disconnect-after", "1"], "needs the pty"),
    ],
)
def test_mock_modbus_bad_arguments_fail_in_one_line(args: list[str], says: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "mock_device", "paper-1", *args],
        capture_output=True, text=True, timeout=30, stdin=subprocess.DEVNULL, check=False,
    )  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], done.stderr
    assert done.stdout == ""


def test_slow_polls_read_the_rings_and_count_what_the_rings_lost() -> None:
    # rtf 2: a host stall of 0.39 s real still fits the rings at 2 polls per device second
    mock, url = modbus_mock("tcp", mock_url="mock:paper-1?seed=1&rtf=2")
    try:
        # 2 polls per device second: 25 encoder samples and 6 readings per poll, more than the
        # RECENT windows hold, fewer than the rings do: every sample arrives, in order.
        with open_robot(f"{url}&poll_hz=2") as r:
            encoders: list[EncoderReading] = []
            r.subscribe(encoders.append, [EncoderReading])
            time.sleep(1.5)  # 3 s of device time
            transport = r._transport
            assert isinstance(transport, ModbusTransport)
            assert transport.records_lost == 0 and r.health().link.frames_lost == 0
        steps = {b.device_time_us - a.device_time_us for a, b in itertools.pairwise(encoders)}
        assert len(encoders) > 100 and steps <= {19999, 20000, 20001}  # 50 Hz, none missing
        # 0.5 polls per device second: 2 s between polls, the 1.28 s rings overflow; the lost
        # records show as lost frames, as lost bytes would on the framed link.
        with open_robot(f"{url}&poll_hz=0.5") as r:
            time.sleep(2.5)  # 2 polls after the first
            lost = r.health().link.frames_lost
            assert lost > 20
            transport = r._transport
            assert isinstance(transport, ModbusTransport) and transport.records_lost >= lost
    finally:
        mock.close()
