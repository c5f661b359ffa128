"""`dani-hil probe URL`: connect, print what the device says about itself and the link health.

The first thing to run on a new cable or robot: it shows whether the handshake works (and if
not, the one-line reason: nothing received, noise at a wrong baud rate, a protocol version or
schema hash that differs), then the link counters after --seconds of traffic.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Sequence
from typing import Any

from dani_hil.cli.common import (
    OneLineParser,
    add_port_or_url,
    add_verbose,
    fail,
    port_or_url,
    setup_logging,
)
from dani_hil.errors import ConfigError, DaniHilError

PROG = "dani-hil probe"


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, int | float | str | bool) or value is None:
        return value
    if hasattr(value, "value"):  # enums
        return _plain(value.value)
    return str(value)


EXAMPLES = """examples:
  dani-hil probe --port /dev/serial/by-id/usb-FTDI_FT232R_A10K1234-if00-port0
  dani-hil probe --port mock:paper-1 --seconds 3
  DANI_HIL_PORT=socket://192.168.1.20:4000 dani-hil probe
  dani-hil probe /dev/ttyUSB0 --baud 57600      (the URL as the first argument works too)
"""


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0], epilog=EXAMPLES)
    add_port_or_url(parser, "/dev/ttyUSB0")
    parser.add_argument(
        "--seconds", type=float, default=1.0, help="traffic to watch (default 1); e.g. --seconds 5"
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=5.0,
        help="connect timeout, s (default 5); e.g. --timeout 10",
    )
    add_verbose(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    port_or_url(parser, args)
    setup_logging(PROG, args.verbose)
    if args.seconds < 0 or args.timeout <= 0:
        return fail(PROG, "--seconds must be >= 0 and --timeout > 0")
    from dani_hil.driver import open_robot  # after argument checks: keeps errors quick

    try:
        with open_robot(args.url, baudrate=args.baud, connect_timeout_s=args.timeout) as robot:
            print(json.dumps({"device": _plain(robot.info)}))
            time.sleep(args.seconds)
            health = robot.health()
            print(json.dumps({"health": _plain(health)}))
    except ConfigError as exc:  # the URL or an option: the user's to fix, not the link's
        return fail(PROG, str(exc), code=2)
    except DaniHilError as exc:
        return fail(PROG, str(exc), code=1)
    return 0
