"""Protocol codec throughput on a realistic telemetry mix.

Mix: 60% SONAR, 20% HEARTBEAT, 20% STATUS with plausible field values, sequence numbers
running on. The Python decoder is fed 4096-byte chunks (what a serial read returns) and the
best of --repeat runs is kept. The C decoder (firmware_proto/build/bench_decoder, built here
with make) decodes the same bytes, one byte per call as in a UART interrupt.
At 115200 baud 8N1 the link carries 11.52 kB/s, i.e. about 690 such frames/s (17 bytes each).
"""

from __future__ import annotations

import argparse
import json
import random
import subprocess
import tempfile
import time
from collections.abc import Callable
from typing import Any

from dani_hil.protocol import Decoder, Message, encode
from dani_hil.protocol import messages as m

from . import ROOT, BenchError

CHUNK = 4096
LINK_BYTES_S = 115200 / 10


def telemetry_mix(count: int, seed: int) -> list[Message]:
    rng = random.Random(seed)
    out: list[Message] = []
    t_us = 0
    angle = -9000
    step = 300
    for _ in range(count):
        t_us = (t_us + rng.randrange(5000, 20000)) & 0xFFFFFFFF
        r = rng.random()
        if r < 0.6:
            angle += step
            if abs(angle) >= 9000:
                step = -step
            status = rng.choices([0, 1, 2], [0.85, 0.1, 0.05])[0]
            range_mm = 3000 if status == 1 else rng.randrange(20, 3000)
            out.append(m.Sonar(t_us, angle, range_mm, status))
        elif r < 0.8:
            n = rng.randrange(100000)
            out.append(m.Heartbeat(n, rng.randrange(20), n + rng.randrange(50), 16))
        else:
            out.append(m.Status(t_us, rng.randrange(11000, 12600), rng.choice([16, 48, 17])))
    return out


def best_of(repeat: int, fn: Callable[[], None]) -> float:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


QUICK = {"frames": 10_000, "repeat": 2}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--frames", type=int, default=50_000, help="frames in the mix")
    parser.add_argument("--repeat", type=int, default=5, help="runs; the best is kept")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--no-c", action="store_true", help="skip the C decoder")


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.frames < 1 or args.repeat < 1:
        raise BenchError("--frames and --repeat must be at least 1")

    messages = telemetry_mix(args.frames, args.seed)
    pairs = [(msg, i & 0xFF) for i, msg in enumerate(messages)]
    stream = b"".join(encode(msg, seq) for msg, seq in pairs)
    chunks = [stream[i : i + CHUNK] for i in range(0, len(stream), CHUNK)]

    def run_decode() -> None:
        d = Decoder()
        for chunk in chunks:
            d.feed(chunk)
        assert d.stats.frames == len(messages) and d.stats.bad_total == 0

    def run_encode() -> None:
        for msg, seq in pairs:
            encode(msg, seq)

    t_dec = best_of(args.repeat, run_decode)
    t_enc = best_of(args.repeat, run_encode)
    decode_frames_s = len(messages) / t_dec
    link_frames_s = LINK_BYTES_S / (len(stream) / len(messages))
    result: dict[str, Any] = {
        "frames": len(messages),
        "bytes": len(stream),
        "mean_frame_bytes": round(len(stream) / len(messages), 2),
        "decode_mb_s": round(len(stream) / t_dec / 1e6, 3),
        "decode_frames_s": round(decode_frames_s),
        "encode_frames_s": round(len(messages) / t_enc),
        "link_frames_s_115200": round(link_frames_s),
        "decode_x_link": round(decode_frames_s / link_frames_s),
    }
    if not args.no_c:
        subprocess.run(
            ["make", "-s", "-C", str(ROOT / "firmware_proto"), "bench"],
            check=True,
            timeout=300,
        )
        with tempfile.NamedTemporaryFile(suffix=".bin") as tmp:
            tmp.write(stream)
            tmp.flush()
            out = subprocess.run(
                [str(ROOT / "firmware_proto" / "build" / "bench_decoder"), tmp.name, "1.0"],
                check=True,
                capture_output=True,
                text=True,
                timeout=120,
            ).stdout
        c = json.loads(out.strip().splitlines()[-1])
        result["c_decode_mb_s"] = c["c_decode_mb_s"]
        result["c_decode_frames_s"] = c["c_decode_frames_s"]
    return result
