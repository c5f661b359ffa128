"""The driver under faults, against the real mock on a real pty: line noise, unplug/replug,
clock offset + drift (+ wrap), and devices that answer the handshake wrongly or not at all."""

from __future__ import annotations

import contextlib
import itertools
import os
import re
import sys
import threading
import time
import tty
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from dani_hil.driver import (
    ConnectAttemptFailed,
    Connected,
    ConnectionState,
    DeviceHeartbeat,
    Disconnected,
    EncoderReading,
    SonarReading,
    StatusReport,
    TruthPoseReport,
    open_robot,
)
from dani_hil.errors import HandshakeError, HandshakeTimeout, LinkError
from dani_hil.protocol import Decoder, Frame, encode
from dani_hil.protocol.link import Link
from dani_hil.protocol.messages import (
    SCHEMA_HASH,
    Capability,
    Hello,
    HelloAck,
    ParamId,
    SonarStatus,
)
from dani_hil.transport.mock import MockEndpoint

PROBE = str(Path(__file__).resolve().parents[1] / "scripts" / "mock_clock_probe.py")


def wait_for(predicate: Any, timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.002)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def test_bit_errors_never_reach_listeners_and_losses_are_counted_exactly() -> None:
    """BER 1e-4 both ways, >= 100,000 frames. The robot stands still, so every accepted
    ENCODERS / TRUTH_POSE frame must repeat the same values on the device's timestamp grid:
    one corrupt frame accepted would break that. The device's own tx counter (in each of its
    HEARTBEATs) must equal the host's received + lost count at the same frame."""
    encoders: list[EncoderReading] = []
    truths: list[TruthPoseReport] = []
    others: list[Any] = []
    heartbeats: list[DeviceHeartbeat] = []
    with open_robot("mock:paper-1?seed=2&rtf=10&ber=1e-4", connect_timeout_s=10) as robot:
        # ~1100 frames per device second x rtf 10: 100k frames in about 10 s.
        for param, value in (
            (ParamId.ENCODER_RATE_HZ, 500),
            (ParamId.TRUTH_RATE_HZ, 500),
            (ParamId.STATUS_RATE_HZ, 100),
        ):
            assert robot.set_param(param, value) == value
        time.sleep(0.05)
        robot.subscribe(encoders.append, [EncoderReading])
        robot.subscribe(truths.append, [TruthPoseReport])
        robot.subscribe(others.append, [SonarReading, StatusReport])
        robot.subscribe(heartbeats.append, [DeviceHeartbeat])
        start = robot.health().link.rx_frames
        # ~10 s on an idle machine; the mock slows to the host's pace when it is loaded
        wait_for(lambda: robot.health().link.rx_frames - start >= 100_000, 240, "100k frames")
        health = robot.health().link
    received = health.rx_frames - start
    assert received >= 100_000
    assert health.frames_lost > 100  # the noise really hit (about 1.7 % of frames)
    assert health.bad_frames.get("crc", 0) > 100

    # A CRC-16 passes about one corrupt frame in 65,536: of the ~1,700 corrupted here that is
    # 0.03 expected, so at most one accepted corrupt frame (an odd value or an off-grid stamp).
    accepted_corrupt: list[object] = []
    for name, stream, key, period_us in (
        ("ENCODERS", encoders, lambda e: (e.left_ticks, e.right_ticks), 2000),
        ("TRUTH_POSE", truths, lambda e: (e.x_m, e.y_m, e.yaw_rad), 2000),
    ):
        assert len(stream) > 30_000, name
        usual = Counter(key(e) for e in stream).most_common(1)[0][0]
        accepted_corrupt += [(name, e) for e in stream if key(e) != usual]
        t_first = last_good = stream[0].device_time_us
        for e in stream[1:]:
            t = e.device_time_us
            if (t - t_first + 2) % period_us > 4 or t <= last_good:  # off the grid, or back
                accepted_corrupt.append((name, e))
            else:
                last_good = t
    assert len(accepted_corrupt) <= 1, accepted_corrupt[:5]
    for event in others:
        if isinstance(event, SonarReading):
            assert event.status in tuple(SonarStatus) and 0 <= event.range_m <= 3.0
        else:
            assert 10.0 < event.battery_v < 13.0

    assert len(heartbeats) >= 5
    for a, b in itertools.pairwise(heartbeats):
        device_sent = b.tx_frames - a.tx_frames
        host_counted = (b.host_rx_frames - a.host_rx_frames) + (
            b.host_frames_lost - a.host_frames_lost
        )
        assert device_sent == host_counted


def test_unplug_and_replug_relinks_within_two_seconds_of_the_port_returning() -> None:
    url = "mock:paper-1?seed=3&rtf=5&disconnect_after=1.0&reconnect_delay=0.6"
    events: list[Any] = []
    with open_robot(url) as robot:
        endpoint = robot.endpoint
        assert isinstance(endpoint, MockEndpoint)
        robot.subscribe(events.append)
        returned: list[float] = []
        stop = threading.Event()

        def watch_link() -> None:  # when does the --link path come back?
            gone = False
            while not stop.is_set():
                exists = os.path.exists(endpoint.link_path)
                if not exists:
                    gone = True
                elif gone:
                    returned.append(time.monotonic())
                    gone = False
                time.sleep(0.001)

        watcher = threading.Thread(target=watch_link, daemon=True)
        watcher.start()
        try:
            lost = wait_for(lambda: [e for e in events if isinstance(e, Disconnected)], 5, "lost")
            with pytest.raises(LinkError):
                robot.stop()  # no silent queueing while unplugged
            back = wait_for(
                lambda: [e for e in events if isinstance(e, Connected) and e.reconnect],
                5,
                "relinked",
            )
        finally:
            stop.set()
            watcher.join()
        assert returned, "the mock's link path never came back"
        assert 0 <= back[0].t_s - returned[0] < 2.0
        assert back[0].t_s - lost[0].t_s > 0.5  # it really waited for the port
        failed = [e for e in events if isinstance(e, ConnectAttemptFailed)]
        assert failed and all("cannot open" in str(e.error) for e in failed)
        states = [e.state for e in events if hasattr(e, "state")]
        assert ConnectionState.DISCONNECTED in states and ConnectionState.HANDSHAKE in states
        robot.arm()  # the same Robot object works again
        assert robot.health().reconnects >= 1
        assert robot.connection is ConnectionState.LINKED


def test_time_sync_against_the_mocks_true_clock_with_offset_drift_and_wrap() -> None:
    """Device clock starts 4290 s after power-up (so it wraps 2^32 us at ~5 device seconds),
    runs 150 ppm fast, at rtf 4. After 10 device seconds the host time of a device
    timestamp must be within 1 ms of the truth.

    The mock pauses its clock when starved of CPU (a step the driver detects within three
    exchanges and refits within ~1.3 s); the check is made at least 1.5 s after the last pause."""
    rtf, offset_s, drift_ppm = 4.0, 4290.0, 150.0
    url = f"mock:paper-1?seed=4&rtf={rtf}&clock_offset={offset_s}&clock_drift_ppm={drift_ppm}"
    rate_us_per_s = (1 + drift_ppm * 1e-6) * rtf * 1e6
    with open_robot(url, launcher=[sys.executable, PROBE]) as robot:
        endpoint = robot.endpoint
        assert isinstance(endpoint, MockEndpoint)
        start = time.monotonic()
        origin: float | None = None
        changed_at = start
        pauses = -1
        measured: tuple[float, float] | None = None  # (host time, estimate)
        while time.monotonic() - start < 10.0 / rtf + 6.0:
            now = time.monotonic()
            origins = re.findall(r"CLOCK_ORIGIN (\S+)", endpoint.stderr_text)
            if origins and float(origins[-1]) != origin:
                origin, changed_at, pauses = float(origins[-1]), now, pauses + 1
            if origin is not None and now - start >= 10.0 / rtf and now - changed_at >= 1.5:
                true_us = offset_s * 1e6 + rate_us_per_s * (now - origin)
                assert true_us > 2**32  # the wrap happened
                estimate = robot.device_to_host_s(round(true_us))
                assert estimate is not None
                measured = (now, estimate)
                break
            time.sleep(0.02)
        health = robot.health().link
    assert measured is not None, f"the mock paused its clock {pauses} times: no quiet moment"
    # The offset is a host-time quantity: readings get host timestamps. (In device time the
    # same error is rtf times larger; on a real robot, rtf = 1, the two are the same.)
    error_host_ms = (measured[1] - measured[0]) * 1e3
    assert abs(error_host_ms) < 1.0
    # 2.5 s of exchanges on a loaded machine pin the rate to ~100 ppm (the unit tests check the
    # drift fit closely); the fitted rate is the device's, not the nominal rtf.
    assert health.clock_rate == pytest.approx(rtf * (1 + drift_ppm * 1e-6), rel=300e-6)


@contextlib.contextmanager
def fake_device(answer: HelloAck | None) -> Iterator[str]:
    """A pty whose device side answers HELLO with ``answer`` (or stays silent)."""
    master, slave = os.openpty()
    tty.setraw(master)
    stop = threading.Event()

    def serve() -> None:
        decoder = Decoder()
        os.set_blocking(master, False)
        while not stop.is_set():
            try:
                data = os.read(master, 4096)
            except (BlockingIOError, OSError):
                time.sleep(0.002)
                continue
            for item in decoder.feed(data):
                if answer and isinstance(item, Frame) and isinstance(item.message, Hello):
                    os.write(master, encode(answer, 0))

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield os.ttyname(slave)
    finally:
        stop.set()
        thread.join()
        os.close(master)
        os.close(slave)


def hello_ack(**overrides: int) -> HelloAck:
    fields: dict[str, Any] = {
        "protocol_version": 1,
        "schema_hash": SCHEMA_HASH,
        "device_name": b"fake",
        "firmware_version": b"0",
        "capabilities": int(Capability.TIME_SYNC),
        "ticks_per_rev": 1000,
        "wheel_radius_left_um": 50_000,
        "wheel_radius_right_um": 50_000,
        "half_wheelbase_um": 100_000,
        "sonar_min_range_mm": 20,
        "sonar_max_range_mm": 3000,
        "sonar_beam_width_cdeg": 1500,
        "max_payload": 64,
        "rtf_milli": 1000,
    }
    fields.update(overrides)
    return HelloAck.from_fields(fields)


def test_schema_mismatch_fails_open_with_both_values() -> None:
    with fake_device(hello_ack(schema_hash=0xDEADBEEF)) as path:
        started = time.monotonic()
        with pytest.raises(HandshakeError) as info:
            open_robot(path, connect_timeout_s=5)
    assert time.monotonic() - started < 2  # a mismatch is final: no waiting for a timeout
    assert info.value.field == "schema_hash"
    assert "0xDEADBEEF" in str(info.value) and f"0x{SCHEMA_HASH:08X}" in str(info.value)


def test_silent_device_times_out_saying_nothing_came_back() -> None:
    link = Link(handshake_timeout_s=1.0)
    with fake_device(None) as path, pytest.raises(HandshakeTimeout, match="received nothing"):
        open_robot(path, connect_timeout_s=1.5, link=link)


def test_missing_port_fails_with_the_open_error(tmp_path: Path) -> None:
    with pytest.raises(LinkError, match="cannot open"):
        open_robot(str(tmp_path / "ttyNONE"), connect_timeout_s=0.5)
