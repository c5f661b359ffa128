"""Link benchmark against the mock device over a real pty.

- rtt_median_ms / rtt_p99_ms: STOP -> ACK round trips through the whole driver (caller thread
  -> pty -> mock -> pty -> reader thread -> caller), at rtf 1.
- timesync_offset_error_ms: after --sync-seconds of real time at rtf 1, the error of the host
  time the driver gives a device timestamp, against the mock's true clock (offset + drift, its
  time origin reported by scripts/mock_clock_probe.py). Also the worst error over the last
  half of the run, and the fitted clock rate against the true one.
- rtt_socat_median_ms: the same round trip through socat (pty <-> TCP) and socket://, if socat
  is installed.

- modbus_rtu_timesync_*: the time-sync figures through the Modbus RTU transport (TIME_SYNC
  from reads of the device-clock registers).
- modbus_{rtu,tcp}_rtt_median_ms / _p99_ms: the same STOP -> ACK round trip through the Modbus
  transport (one register write) to the mock's Modbus server (RTU on its pty, TCP on
  127.0.0.1), at rtf 1.
- sonar_rate_hz, modbus_{rtu,tcp}_sonar_rate_hz: sonar readings the driver delivered per device
  second at rtf 10 for --sonar-seconds of real time (the mock takes one per 80 ms: 12.5 Hz),
  with *_frames_lost from the link health.
"""

from __future__ import annotations

import argparse
import re
import shutil
import socket
import statistics
import subprocess
import sys
import time
from typing import Any

from dani_hil.driver import Robot, SonarReading, open_robot
from dani_hil.transport.mock import MockEndpoint

from . import ROOT, BenchError

PROBE = str(ROOT / "scripts" / "mock_clock_probe.py")
CLOCK_OFFSET_S = 1000.0
CLOCK_DRIFT_PPM = 100.0


def round_trips(robot: Robot, count: int) -> list[float]:
    for _ in range(20):  # warm-up
        robot.stop()
    rtts = []
    for _ in range(count):
        t0 = time.perf_counter()
        robot.stop()
        rtts.append(time.perf_counter() - t0)
    return rtts


def percentile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, round(q * (len(ordered) - 1)))]


def clock_origins(endpoint: MockEndpoint) -> list[float]:
    """Every origin the probe reported: the start, then one per clock pause of the mock."""
    return [float(x) for x in re.findall(r"CLOCK_ORIGIN (\S+)", endpoint.stderr_text)]


SYNC_MOCK = (
    f"mock:paper-1?seed=1&rtf=1&clock_offset={CLOCK_OFFSET_S}&clock_drift_ppm={CLOCK_DRIFT_PPM}"
)


def sync_errors(sync_seconds: float) -> dict[str, float | int]:
    with open_robot(SYNC_MOCK, launcher=[sys.executable, PROBE]) as robot:
        endpoint = robot.endpoint
        assert isinstance(endpoint, MockEndpoint)
        return measure_sync(robot, endpoint, sync_seconds)


def modbus_sync_errors(sync_seconds: float) -> dict[str, float | int]:
    """The same measurement through the Modbus RTU transport (TIME_SYNC from CLOCK reads)."""
    mock = MockEndpoint(f"{SYNC_MOCK}&modbus", launcher=[sys.executable, PROBE])
    try:
        with open_robot(f"modbus-rtu:{mock.link_path}") as robot:
            figures = measure_sync(robot, mock, sync_seconds)
    finally:
        mock.close()
    return {f"modbus_rtu_{key}": value for key, value in figures.items()}


def measure_sync(
    robot: Robot, endpoint: MockEndpoint, sync_seconds: float
) -> dict[str, float | int]:
    """Error of the host time the driver gives a device timestamp, against the mock's true
    clock (its origin reported by the probe), over ``sync_seconds``."""
    rate_us_per_s = (1 + CLOCK_DRIFT_PPM * 1e-6) * 1e6
    start = time.monotonic()
    errors: list[tuple[float, float]] = []
    while (now := time.monotonic()) - start < sync_seconds:
        origins = clock_origins(endpoint)
        if not origins:
            time.sleep(0.01)
            continue
        true_us = CLOCK_OFFSET_S * 1e6 + rate_us_per_s * (now - origins[-1])
        estimate = robot.device_to_host_s(round(true_us))
        if estimate is not None:
            errors.append((now - start, (estimate - now) * 1e3))
        time.sleep(0.1)
    rate = robot.health().link.clock_rate or 0.0
    pauses = len(clock_origins(endpoint)) - 1
    late = [abs(e) for t, e in errors if t >= sync_seconds / 2]
    return {
        "mock_clock_pauses": pauses,
        "timesync_offset_error_ms": abs(errors[-1][1]),
        "timesync_offset_error_max_late_ms": max(late),
        "timesync_rate_error_ppm": (rate / (1 + CLOCK_DRIFT_PPM * 1e-6) - 1) * 1e6,
    }


def socat_rtt(count: int) -> float | None:
    socat = shutil.which("socat")
    if socat is None:
        return None
    mock = MockEndpoint("mock:paper-1?seed=1&rtf=1")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [socat, f"TCP-LISTEN:{port},bind=127.0.0.1,reuseaddr", f"FILE:{mock.link_path},raw,echo=0"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(0.3)  # let socat listen (a probe connection would be the one it serves)
        with open_robot(f"socket://127.0.0.1:{port}") as robot:
            return statistics.median(round_trips(robot, count)) * 1e3
    finally:
        proc.terminate()
        proc.wait(5)
        mock.close()


def modbus_mock(kind: str, rtf: float) -> tuple[MockEndpoint, str]:
    """A mock serving Modbus RTU on its pty or TCP on 127.0.0.1, and the URL that reaches it."""
    if kind == "rtu":
        mock = MockEndpoint(f"mock:paper-1?seed=1&rtf={rtf:g}&modbus")
        return mock, f"modbus-rtu:{mock.link_path}"
    mock = MockEndpoint(f"mock:paper-1?seed=1&rtf={rtf:g}&modbus_tcp=127.0.0.1:0")
    return mock, f"modbus-tcp://{mock.port_path}"


def sonar_rate(url: str, seconds: float) -> tuple[float, int]:
    """Sonar readings delivered per device second, and frames lost, over ``seconds``."""
    with open_robot(url) as robot:
        readings: list[SonarReading] = []
        robot.subscribe(readings.append, [SonarReading])
        time.sleep(seconds)
        lost = robot.health().link.frames_lost
    span_s = (readings[-1].device_time_us - readings[0].device_time_us) / 1e6
    return (len(readings) - 1) / span_s, lost


def modbus_figures(kind: str, count: int, sonar_seconds: float) -> dict[str, float | int]:
    mock, url = modbus_mock(kind, 1)
    try:
        with open_robot(url) as robot:
            rtts = round_trips(robot, count)
    finally:
        mock.close()
    mock, url = modbus_mock(kind, 10)
    try:
        rate, lost = sonar_rate(url, sonar_seconds)
    finally:
        mock.close()
    return {
        f"modbus_{kind}_rtt_median_ms": statistics.median(rtts) * 1e3,
        f"modbus_{kind}_rtt_p99_ms": percentile(rtts, 0.99) * 1e3,
        f"modbus_{kind}_sonar_rate_hz": rate,
        f"modbus_{kind}_frames_lost": lost,
    }


QUICK = {"commands": 300, "sync_seconds": 3.0, "sonar_seconds": 1.5}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--commands", type=int, default=2000, help="round trips to time")
    parser.add_argument("--sync-seconds", type=float, default=10.0, help="time-sync run length")
    parser.add_argument("--sonar-seconds", type=float, default=3.0, help="sonar-rate run length")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.commands < 10 or args.sync_seconds < 1 or args.sonar_seconds < 1:
        raise BenchError(
            "--commands >= 10, --sync-seconds >= 1 and --sonar-seconds >= 1 are needed"
        )
    with open_robot("mock:paper-1?seed=1&rtf=1") as robot:
        rtts = round_trips(robot, args.commands)
        retries = robot.health().link.retries
    result: dict[str, float | int | None] = {
        "rtt_median_ms": statistics.median(rtts) * 1e3,
        "rtt_p99_ms": percentile(rtts, 0.99) * 1e3,
        "rtt_max_ms": max(rtts) * 1e3,
        "commands": args.commands,
        "retries": retries,
    }
    result.update(sync_errors(args.sync_seconds))
    result["sync_seconds"] = args.sync_seconds
    result["rtt_socat_median_ms"] = socat_rtt(min(args.commands, 500))
    result["sonar_rate_hz"], result["frames_lost"] = sonar_rate(
        "mock:paper-1?seed=1&rtf=10", args.sonar_seconds
    )
    for kind in ("rtu", "tcp"):
        result.update(modbus_figures(kind, min(args.commands, 1000), args.sonar_seconds))
    result.update(modbus_sync_errors(args.sync_seconds))
    for key, value in result.items():
        if isinstance(value, float):
            result[key] = round(value, 4)
    return result
