"""The benchmark runner: ``python -m scripts.bench NAME [options]`` (from the repository root).

    python -m scripts.bench                                   # the benchmarks
    python -m scripts.bench NAME --help                       # a benchmark's options
    python -m scripts.bench NAME [--quick] [--json] [--json-out FILE] [options]
    python -m scripts.bench all [--quick] [--write-docs [FILE]] [--skip NAME ...] [--json-out FILE]

``--quick`` takes each benchmark's smaller defaults; ``--json`` prints the figures as one JSON
object on stdout (the table and any progress go to stderr); ``--json-out`` also writes them to
FILE. ``all`` runs every benchmark in turn, each in its own process, and with ``--write-docs``
writes docs/benchmarks.md with the figures, the commit, the machine and the date.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
import os
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from dani_hil.atomic_file import atomic_write_text

from . import ROOT, BenchError
from .report import Section, benchmarks_page, commit, machine, render_text

#: name -> what it measures; each is the module ``scripts/bench/<name>.py``, imported on use.
BENCHMARKS = {
    "protocol": "protocol codec throughput (Python and C) on a telemetry mix",
    "link": "the driver against the mock: round trip, time sync, sonar rate, framed and Modbus",
    "mock_roundtrip": "command -> ACK round trip to the bare mock over its pty",
    "mock_sonar_map": "how mappable the mock's sonar is: a plain mapper on true poses",
    "mapping": "one integrate call fusing a recorded sweep, scored like the reference",
    "planner": "the paper's rule against the full planner on a fixed scenario",
    "pose_filter": "the pose filter: EKF step per encoder sample, pose-history queries",
    "tui": "one frame of a 200 x 120-cell grid view",
    "umbmark_slip": "how often UMBmark falls short of 10x because of random wheel slip",
    "foxglove": "what the Foxglove channels cost a mission: CPU per device second",
    "mission": "whole missions on the mock (dani-hil run), map scores and host figures",
    "map_replay": "recorded missions' maps rebuilt with the replay and scored",
    "fleet": "fleet cost: CPU and Zenoh bytes per robot, merge latency",
}
PROG = "python -m scripts.bench"
DOCS = ROOT / "docs" / "benchmarks.md"
RUN_TIMEOUT_S = 3600.0


def listing() -> str:
    width = max(map(len, BENCHMARKS))
    rows = [f"  {name:{width}}  {summary}" for name, summary in BENCHMARKS.items()]
    return "\n".join([f"usage: {PROG} NAME [--quick] [--json] [options] | all", "", *rows])


def common_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("common options")
    group.add_argument("--quick", action="store_true", help="a smaller run (seconds)")
    group.add_argument("--json", action="store_true", help="print the figures as JSON only")
    group.add_argument("--json-out", type=Path, metavar="FILE", help="write the JSON to FILE")


def run_one(name: str, argv: list[str]) -> int:
    module = importlib.import_module(f".{name}", __package__)
    add_arguments = getattr(module, "add_arguments", None)
    # a module parsing its own options gets every argument the runner does not know, --help too
    parser = argparse.ArgumentParser(
        prog=f"{PROG} {name}", description=BENCHMARKS[name], add_help=add_arguments is not None
    )
    common_options(parser)
    if add_arguments is None:
        options, extra = parser.parse_known_args(argv)
        options.args = extra
    else:
        add_arguments(parser)
        options = parser.parse_args(argv)
        if options.quick:
            parser.set_defaults(**module.QUICK)
            options = parser.parse_args(argv)
        options.args = []
    human = sys.stderr if options.json else sys.stdout
    sys.argv[0] = f"{PROG} {name}"  # the program name a module's own parser reports
    try:
        with contextlib.redirect_stdout(human):
            result: dict[str, Any] = module.run(options)
    except BenchError as exc:
        print(f"bench {name}: error: {exc}", file=sys.stderr)
        return 2
    print(render_text(result), file=human, flush=True)
    if options.json:
        print(json.dumps(result), flush=True)
    if options.json_out:
        atomic_write_text(options.json_out, json.dumps(result, indent=1) + "\n")
    return 0


def run_all(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog=f"{PROG} all", description="every benchmark in turn")
    parser.add_argument("--quick", action="store_true", help="each benchmark's smaller run")
    parser.add_argument(
        "--write-docs",
        nargs="?",
        const=DOCS,
        type=Path,
        metavar="FILE",
        help=f"write the figures' page (default {DOCS.relative_to(ROOT)})",
    )
    parser.add_argument("--skip", nargs="+", default=[], metavar="NAME", choices=BENCHMARKS)
    parser.add_argument("--json-out", type=Path, metavar="FILE", help="write every result")
    args = parser.parse_args(argv)
    sections = []
    for name in (n for n in BENCHMARKS if n not in args.skip):
        flags = ["--quick"] if args.quick else []
        command = " ".join([PROG, name, *flags])
        print(f"== {command}", file=sys.stderr, flush=True)
        load = os.getloadavg()[0]
        began = time.monotonic()
        done = subprocess.run(
            [sys.executable, "-m", "scripts.bench", name, *flags, "--json"],
            cwd=ROOT,
            stdout=subprocess.PIPE,
            stdin=subprocess.DEVNULL,
            text=True,
            timeout=RUN_TIMEOUT_S,
            check=False,
        )
        wall = time.monotonic() - began
        result, error = None, None
        try:
            result = json.loads(done.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            error = f"exit status {done.returncode}, no JSON result"
        if done.returncode != 0:
            result, error = None, f"exit status {done.returncode}"
        sections.append(Section(name, BENCHMARKS[name], command, wall, load, result, error))
    failed = [s.name for s in sections if s.result is None]
    if args.json_out:
        results = {s.name: s.result for s in sections}
        atomic_write_text(args.json_out, json.dumps(results, indent=1) + "\n")
    if args.write_docs:
        command = " ".join([PROG, "all", *argv])
        date = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
        page = benchmarks_page(sections, command, date, commit(), machine())
        atomic_write_text(args.write_docs, page)
        print(f"wrote {args.write_docs}", file=sys.stderr)
    if failed:
        print(f"bench all: error: failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help", "list"):
        print(listing())
        return 0
    name, rest = argv[0], argv[1:]
    if name == "all":
        return run_all(rest)
    if name not in BENCHMARKS:
        known = ", ".join([*BENCHMARKS, "all"])
        print(f"bench: error: no benchmark {name!r} (known: {known})", file=sys.stderr)
        return 2
    return run_one(name, rest)


if __name__ == "__main__":
    raise SystemExit(main())
