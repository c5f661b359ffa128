"""The benchmarks: one runner, one module per benchmark.

    .venv/bin/python -m scripts.bench                         # the list
    .venv/bin/python -m scripts.bench NAME [--quick] [--json] [--json-out FILE] [options]
    .venv/bin/python -m scripts.bench all --quick --write-docs

A benchmark module has ``run(options) -> dict`` returning its measured figures (it may print
progress; the runner prints the figures as a table, or as one JSON object with ``--json``),
``add_arguments(parser)`` adding its own options, and ``QUICK``, the option defaults that
``--quick`` takes: a smaller run that gives the same figures, less precisely, in seconds.
A module without ``add_arguments`` parses its own options from ``options.args``.
Inputs live in ``data/`` beside this file.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

ROOT = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().with_name("data")


class BenchError(Exception):
    """Bad input to a benchmark: the runner prints it on one line and exits 2."""


class _HoldLastLine(io.TextIOBase):
    """Passes text through line by line, holding back the newest line (a result to parse)."""

    def __init__(self, out: TextIO) -> None:
        self.out = out
        self.held: str | None = None
        self.partial = ""
        self.lines: list[str] = []

    def write(self, text: str) -> int:
        *done, self.partial = (self.partial + text).split("\n")
        for line in done:
            if self.held is not None:
                self.out.write(self.held + "\n")
                self.out.flush()
            self.held = line
            self.lines.append(line)
        return len(text)

    def finish(self) -> str | None:
        """The line held back (the last one printed), after passing on an unfinished one."""
        if self.partial:
            self.write("\n")
        return self.held


def run_main(
    main: Callable[[list[str]], int | None], argv: list[str], hold_last: bool = True
) -> list[str]:
    """Run a benchmark's own ``main(argv)``, its output passed on as it comes except, with
    ``hold_last``, for the last line (its JSON result, which the runner prints in its own
    form); return every line. A non-zero exit status (its error already printed) ends the
    runner with the same status."""
    sink = _HoldLastLine(sys.stdout)
    try:
        with contextlib.redirect_stdout(sink):
            code = main(argv)
    except BaseException:  # --help, an argument error: what it printed, all of it
        if (last := sink.finish()) is not None:
            print(last)
        raise
    last = sink.finish()
    if not hold_last and last is not None:
        print(last)
    if code:
        raise SystemExit(code)
    return sink.lines


def last_json(lines: list[str]) -> dict[str, Any]:
    """The JSON object on the last non-empty line."""
    text = [line for line in lines if line.strip()]
    if not text:
        raise BenchError("the benchmark printed no result")
    result = json.loads(text[-1])
    if not isinstance(result, dict):
        raise BenchError(f"the benchmark's last line is not a JSON object: {text[-1][:80]}")
    return result
