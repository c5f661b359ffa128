"""`dani-hil ports`: list serial ports so a user can find the robot's cable."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence

from serial.tools import list_ports

from dani_hil.cli.common import OneLineParser, add_verbose, setup_logging

BY_ID = "/dev/serial/by-id"


def _by_id_names() -> dict[str, str]:
    """Map real device path -> stable /dev/serial/by-id path."""
    names: dict[str, str] = {}
    if os.path.isdir(BY_ID):
        for entry in sorted(os.listdir(BY_ID)):
            link = os.path.join(BY_ID, entry)
            names[os.path.realpath(link)] = link
    return names


EXAMPLES = """examples:
  dani-hil ports
  dani-hil ports --json | jq -r .by_id
"""


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog="dani-hil ports", description=__doc__, epilog=EXAMPLES)
    parser.add_argument(
        "--json", action="store_true", help="print one JSON object per port; e.g. --json"
    )
    add_verbose(parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging("dani-hil ports", args.verbose)
    by_id = _by_id_names()
    ports = sorted(list_ports.comports(), key=lambda p: p.device)
    if not ports and not args.json:
        print("no serial ports found")
    for port in ports:
        vid_pid = f"{port.vid:04X}:{port.pid:04X}" if port.vid is not None else ""
        row = {
            "device": port.device,
            "vid_pid": vid_pid,
            "serial_number": port.serial_number or "",
            "by_id": by_id.get(os.path.realpath(port.device), ""),
            "description": port.description,
        }
        if args.json:
            print(json.dumps(row))
        else:
            print("  ".join(str(v) for v in row.values() if v))
    usb = next((p for p in ports if p.vid is not None), None)
    if usb is not None and not args.json:
        print(
            f"tip: --port hwgrep://{usb.vid:04X}:{usb.pid:04X} finds this port whatever its number"
        )
    return 0
