"""The firmware on a simulated ATmega2560 (scripts/avr_robot): real subprocess, real pty.

simavr runs the board's ELF; its UART is a pty and a model drives the encoder and sonar pins
and reads the motor PWM. Also: the AVR C tests fail when a vector is wrong.
"""

from __future__ import annotations

import json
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
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from dani_hil.protocol import SCHEMA_HASH, Decoder, Frame, encode
from dani_hil.protocol.messages import Arm, Hello, MotorCmd, Sonar

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "scripts" / "avr_robot"
FIRMWARE = ROOT / "firmware_proto"
WALL_MM = 1234
FAILSAFE_US = 250_000

pytestmark = pytest.mark.skipif(
    shutil.which("avr-gcc") is None or not Path("/usr/include/simavr/sim_avr.h").exists(),
    reason="avr-gcc or libsimavr-dev not installed (scripts/ensure_tools installs them)",
)

MOTORS = re.compile(r"MOTORS t_us=(\d+) left=(-?\d+) right=(-?\d+) since_rx_us=(\d+)")


@dataclass
class SimRobot:
    proc: subprocess.Popen[str]
    port: str
    stderr_path: Path

    def motor_lines(self) -> list[tuple[int, int, int, int]]:
        text = self.stderr_path.read_text()
        return [tuple(int(g) for g in m.groups()) for m in MOTORS.finditer(text)]  # type: ignore[misc]


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> Iterator[SimRobot]:
    err = tmp_path_factory.mktemp("avr") / "stderr.txt"
    with err.open("w") as err_file:
        proc = subprocess.Popen(
            [str(SCRIPT), "--wall-mm", str(WALL_MM), "--stack"],
            stdout=subprocess.PIPE,
            stderr=err_file,
            text=True,
        )
    assert proc.stdout is not None
    first = proc.stdout.readline()  # builds first when needed: no timeout beyond the test's
    assert first.startswith("PORT "), (first, err.read_text())
    sim = SimRobot(proc, first.split()[1], err)
    yield sim
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=20) == 0, err.read_text()
    assert re.search(r"atmega2560: RAM \d+ B static \+ \d+ B deepest stack", err.read_text())


def open_raw(port: str) -> int:
    fd = os.open(port, os.O_RDWR | os.O_NOCTTY)
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    attrs[3] &= ~termios.ECHO
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    return fd


def read_frames(fd: int, seconds: float) -> list[Frame]:
    decoder = Decoder()
    frames: list[Frame] = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        ready, _, _ = select.select([fd], [], [], left)
        if ready:
            frames += [f for f in decoder.feed(os.read(fd, 4096)) if isinstance(f, Frame)]
    return frames


def test_probe_passes_against_the_simulated_mega(robot: SimRobot) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "probe", robot.port, "--seconds", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    device, health = (json.loads(line) for line in result.stdout.splitlines())
    assert device["device"]["device_name"] == "dani-avr"
    assert device["device"]["ticks_per_rev"] == 1440
    link = health["health"]["link"]
    assert link["state"] == "linked" and link["rx_frames"] > 10 and not link["bad_frames"]


def test_sonar_hears_the_wall_and_the_failsafe_stops_the_pwm(robot: SimRobot) -> None:
    fd = open_raw(robot.port)
    try:
        os.write(fd, encode(Hello(protocol_version=1, schema_hash=SCHEMA_HASH), 0))
        os.write(fd, encode(Arm(), 1))
        seen = len(robot.motor_lines())
        for seq in range(2, 6):  # 0.1 s of commands, then silence
            os.write(fd, encode(MotorCmd(left_mrad_s=4000, right_mrad_s=-2000), seq))
            time.sleep(0.025)
        frames = read_frames(fd, 1.5)
    finally:
        os.close(fd)
    sonar = [f.message for f in frames if isinstance(f.message, Sonar)]
    assert len(sonar) >= 5
    # 1234 mm at 343 m/s, timed in 4 us steps by the pin-change interrupt: within 2 mm
    assert all(s.status == 0 and abs(s.range_mm - WALL_MM) <= 2 for s in sonar), sonar
    lines = robot.motor_lines()[seen:]
    assert lines, "the motors never moved"
    driven = [line for line in lines if line[1] != 0]
    # half of full scale (8000 mrad/s) forward on the left, a quarter backward on the right
    assert driven and driven[0][1] == 128 and driven[0][2] == -64, lines
    stop = next(line for line in lines if line[1] == 0 and line[2] == 0)
    # on the device's clock: the last byte in, then FAILSAFE_TIMEOUT_MS, then the next poll
    assert FAILSAFE_US <= stop[3] <= FAILSAFE_US + 3_000, stop


def test_avr_tests_fail_on_a_wrong_vector(tmp_path: Path) -> None:
    subprocess.run(
        ["make", "-s", "-C", str(FIRMWARE), "avr", "build/avr_run"], check=True, capture_output=True
    )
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
