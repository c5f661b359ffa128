"""Helpers shared by the sub-commands: one-line argument errors, and how the commands that
drive the robot take SIGINT and SIGTERM."""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Callable
from types import FrameType
from typing import Any, NoReturn


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one clear line on stderr and exit code 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def fail(prog: str, message: str, code: int = 2) -> int:
    """Print one error line for ``prog`` and return the exit code to use."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    return code


class StopOnSignals:
    """SIGINT and SIGTERM for a command that drives the robot. The first signal calls
    ``request`` (it sets a flag that the command's loop reads: the loop then stops the motors and
    ends as on Ctrl-C), unless ``raise_now()`` says the command waits where raising is safe
    (connecting, a prompt); a second one raises KeyboardInterrupt (a loop stuck while stopping).
    Not KeyboardInterrupt at once: Python raises it between any two bytecodes of the main thread,
    which can leave a lock taken (a queue's, the logging handler's) and hang the shutdown; CI saw
    a run hang after Ctrl-C. ``request`` runs inside the handler, so it must take no lock."""

    def __init__(
        self, request: Callable[[], None], raise_now: Callable[[], bool] = lambda: False
    ) -> None:
        self._request = request
        self._raise_now = raise_now
        self.received = False
        self._previous: dict[int, Any] = {}  # what signal.signal returned: restored on exit

    def __enter__(self) -> StopOnSignals:
        if sys.platform != "win32":
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)

    def _handle(self, _signum: int, _frame: FrameType | None) -> None:
        if self.received or self._raise_now():
            self.received = True
            raise KeyboardInterrupt
        self.received = True
        self._request()
