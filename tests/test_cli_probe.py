"""`dani-hil probe` as a user runs it: against the mock, and against a port that is not there."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def probe(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "probe", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_probe_prints_device_info_and_health() -> None:
    result = probe("mock:paper-1?rtf=4", "--seconds", "0.3")
    assert result.returncode == 0, result.stderr
    device, health = (json.loads(line) for line in result.stdout.splitlines())
    assert device["device"]["device_name"].startswith("DaNI")
    assert device["device"]["half_wheelbase_m"] > 0
    assert health["health"]["link"]["state"] == "linked"
    assert health["health"]["link"]["rx_frames"] > 10


def test_probe_missing_port_is_one_line_and_exit_1(tmp_path: Path) -> None:
    result = probe(str(tmp_path / "ttyNONE"), "--timeout", "0.3")
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open" in lines[0]


def test_probe_bad_argument_exit_2() -> None:
    result = probe("/dev/null", "--seconds", "-1")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
