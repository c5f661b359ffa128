"""The mock a host starts for a mock: URL: gone right after its host, leaving nothing behind,
and a mock that cannot start says why (its exit code and its error line)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from dani_hil.cli.main import main as cli_main
from mock_device.lifetime import wait_until_gone

_HOST = """
import sys, time
from dani_hil.transport.mock import MockEndpoint
mock = MockEndpoint("mock:paper-1?seed=1&rtf=5")
print(mock.process.pid, mock.link_path, flush=True)
time.sleep(120)
"""


def _gone(pid: int) -> bool:
    """The process has exited (gone, or a zombie nobody reaped yet)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except FileNotFoundError:
        return True


def test_the_watch_wakes_when_the_process_exits_not_at_a_poll() -> None:
    child = subprocess.Popen(["sleep", "60"])
    woke = threading.Event()

    def watch() -> None:
        # A poll would never end: still_there() stays true and the poll period is an hour.
        wait_until_gone(child.pid, lambda: True, poll_s=3600)
        woke.set()

    threading.Thread(target=watch, daemon=True).start()
    try:
        assert not woke.wait(0.2)  # waits while the process lives
        child.kill()
        assert woke.wait(30), "the watch did not wake when the process exited"
    finally:
        child.kill()
        child.wait()


def test_a_host_killed_outright_leaves_no_mock_and_no_files() -> None:
    host = subprocess.Popen(
        [sys.executable, "-c", _HOST], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True
    )
    assert host.stdout is not None
    pid_text, link = host.stdout.readline().split()
    mock_pid, folder = int(pid_text), Path(link).parent
    try:
        assert Path(link).is_symlink() and not _gone(mock_pid)
        assert sorted(os.listdir(folder)) == ["link"]  # its stderr file is already unlinked
        killed = time.monotonic()
        host.kill()
        host.wait(timeout=10)
        deadline = killed + 20
        while not _gone(mock_pid) and time.monotonic() < deadline:
            time.sleep(0.01)
        lifetime_s = time.monotonic() - killed
        assert _gone(mock_pid), "the mock outlived its host"
        deadline = time.monotonic() + 5
        while folder.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not folder.exists(), f"{folder} left behind: {os.listdir(folder)}"
        print(f"mock gone {lifetime_s:.2f} s after its host's SIGKILL")
    finally:
        if not _gone(mock_pid):
            os.kill(mock_pid, signal.SIGKILL)
        host.stdout.close()


def test_a_mock_that_cannot_start_says_it_exited_and_why(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert cli_main(["probe", "mock:nonexistent-scene"]) == 2
    _, err = capsys.readouterr()
    (line,) = err.splitlines()
    assert "mock device exited before its PORT line (exit code 2: " in line
    assert "no such file or built-in scene" in line and "still running" not in line
