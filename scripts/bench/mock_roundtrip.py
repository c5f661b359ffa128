"""Command -> ACK round trip to ``python -m mock_device`` over its pty (pyserial + the codec),
with the mock's telemetry flowing meanwhile."""

from __future__ import annotations

import argparse
import os
import select
import statistics
import subprocess
import sys
import time
from typing import Any

import serial

from dani_hil.protocol import Decoder, Frame, encode
from dani_hil.protocol.messages import Ack, Stop

from . import ROOT, BenchError

QUICK = {"count": 100}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--rtf", type=float, default=1.0, help="the mock's real-time factor")
    parser.add_argument("--count", type=int, default=500, help="round trips to time")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.count < 1 or args.rtf <= 0:
        raise BenchError("--count >= 1 and --rtf > 0 are needed")
    proc = subprocess.Popen(
        [sys.executable, "-m", "mock_device", "paper-2", "--rtf", str(args.rtf)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    try:
        port = proc.stdout.readline().split()[1]
        link = serial.Serial(port, timeout=0)
        fd = link.fileno()
        decoder = Decoder()
        times: list[float] = []
        for i in range(args.count):
            seq = i & 0xFF
            t0 = time.perf_counter()
            os.write(fd, encode(Stop(), seq))
            done = False
            while not done:
                select.select([fd], [], [], 1.0)
                data = os.read(fd, 65536)
                for item in decoder.feed(data):
                    if isinstance(item, Frame) and isinstance(item.message, Ack):
                        done = done or item.message.ref_seq == seq
            times.append(time.perf_counter() - t0)
        link.close()
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    times.sort()
    result = {
        "rtf": args.rtf,
        "count": args.count,
        "median_ms": round(statistics.median(times) * 1e3, 4),
        "p99_ms": round(times[int(0.99 * (len(times) - 1))] * 1e3, 4),
        "max_ms": round(times[-1] * 1e3, 4),
    }
    return result
