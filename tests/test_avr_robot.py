"""The firmware on a simulated AVR (scripts/avr_robot): real subprocess, real pty.

simavr runs the board's ELF (Mega 2560 and Uno); its UART is a pty and a model drives the
encoder, sonar and battery pins and reads the motor and servo PWM. Also: the AVR C tests fail
when a vector is wrong.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import termios
import time
import tty
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from dani_hil.protocol import SCHEMA_HASH, Decoder, Frame, encode
from dani_hil.protocol.messages import Arm, Encoders, Hello, MotorCmd, Sonar, Status
from tests.c_codec import make

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "avr_robot"
FIRMWARE = ROOT / "firmware_proto"
WALL_MM = 1234
FAILSAFE_US = 250_000
UNO_RAM = 2048

pytestmark = pytest.mark.skipif(
    shutil.which("avr-gcc") is None or not Path("/usr/include/simavr/sim_avr.h").exists(),
    reason="avr-gcc or libsimavr-dev not installed (scripts/ensure_tools installs them)",
)

MOTORS = re.compile(r"MOTORS t_us=(\d+) left=(-?\d+) right=(-?\d+) since_rx_us=(\d+)")
SERVO = re.compile(r"SERVO t_us=(\d+) pulse_us=(\d+)")
FULL_SPEED_RAD_S = 8.0  # BOARD_WHEEL_FULL_SPEED_MRAD_S
TICKS_PER_REV = 1440


@dataclass
class SimRobot:
    mcu: str
    proc: subprocess.Popen[str]
    port: str
    stderr_path: Path

    def motor_lines(self) -> list[tuple[int, int, int, int]]:
        text = self.stderr_path.read_text()
        return [(int(a), int(b), int(c), int(d)) for a, b, c, d in MOTORS.findall(text)]

    def servo_pulses(self) -> set[int]:
        return {int(p) for _, p in SERVO.findall(self.stderr_path.read_text())}


@contextmanager
def sim_robot(mcu: str, stderr_path: Path, *args: str) -> Iterator[SimRobot]:
    """scripts/avr_robot as a subprocess: its PORT line, then SIGTERM ends it with status 0."""
    with stderr_path.open("w") as err_file:
        proc = subprocess.Popen(
            [str(SCRIPT), "--mcu", mcu, *args], stdout=subprocess.PIPE, stderr=err_file, text=True
        )
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()  # builds first when needed: no timeout beyond the test's
        assert first.startswith("PORT "), (first, stderr_path.read_text())
        yield SimRobot(mcu, proc, first.split()[1], stderr_path)
    finally:
        proc.send_signal(signal.SIGTERM)
        status = proc.wait(timeout=20)
    assert status == 0, stderr_path.read_text()


@pytest.fixture(scope="module", params=["atmega2560", "atmega328p"])
def robot(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[SimRobot]:
    err = tmp_path_factory.mktemp("avr") / "stderr.txt"
    args = ("--wall-mm", str(WALL_MM), "--stack", "--verbose")
    with sim_robot(request.param, err, *args) as sim:
        yield sim
    # Both boards must fit the Uno's 2 KB with the deepest stack the tests above reached.
    ram = re.search(r"atmega\d+p?: RAM (\d+) B static \+ (\d+) B deepest stack", err.read_text())
    assert ram, err.read_text()
    static, stack = int(ram[1]), int(ram[2])
    assert stack > 200 and static + stack <= UNO_RAM, (static, stack)


def open_raw(port: str) -> int:
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    return fd


def read_frames_until(
    fd: int, done: Callable[[list[Frame]], bool], timeout_s: float = 60.0
) -> list[Frame]:
    """Frames from the device until `done(frames)` (device time, not wall time, decides)."""
    decoder = Decoder()
    frames: list[Frame] = []
    end = time.monotonic() + timeout_s
    while not done(frames):
        left = end - time.monotonic()
        assert left > 0, f"timed out after {len(frames)} frames"
        ready, _, _ = select.select([fd], [], [], min(left, 0.2))
        if ready:
            frames += [f for f in decoder.feed(os.read(fd, 4096)) if isinstance(f, Frame)]
    return frames


def test_probe_passes_against_the_simulated_board(robot: SimRobot) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "probe", robot.port, "--seconds", "1"],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    device, health = (json.loads(line) for line in result.stdout.splitlines())
    assert device["device"]["device_name"] == "dani-avr"
    assert device["device"]["ticks_per_rev"] == TICKS_PER_REV
    link = health["health"]["link"]
    # The pty holds what the board sent before probe opened it; the first frame may be cut.
    assert link["state"] == "linked" and link["rx_frames"] > 10, link
    assert sum(link["bad_frames"].values()) <= 1, link


def test_wheels_encoders_sonar_servo_battery_and_failsafe(robot: SimRobot) -> None:
    seen = len(robot.motor_lines())
    fd = open_raw(robot.port)
    try:
        os.write(fd, encode(Hello(protocol_version=1, schema_hash=SCHEMA_HASH), 0))
        os.write(fd, encode(Arm(), 1))
        for seq in range(2, 6):  # 0.1 s of commands, then silence
            os.write(fd, encode(MotorCmd(left_mrad_s=4000, right_mrad_s=-2000), seq))
            time.sleep(0.025)

        def stopped_and_heard(frames: list[Frame]) -> bool:
            lines = robot.motor_lines()[seen:]
            sonar = sum(isinstance(f.message, Sonar) for f in frames)
            return sonar >= 8 and any(line[1] == 0 and line[2] == 0 for line in lines[1:])

        frames = read_frames_until(fd, stopped_and_heard)
        frames += read_frames_until(fd, lambda more: len(more) >= 20)  # encoders after the stop
    finally:
        os.close(fd)
    lines = robot.motor_lines()[seen:]
    driven = [line for line in lines if line[1] != 0]
    # half of full scale (8000 mrad/s) forward on the left, a quarter backward on the right
    assert driven and driven[0][1] == 128 and driven[0][2] == -64, lines
    stop = next(line for line in lines if line[0] > driven[0][0] and line[1] == 0 and line[2] == 0)
    # On the device's clock, from the last byte into the simulated UART's 64-byte FIFO (commands
    # that queued there reach the firmware up to 5.6 ms later at 115200 baud), then
    # FAILSAFE_TIMEOUT_MS; the firmware wakes for the deadline itself.
    assert FAILSAFE_US <= stop[3] <= FAILSAFE_US + 6_000, stop

    # The encoders count what the model turned while the PWM was on, in both directions.
    drive_s = (stop[0] - driven[0][0]) * 1e-6
    per_rad = TICKS_PER_REV / (2 * math.pi)
    expect_left = 128 / 255 * FULL_SPEED_RAD_S * per_rad * drive_s
    expect_right = -64 / 255 * FULL_SPEED_RAD_S * per_rad * drive_s
    last = [f.message for f in frames if isinstance(f.message, Encoders)][-1]
    assert abs(last.left_ticks - expect_left) <= 0.02 * abs(expect_left) + 3, (last, expect_left)
    assert abs(last.right_ticks - expect_right) <= 0.02 * abs(expect_right) + 3, (
        last,
        expect_right,
    )

    # 1234 mm at 343 m/s, timed in 4 us steps by the pin-change interrupt, which another
    # interrupt (UART, encoder: under 10 us) may delay: within 3 mm.
    sonar = [f.message for f in frames if isinstance(f.message, Sonar)]
    assert all(s.status == 0 and abs(s.range_mm - WALL_MM) <= 3 for s in sonar), sonar
    # The servo pulse follows the sweep: 1500 us + 500 us per 90 degrees.
    pulses = robot.servo_pulses()
    for s in sonar:
        angle = s.servo_angle_cdeg
        assert 1500 + int(abs(angle) * 500 // 9000) * (1 if angle >= 0 else -1) in pulses, angle
    assert len({s.servo_angle_cdeg for s in sonar}) >= 4

    # 12 V through the 15 V full-scale divider and a 10-bit ADC.
    status = [f.message for f in frames if isinstance(f.message, Status)]
    assert status and all(abs(m.battery_mv - 12000) <= 20 for m in status), status


@pytest.mark.parametrize(
    ("mcu", "sonar", "wall_mm", "status", "range_mm"),
    [("atmega328p", "hcsr04", 800, 0, 800), ("atmega2560", "ping", 0, 1, 3000)],
)
def test_sonar_wiring_and_no_echo(
    tmp_path: Path, mcu: str, sonar: str, wall_mm: int, status: int, range_mm: int
) -> None:
    """HC-SR04 (TRIG and ECHO pins) hears its wall; with nothing to hear, NO_ECHO at max range."""
    args = ("--sonar", sonar, "--wall-mm", str(wall_mm))
    with sim_robot(mcu, tmp_path / "stderr.txt", *args) as sim:
        fd = open_raw(sim.port)
        try:
            os.write(fd, encode(Hello(protocol_version=1, schema_hash=SCHEMA_HASH), 0))
            frames = read_frames_until(
                fd, lambda fs: sum(isinstance(f.message, Sonar) for f in fs) >= 4
            )
        finally:
            os.close(fd)
    readings = [f.message for f in frames if isinstance(f.message, Sonar)]
    assert all(r.status == status and abs(r.range_mm - range_mm) <= 3 for r in readings), readings


@pytest.mark.skipif(
    importlib.util.find_spec("dani_hil.cli.check") is None, reason="dani-hil check not in this tree"
)
def test_check_passes_against_the_simulated_mega(tmp_path: Path) -> None:
    """The conformance run a firmware author points at a new board, wheels included."""
    with sim_robot("atmega2560", tmp_path / "stderr.txt", "--wall-mm", str(WALL_MM)) as sim:
        result = subprocess.run(
            [sys.executable, "-m", "dani_hil.cli.main", "check", sim.port, "--allow-motion"],
            capture_output=True,
            text=True,
            timeout=300,
            check=False,
        )
    assert result.returncode == 0, result.stdout + result.stderr
    failed = [line for line in result.stdout.splitlines() if line.startswith("FAIL")]
    assert not failed, result.stdout


def test_avr_tests_fail_on_a_wrong_vector(tmp_path: Path) -> None:
    make("avr", "build/avr_run")
    text = (FIRMWARE / "vectors" / "messages.vec").read_text()
    wrong = tmp_path / "wrong.vec"
    wrong.write_text(text.replace('"seq": 240, "msg": "HELLO"', '"seq": 241, "msg": "HELLO"', 1))
    result = subprocess.run(
        [
            str(FIRMWARE / "build" / "avr_run"),
            str(FIRMWARE / "build/avr/test_dani_proto.elf"),
            str(wrong),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert "hello_typical" in result.stderr + result.stdout
    assert re.search(r"[1-9]\d* failures", result.stdout)
