"""The top-level CLI, run as a real subprocess like a user would."""

from __future__ import annotations

import subprocess
import sys

from dani_hil import __version__


def dani_hil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", *args],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )


def test_help_lists_subcommands() -> None:
    from dani_hil.cli.main import COMMANDS

    result = dani_hil("--help")
    assert result.returncode == 0
    for name in COMMANDS:
        assert name in result.stdout


def test_version() -> None:
    result = dani_hil("--version")
    assert result.returncode == 0
    from dani_hil.protocol.messages import PROTOCOL_VERSION, SCHEMA_HASH

    first, second = result.stdout.strip().splitlines()
    assert first == f"dani-hil {__version__}"
    assert f"protocol version {PROTOCOL_VERSION}" in second
    assert f"schema hash 0x{SCHEMA_HASH:08X}" in second


def test_unknown_command_is_one_line_and_exit_2() -> None:
    result = dani_hil("bogus")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "bogus" in lines[0]


def test_bad_option_is_one_line_and_exit_2() -> None:
    result = dani_hil("--frobnicate")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1


def test_ports_runs() -> None:
    result = dani_hil("ports", "--json")
    assert result.returncode == 0, result.stderr
