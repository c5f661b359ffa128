"""Helpers shared by the sub-commands: one-line argument errors, the options every command
spells the same way (``--port URL`` with its ``DANI_HIL_PORT`` default, ``-v``, ``--set
NAME=VALUE`` and ``--list-settings`` for the mission settings), colour that honours
``NO_COLOR``, and how the commands that drive the robot take SIGINT and SIGTERM."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any, NoReturn

from dani_hil.errors import ConfigError

PORT_ENV = "DANI_HIL_PORT"
PORT_HELP = (
    "the robot, as a URL: /dev/ttyUSB0, serial:///dev/ttyUSB0?baud=115200, "
    "socket://HOST:PORT, rfc2217://HOST:PORT, mock:SCENE?seed=N&rtf=X, replay:FILE.mcap "
    f"(default: ${PORT_ENV})"
)


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one clear line on stderr and exit code 2; its epilog
    (the examples) is printed as written."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def add_port(parser: argparse.ArgumentParser, example: str = "mock:paper-1?rtf=10") -> None:
    """``--port URL``, defaulting to ``$DANI_HIL_PORT``; ``port_of`` reads it back."""
    parser.add_argument(
        "--port", metavar="URL", default=None, help=f"{PORT_HELP}; e.g. --port {example}"
    )


def port_of(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """The robot URL: ``--port``, else ``$DANI_HIL_PORT``; a one-line error when neither."""
    url = args.port or os.environ.get(PORT_ENV, "").strip()
    if not url:
        parser.error(f"--port URL is required (or set {PORT_ENV})")
    args.port = url
    return str(url)


def add_port_or_url(parser: argparse.ArgumentParser, example: str) -> None:
    """``--port URL`` or the URL as the first argument, and ``--baud`` (probe, check);
    ``port_or_url`` reads them back."""
    add_port(parser, example)
    parser.add_argument(
        "url", nargs="?", metavar="URL", help="the robot URL, as --port; e.g. mock:paper-1"
    )
    parser.add_argument(
        "--baud", type=int, default=None, help="baud rate (default 115200); e.g. --baud 57600"
    )


def port_or_url(parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """The robot URL of ``add_port_or_url``'s arguments (a one-line error for two different
    ones, or none and no ``$DANI_HIL_PORT``); ``args.port`` and ``args.url`` both hold it."""
    if args.url and args.port and args.url != args.port:
        parser.error(f"two robots named: {args.url!r} and --port {args.port!r}")
    args.port = args.port or args.url
    args.url = port_of(parser, args)
    return str(args.url)


def add_verbose(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="log progress to stderr (-vv: debug detail); e.g. -v",
    )


def setup_logging(prog: str, verbose: int) -> None:
    """Warnings only by default, info with -v, debug with -vv; each line names the command."""
    level = logging.WARNING if verbose <= 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, format=f"{prog}: %(message)s", stream=sys.stderr)


def use_colour(mode: str, stream: Any = None) -> bool:
    """``--color auto|always|never``: auto is a terminal without ``NO_COLOR`` set
    (https://no-color.org: any non-empty value)."""
    if mode == "always":
        return True
    if mode == "never" or os.environ.get("NO_COLOR", ""):
        return False
    target = sys.stdout if stream is None else stream
    return bool(getattr(target, "isatty", lambda: False)())


def add_settings_options(parser: argparse.ArgumentParser, set_help: str) -> None:
    """``--set NAME=VALUE`` (repeatable; ``set_help`` says what it changes) and
    ``--list-settings``: the mission settings by dotted name (``parse_settings``)."""
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help=set_help)
    parser.add_argument(
        "--list-settings",
        action=_ListSettings,
        help="print the mission settings (name, default, unit, range, help) and exit; "
        f"e.g. {parser.prog} --list-settings",
    )


class _ListSettings(argparse.Action):
    """``--list-settings``: the settings table (``dani_hil.mission.settings``), then exit 0."""

    def __init__(self, option_strings: Sequence[str], dest: str, **kwargs: Any) -> None:
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser: argparse.ArgumentParser, *_args: object) -> None:
        from dani_hil.mission.settings import settings_help

        print(settings_help(), flush=True)
        parser.exit(0)


def parse_settings(items: Sequence[str]) -> dict[str, Any]:
    """``NAME=VALUE`` pairs to a dict, VALUE read as JSON (a bare word stays a string)."""
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise ConfigError(f"--set {item!r}: expected NAME=VALUE")
        try:
            out[name] = json.loads(text)
        except json.JSONDecodeError:
            out[name] = text
    return out


def fail(prog: str, message: str, code: int = 2) -> int:
    """Print one error line for ``prog`` and return the exit code to use."""
    sys.stderr.write(f"{prog}: error: {message}\n")
    return code


#: A command still running this long after SIGINT/SIGTERM is ended hard (StopOnSignals).
HARD_EXIT_AFTER_S = 5.0


class StopOnSignals:
    """SIGINT and SIGTERM for a command that drives the robot. The first signal calls
    ``request`` (it sets a flag that the command's loop reads: the loop then stops the motors and
    ends as on Ctrl-C), unless ``raise_now()`` says the command waits where raising is safe
    (connecting, a prompt); a second one raises KeyboardInterrupt (a loop stuck while stopping).
    Not KeyboardInterrupt at once: Python raises it between any two bytecodes of the main thread,
    which can leave a lock taken (a queue's, the logging handler's) and hang the shutdown; CI saw
    a run hang after Ctrl-C. ``request`` runs inside the handler, so it must take no lock.

    The last resort: a command still running ``hard_exit_after_s`` after the first signal (a
    deadlock: the main thread blocked where no handler runs) is ended with one line and exit
    code 128 + the signal; the firmware's failsafe stops the motors once commands stop. The
    handler wakes that watchdog through a pipe (``os.write`` takes no lock)."""

    def __init__(
        self,
        request: Callable[[], None],
        raise_now: Callable[[], bool] = lambda: False,
        hard_exit_after_s: float = HARD_EXIT_AFTER_S,
        prog: str = "dani-hil",
    ) -> None:
        self._request = request
        self._raise_now = raise_now
        self._hard_exit_after_s = hard_exit_after_s
        self._prog = prog
        self.received = False
        self._previous: dict[int, Any] = {}  # what signal.signal returned: restored on exit
        self._wake: int | None = None  # the watchdog pipe's write end
        self._ended = False  # the command left the with block

    def __enter__(self) -> StopOnSignals:
        if sys.platform != "win32":
            read_end, self._wake = os.pipe()
            threading.Thread(
                target=self._watchdog, args=(read_end,), name="signal-watchdog", daemon=True
            ).start()
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        self._ended = True
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)
        if self._wake is not None:
            with contextlib.suppress(OSError):  # a watchdog that took a signal has closed it
                os.write(self._wake, b"\0")  # ends the watchdog: the command ended by itself
            os.close(self._wake)
            self._wake = None

    def _watchdog(self, read_end: int) -> None:
        try:
            first = os.read(read_end, 1)
        finally:
            os.close(read_end)
        if not first or first == b"\0":
            return
        time.sleep(self._hard_exit_after_s)
        if self._ended:
            return
        signum = first[0]
        sys.stderr.write(
            f"{self._prog}: error: still running {self._hard_exit_after_s:g} s after "
            f"{signal.Signals(signum).name}: ended hard (motors: the firmware failsafe)\n"
        )
        sys.stderr.flush()
        os._exit(128 + signum)

    def _handle(self, signum: int, _frame: FrameType | None) -> None:
        if not self.received and self._wake is not None:
            with contextlib.suppress(OSError):
                os.write(self._wake, bytes([signum]))
        if self.received or self._raise_now():
            self.received = True
            raise KeyboardInterrupt
        self.received = True
        self._request()
