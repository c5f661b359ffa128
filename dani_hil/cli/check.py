"""`dani-hil check URL`: a conformance run against a device (mock, simulated MCU, real robot).

Prints one row per check (pass/fail, the measured value, what PROTOCOL.md asks for) or, with
--json, one JSON object. Exit status 0 only when every row that ran passed, 1 otherwise, 2 for
bad arguments or a port that does not open. The wheels turn only with --allow-motion.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections.abc import Sequence

from dani_hil.cli.common import (
    OneLineParser,
    add_port_or_url,
    add_verbose,
    fail,
    port_or_url,
    setup_logging,
)
from dani_hil.errors import DaniHilError

PROG = "dani-hil check"


EXAMPLES = """examples:
  dani-hil check --port "mock:paper-1?firmware=c"
  dani-hil check --port /dev/ttyACM0 --json > check.json
  dani-hil check /dev/ttyUSB0 --allow-motion      (the URL as the first argument works too)
"""


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description=__doc__.splitlines()[0], epilog=EXAMPLES)
    add_port_or_url(parser, "/dev/ttyACM0")
    parser.add_argument(
        "--allow-motion",
        action="store_true",
        help="also drive the wheels (about 1 rad/s for 1.5 s): lift the robot or give it room;"
        " e.g. --allow-motion",
    )
    parser.add_argument(
        "--json", action="store_true", help="one JSON object instead of a table; e.g. --json"
    )
    add_verbose(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    port_or_url(parser, args)
    setup_logging(PROG, args.verbose)
    from dani_hil.conformance import check
    from dani_hil.transport import open_endpoint

    options: dict[str, object] = {"read_timeout_s": 0.01}
    if args.baud is not None:
        options["baudrate"] = args.baud
    if not args.json:
        print(
            "motion: the wheels WILL be driven (--allow-motion)"
            if args.allow_motion
            else "motion: the wheels are not driven (every MOTOR_CMD is zero; --allow-motion "
            "checks them)"
        )
        sys.stdout.flush()
    try:
        endpoint = open_endpoint(args.url, **options)
        try:
            transport = endpoint.connect()
            try:
                rows = check(transport, allow_motion=args.allow_motion)
            finally:
                transport.close()
        finally:
            endpoint.close()
    except DaniHilError as exc:
        return fail(PROG, str(exc), code=2)
    ok = all(r.passed is not False for r in rows) and bool(rows)
    if args.json:
        print(
            json.dumps(
                {
                    "url": args.url,
                    "passed": ok,
                    "allow_motion": args.allow_motion,
                    "rows": [dataclasses.asdict(r) for r in rows],
                }
            )
        )
    else:
        width = max(len(r.name) for r in rows)
        for r in rows:
            mark = "skip" if r.passed is None else ("pass" if r.passed else "FAIL")
            print(f"{mark:4}  {r.name:<{width}}  {r.measured}  (expected {r.expected})")
        failed = sum(r.passed is False for r in rows)
        print(f"{len(rows) - failed} of {len(rows)} rows passed" if failed else "all rows passed")
    return 0 if ok else 1
