"""A `dani-hil` command in a real terminal (a pty) for the tests: what a user sees, keys typed,
and the screen drained all the time (a pty whose buffer fills blocks the app's writes)."""

from __future__ import annotations

import os
import select
import subprocess
import sys
import time
from pathlib import Path

TERMINAL_ENV = {"TERM": "xterm-256color", "COLORTERM": "truecolor", "COLUMNS": "120", "LINES": "40"}


class Terminal:
    """``python -m dani_hil.cli.main ARGS`` with stdin, stdout and stderr on one pty."""

    def __init__(self, *args: str | Path) -> None:
        self._primary, secondary = os.openpty()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "dani_hil.cli.main", *map(str, args)],
            stdin=secondary,
            stdout=secondary,
            stderr=secondary,
            env={**os.environ, **TERMINAL_ENV},
            close_fds=True,
        )
        os.close(secondary)
        self.seen = b""  # everything the terminal showed

    def read_until(self, needle: bytes, timeout_s: float) -> bool:
        """Read the screen until ``needle`` has shown (True) or ``timeout_s`` passed."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self._primary], [], [], 0.2)
            if ready:
                try:
                    self.seen += os.read(self._primary, 65536)
                except OSError:  # EIO: the child closed the terminal
                    return needle in self.seen
            if needle in self.seen:
                return True
        return False

    def type(self, keys: bytes) -> None:
        os.write(self._primary, keys)

    def wait(self, timeout_s: float) -> int | None:
        """The exit code, reading the screen meanwhile; None if still running after the time."""
        deadline = time.monotonic() + timeout_s
        while self.proc.poll() is None and time.monotonic() < deadline:
            self.read_until(b"\0never", 0.2)
        self.read_until(b"\0never", 0.2)  # what it wrote last
        return self.proc.poll()

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        os.close(self._primary)

    def __enter__(self) -> Terminal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
