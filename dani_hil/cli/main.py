"""`dani-hil` top-level command: dispatches to sub-command modules, imported lazily.

Each sub-command lives in ``dani_hil.cli.<module>`` and exposes ``main(argv) -> int``. Importing
it only when chosen keeps ``dani-hil --help`` fast (filterpy alone takes over a second).
"""

from __future__ import annotations

import faulthandler
import importlib
import signal
import sys
from collections.abc import Sequence

from dani_hil import __version__
from dani_hil.cli.common import OneLineParser

# name -> (module, one-line help). Later issues register their sub-commands here.
COMMANDS: dict[str, tuple[str, str]] = {
    "ports": ("dani_hil.cli.ports", "list serial ports (VID:PID, serial number, by-id path)"),
    "probe": ("dani_hil.cli.probe", "connect to a robot URL, print device info and link health"),
    "check": ("dani_hil.cli.check", "conformance run of a device against PROTOCOL.md (pass/fail)"),
    "mock": ("dani_hil.cli.mock", "run the emulated robot on a pty (python -m mock_device)"),
    "protocol": ("dani_hil.cli.protocol", "decode/encode protocol byte streams as JSON lines"),
    "map": ("dani_hil.cli.map", "show, convert and evaluate saved occupancy maps"),
    "run": ("dani_hil.cli.run", "run a mission: static sweep map, then map, plan, drive to a goal"),
    "replay": ("dani_hil.cli.replay", "replay a recorded session (MCAP): map, counts, --info"),
    "monitor": ("dani_hil.cli.monitor", "terminal UI: telemetry, live map, teleop, e-stop"),
    "calibrate": ("dani_hil.cli.calibrate", "calibrate odometry (UMBmark) or the sonar (Fig. 5)"),
    "fleet": ("dani_hil.cli.fleet", "many robots, one map over Zenoh: merge, up (docs/fleet.md)"),
}


def version_text() -> str:
    """The package version, and the protocol version and schema hash that a firmware's
    HELLO_ACK must carry for the link to come up."""
    from dani_hil.protocol.messages import PROTOCOL_VERSION, SCHEMA_HASH

    return (
        f"dani-hil {__version__}\n"
        f"protocol version {PROTOCOL_VERSION}, schema hash 0x{SCHEMA_HASH:08X} "
        "(a firmware's HELLO_ACK must carry both)"
    )


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog="dani-hil",
        description="Hardware-in-the-loop bridge and driver for DaNI-class sonar robots.",
    )
    parser.add_argument(
        "--version",
        action="version",
        version=version_text(),
        help="print the package version and the protocol a firmware must speak, then exit",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    if argv is None and hasattr(signal, "SIGUSR1"):
        # `kill -USR1 PID` prints every thread's stack to stderr: what a hung run waits for
        faulthandler.register(signal.SIGUSR1, all_threads=True)
    args = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    if not args or args[0].startswith("-"):
        parser.parse_args(args)  # handles --help / --version / bad options
        parser.print_help()
        return 0 if not args else 2
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        parser.error(f"unknown command {name!r} (choose from {', '.join(COMMANDS)})")
    module = importlib.import_module(COMMANDS[name][0])
    result: int = module.main(rest)
    return result


if __name__ == "__main__":
    raise SystemExit(main())
