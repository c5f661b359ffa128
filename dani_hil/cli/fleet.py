"""`dani-hil fleet`: many robots, one map (docs/fleet.md).

dani-hil fleet merge --fleet NAME [--zenoh EP...] [--zenoh-listen EP...] --out DIR
                     [--expect N] [--every S] [--stale S]
dani-hil fleet merge A.mcap B.mcap ... --out DIR          # offline, from recordings
dani-hil fleet up SCENE [--rtf X] [--seed N] [--out DIR] [--max-time S]
dani-hil fleet monitor --fleet NAME [--zenoh EP...] [--zenoh-listen EP...]   # the TUI

The live merge writes DIR's map files every --every seconds, on SIGUSR2 and at the end (SIGINT,
SIGTERM, or once --expect robots are done), then prints one JSON line. Exit codes: 0 done,
1 a robot or the merge failed, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dani_hil.cli.common import OneLineParser, add_verbose, fail, setup_logging
from dani_hil.errors import ConfigError

PROG = "dani-hil fleet"
log = logging.getLogger(__name__)


EXAMPLES = """examples:
  dani-hil fleet up fleet-3 --out out/fleet
  dani-hil fleet merge --fleet lab --zenoh-listen tcp/127.0.0.1:7447 --out out/merged --expect 3
  dani-hil fleet merge out/fleet/r1/session.mcap out/fleet/r2/session.mcap --out out/offline
  dani-hil fleet monitor --fleet lab --zenoh tcp/127.0.0.1:7447
"""


def _zenoh_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--zenoh", nargs="+", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoints to connect to (tcp/HOST:PORT); "
                   "e.g. --zenoh tcp/127.0.0.1:7447")  # fmt: skip
    p.add_argument("--zenoh-listen", nargs="+", default=[], metavar="ENDPOINT",
                   help="endpoints to accept peers on (default tcp/127.0.0.1:0); "
                   "e.g. --zenoh-listen tcp/0.0.0.0:7447")  # fmt: skip


def _merge_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("recordings", nargs="*", type=Path, metavar="FILE.mcap",
                   help="merge these recordings offline instead of a live fleet; "
                   "e.g. out/fleet/r1/session.mcap")  # fmt: skip
    p.add_argument("--fleet", metavar="NAME", help="the live fleet to merge; e.g. --fleet lab")
    p.add_argument("--out", type=Path, required=True, metavar="DIR",
                   help="merged map files; e.g. --out out/merged")  # fmt: skip
    p.add_argument("--expect", type=int, metavar="N",
                   help="end once N robots are done; e.g. --expect 3")  # fmt: skip
    p.add_argument("--every", type=float, metavar="S",
                   help="also write every S real seconds; e.g. --every 10")  # fmt: skip
    p.add_argument("--stale", type=float, default=2.0, metavar="S",
                   help="a robot silent this long is stale (default 2); "
                   "e.g. --stale 5")  # fmt: skip
    p.add_argument("--max-wait", type=float, metavar="S",
                   help="give up after S real seconds; e.g. --max-wait 600")  # fmt: skip
    _zenoh_args(p)
    add_verbose(p)


def _monitor_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fleet", required=True, metavar="NAME",
                   help="the fleet to watch; e.g. --fleet lab")  # fmt: skip
    p.add_argument("--stale", type=float, default=2.0, metavar="S",
                   help="a robot silent this long is stale (default 2); "
                   "e.g. --stale 5")  # fmt: skip
    _zenoh_args(p)
    add_verbose(p)


def build_parser() -> OneLineParser:
    from dani_hil.fleet.up import add_options as up_options

    p = OneLineParser(prog=PROG, description="Many robots, one map (docs/fleet.md).",
                      epilog=EXAMPLES)  # fmt: skip
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, text, options in (
        ("merge", "merge a fleet's maps, live or offline", _merge_options),
        ("monitor", "the merged map and every robot (TUI)", _monitor_options),
        ("up", "the multi-robot mock, one host per robot and the merger", up_options),
    ):
        options(sub.add_parser(name, help=text, description=text, epilog=EXAMPLES))
    return p


def _percentile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def merge_offline(args: Any) -> int:
    from dani_hil.fleet.merge import merge_grids
    from dani_hil.fleet.merger import write_merged
    from dani_hil.fleet.offline import recorded_grids

    try:
        grids = recorded_grids(args.recordings)
        merged = merge_grids(grids)
        write_merged(merged, args.out)
    except ConfigError as exc:
        return fail(f"{PROG} merge", str(exc), 2)
    except OSError as exc:
        return fail(f"{PROG} merge", f"cannot write {args.out}: {exc}", 1)
    print(json.dumps({"robots": sorted(grids), "shape": list(merged.shape),
                      "origin_xy_m": list(merged.origin_xy_m), "out": str(args.out)}))  # fmt: skip
    return 0


def merge_live(args: Any) -> int:
    from dani_hil.fleet.merger import FleetMerger, write_merged
    from dani_hil.fleet.zsession import DEFAULT_LISTEN, open_session

    prog = f"{PROG} merge"
    try:
        session = open_session(args.zenoh_listen or [DEFAULT_LISTEN], args.zenoh)
        merger = FleetMerger(session, args.fleet, stale_s=args.stale)
    except ConfigError as exc:
        return fail(prog, str(exc), 2)
    stop = threading.Event()
    write_now = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    signal.signal(signal.SIGUSR2, lambda *_: write_now.set())

    def write() -> None:
        grid, _robots = merger.snapshot()
        if grid is not None:
            write_merged(grid, args.out)

    merger.start()
    started = time.monotonic()
    next_write = started + args.every if args.every else float("inf")
    try:
        while not stop.wait(0.1):
            if args.expect is not None:
                _grid, robots = merger.snapshot()
                done = [r for r in robots.values() if r.done and r.summary is not None]
                if len(done) >= args.expect:
                    break
            if write_now.is_set() or time.monotonic() >= next_write:
                write_now.clear()
                write()
                if args.every:
                    next_write = time.monotonic() + args.every
            if args.max_wait is not None and time.monotonic() - started > args.max_wait:
                break
        merger.flush()  # what arrived last is in the written map
        write()
    except OSError as exc:
        return fail(prog, f"cannot write {args.out}: {exc}", 1)
    finally:
        merger.close()
        session.close()  # type: ignore[no-untyped-call]
    grid, robots = merger.snapshot()
    report = {
        "robots": {
            name: {"state": v.state.get("state"), "exit_reason": v.state.get("exit_reason"),
                   "stale": v.stale, "map_seq": v.map_seq,
                   "reached_goal": None if v.summary is None else v.summary.get("reached_goal")}
            for name, v in sorted(robots.items())
        },
        "merged_shape": None if grid is None else list(grid.shape),
        "bytes_in": merger.bytes_in,
        "receiving_s": None if merger.first_put_s is None or merger.last_put_s is None
        else round(merger.last_put_s - merger.first_put_s, 3),
        "merge_latency_p50_s": _percentile(merger.latencies_s, 0.5),
        "merge_latency_p99_s": _percentile(merger.latencies_s, 0.99),
        "merge_latency_n": len(merger.latencies_s),
    }  # fmt: skip
    print(json.dumps(report), flush=True)
    if grid is None:
        return fail(prog, "no robot sent a map", 1)
    return 0


def merge_main(args: argparse.Namespace) -> int:
    setup_logging(f"{PROG} merge", args.verbose)
    if args.recordings and args.fleet is not None:
        return fail(f"{PROG} merge", "give recordings or --fleet, not both", 2)
    if args.recordings:
        return merge_offline(args)
    if args.fleet is None:
        return fail(f"{PROG} merge", "give --fleet NAME (live) or recordings (offline)", 2)
    return merge_live(args)


def monitor_main(args: argparse.Namespace) -> int:
    from dani_hil.fleet.merger import FleetMerger
    from dani_hil.fleet.zsession import DEFAULT_LISTEN, open_session

    try:
        session = open_session(args.zenoh_listen or [DEFAULT_LISTEN], args.zenoh)
        merger = FleetMerger(session, args.fleet, stale_s=args.stale)
    except ConfigError as exc:
        return fail(f"{PROG} monitor", str(exc), 2)
    from dani_hil.fleet.monitor import FleetMonitor

    merger.start()
    try:
        FleetMonitor(merger).run()
    finally:
        merger.close()
        session.close()  # type: ignore[no-untyped-call]
    return 0


def main(argv: Sequence[str]) -> int:
    args = build_parser().parse_args(list(argv))
    if args.command == "merge":
        return merge_main(args)
    if args.command == "monitor":
        setup_logging(f"{PROG} monitor", args.verbose)
        return monitor_main(args)
    from dani_hil.fleet.up import run as up_run

    setup_logging(f"{PROG} up", args.verbose)
    return up_run(args)
