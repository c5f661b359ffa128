#!/usr/bin/env python3
"""Command -> ACK round trip to ``python -m mock_device`` over its pty (pyserial + the codec),
with the mock's telemetry flowing meanwhile. Prints one JSON object on its last line.

Usage: scripts/bench_mock_roundtrip.py [--rtf X] [--count N]
"""

from __future__ import annotations

import argparse
import json
import os
import select
import statistics
import subprocess
import sys
import time
from pathlib import Path

import serial

from dani_hil.protocol import Decoder, Frame, encode
from dani_hil.protocol.messages import Ack, Stop

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rtf", type=float, default=1.0)
    parser.add_argument("--count", type=int, default=500)
    args = parser.parse_args()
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
    print(json.dumps(result))


if __name__ == "__main__":
    main()
