"""`dani-hil check` against the mock with each firmware (real subprocesses, real ptys)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mock_device.firmwares import FIRMWARES


def check(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "check", *args],
        capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL, check=False,
    )  # fmt: skip


@pytest.mark.parametrize("firmware", FIRMWARES)
def test_check_passes_every_row_on_the_mock(firmware: str) -> None:
    motion = ["--allow-motion"] if firmware == "c" else []
    done = check(f"mock:paper-1?firmware={firmware}&rtf=4", "--json", *motion)
    report = json.loads(done.stdout)
    failed = [r for r in report["rows"] if r["passed"] is False]
    assert done.returncode == 0 and report["passed"] and not failed, failed
    names = {r["name"] for r in report["rows"]}
    assert {"schema hash", "failsafe timeout", "sweep angles", "corrupt frames counted"} <= names
    assert f"mock-{'c' if firmware == 'c' else 'py'}" in report["rows"][0]["measured"]
    wheels = next(r for r in report["rows"] if r["name"] == "wheels follow MOTOR_CMD")
    assert wheels["passed"] is (True if motion else None)


def test_check_says_the_wheels_stay_still_and_fails_without_a_device() -> None:
    done = check("mock:paper-1?rtf=4&drop=1")  # every frame from the device lost
    assert done.stdout.startswith("motion: the wheels are not driven")
    assert "FAIL  handshake" in done.stdout and done.returncode == 1


def test_check_bad_url_is_one_line_and_exit_2() -> None:
    done = check("mock:no-such-scene")
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
