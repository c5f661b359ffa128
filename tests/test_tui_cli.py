"""`dani-hil monitor` argument and environment errors: one line on stderr, exit 2."""

from __future__ import annotations

import subprocess
import sys


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "dani_hil.cli.main", "monitor", *args],
        capture_output=True,
        text=True,
        timeout=60,
        stdin=subprocess.DEVNULL,
    )


def test_missing_port_is_one_line_and_exit_2() -> None:
    result = run()
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "--port" in result.stderr


def test_without_a_terminal_it_says_so() -> None:
    result = run("--port", "mock:paper-1?seed=1")
    assert result.returncode == 2
    assert (
        result.stderr
        == "dani-hil monitor: error: the monitor is interactive: run it in a terminal\n"
    )


def test_in_a_real_terminal_it_links_shows_and_q_exits(tmp_path) -> None:
    """The whole CLI on a pty (as in a terminal) against the mock: screen up, q leaves."""
    import os
    import select
    import time

    primary, secondary = os.openpty()
    env = {
        **os.environ,
        "TERM": "xterm-256color",
        "COLORTERM": "truecolor",
        "COLUMNS": "120",
        "LINES": "40",
    }
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dani_hil.cli.main",
            "monitor",
            "--port",
            "mock:paper-1?seed=1&rtf=1",
            "--out",
            str(tmp_path),
        ],
        stdin=secondary,
        stdout=secondary,
        stderr=secondary,
        env=env,
        close_fds=True,
    )
    os.close(secondary)
    seen = b""

    def read_until(needle: bytes, timeout_s: float) -> bool:
        nonlocal seen
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([primary], [], [], 0.2)
            if ready:
                try:
                    seen += os.read(primary, 65536)
                except OSError:  # EIO: the child closed the terminal
                    return needle in seen
            if needle in seen:
                return True
        return False

    try:
        assert read_until(b"connected", 30.0), seen[-2000:]
        assert read_until(b"linked to", 10.0)
        os.write(primary, b"q")
        deadline = time.monotonic() + 15.0
        while proc.poll() is None and time.monotonic() < deadline:
            read_until(b"\0never", 0.2)  # keep draining: a full pty would block the app
        assert proc.returncode == 0, seen[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(primary)
