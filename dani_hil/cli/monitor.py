"""`dani-hil monitor --port URL`: the terminal UI with teleop and no autonomy.

Drive with the arrow keys, watch telemetry and the map being built; space is the e-stop.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Sequence
from pathlib import Path

from dani_hil.cli.common import OneLineParser, add_port, add_verbose, fail, port_of
from dani_hil.cli.foxglove_option import add_foxglove_argument, open_live, with_live
from dani_hil.errors import ConfigError, DaniHilError

EXAMPLES = """examples:
  dani-hil monitor --port /dev/ttyUSB0 --config robot.toml
  dani-hil monitor --port mock:paper-2?rtf=1 --record teleop.mcap
  dani-hil monitor --port replay:out/run1/session.mcap --no-map
"""


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog="dani-hil monitor", description=__doc__.splitlines()[0], epilog=EXAMPLES
    )
    add_port(parser, "mock:paper-2?rtf=1")
    parser.add_argument(
        "--config",
        metavar="TOML",
        help="robot configuration overriding HELLO_ACK; e.g. --config robot.toml",
    )
    parser.add_argument(
        "--out",
        metavar="DIR",
        default="out/monitor",
        help="where s saves the map files (default: out/monitor); e.g. --out maps/lab",
    )
    parser.add_argument(
        "--no-map", action="store_true", help="telemetry only, no live map; e.g. --no-map"
    )
    parser.add_argument(
        "--record",
        type=Path,
        metavar="FILE.mcap",
        help="record the session; e.g. --record teleop.mcap",
    )
    add_foxglove_argument(parser)
    parser.add_argument(
        "--connect-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="seconds to wait for the first link (default 10); e.g. --connect-timeout 30",
    )
    add_verbose(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    port_of(parser, args)
    prog = "dani-hil monitor"
    if not (sys.stdin.isatty() and sys.stdout.isatty()):
        return fail(prog, "the monitor is interactive: run it in a terminal")
    # Imported here: textual and the driver are not needed for --help or argument errors.
    from dani_hil.driver import open_robot
    from dani_hil.robot.config import load_robot_config, robot_config_for
    from dani_hil.tui.app import create_app
    from dani_hil.tui.monitor import MonitorController

    # the screen is the TUI's: -v logs go to monitor.log in --out, not over the display
    if args.verbose:
        Path(args.out).mkdir(parents=True, exist_ok=True)
    logging.basicConfig(
        level=logging.WARNING if not args.verbose else logging.INFO,
        filename=str(Path(args.out) / "monitor.log") if args.verbose else None,
        format=f"{prog}: %(asctime)s %(message)s",
    )
    recorder = live = None
    try:
        if args.config:
            load_robot_config(args.config)  # a bad file fails before anything is opened
        live = open_live(args.foxglove, prog)
        if args.record is not None:
            from dani_hil.recording.recorder import recorder_for_cli

            recorder = recorder_for_cli(args.record, None, args.port, prog)
        recorder = with_live(live, recorder, url=args.port, command=prog)
        opener = open_robot if recorder is None else recorder.open_robot
        robot = opener(args.port, connect_timeout_s=args.connect_timeout)
    except ConfigError as exc:  # a bad --config, --record or URL: exit 2 as every command
        return fail(prog, str(exc), 2)
    except DaniHilError as exc:
        for opened in (recorder, live):
            if opened is not None:
                opened.close()
        return fail(prog, str(exc), 1)
    try:
        # as `dani-hil run`: HELLO_ACK over the defaults, then the file over that; the teleop
        # drives with this config (the driver keeps HELLO_ACK's geometry and the device's limit)
        config = robot_config_for(robot, args.config)
        controller = MonitorController(
            robot,
            config=config,
            live_map=not args.no_map,
            out_dir=Path(args.out),
            port_label=args.port,
            foxglove=None if recorder is None else recorder.foxglove,
        )
        app = create_app(controller, mode="monitor")
        code = app.run()
    except DaniHilError as exc:
        return fail(prog, str(exc), 1)
    finally:
        robot.close()  # stops a spawned mock; the controller already stopped the motors
        if recorder is not None:
            recorder.close()
        if live is not None:
            live.close()
    return 130 if app.signalled else int(code or 0)  # SIGTERM: an interruption
